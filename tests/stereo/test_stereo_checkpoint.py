"""Loading published HD3 stereo checkpoints: every tensor lands in its place, mismatches are errors."""

from __future__ import annotations

import pytest
import torch
from hd3_layout import published_hd3_stereo_shapes, published_parameter_count

from pipeline.stereo.checkpoint import (
    HD3CheckpointError,
    load_hd3_checkpoint,
    published_to_local,
    read_hd3_checkpoint,
)
from pipeline.stereo.model import HD3Stereo, StereoNetConfig

# The two 1x1 projections of the depth-2 DLA trees that HD3 builds but never uses.
UNUSED = ("encoder.base.level3.project.", "encoder.base.level4.project.")


def _constant_state_dict() -> dict[str, torch.Tensor]:
    """The published keys and shapes, each tensor filled with its own constant (1, 2, 3, ...)."""
    out = {}
    for i, (key, shape) in enumerate(published_hd3_stereo_shapes().items()):
        dtype = torch.long if key.endswith("num_batches_tracked") else torch.float32
        out[key] = torch.full(shape, i + 1, dtype=dtype)
    return out


@pytest.fixture(scope="module")
def published() -> dict[str, torch.Tensor]:
    return _constant_state_dict()


@pytest.fixture(scope="module")
def split_model() -> HD3Stereo:
    return HD3Stereo(StereoNetConfig(width=1.0, split=True))


def test_parameter_count_matches_published_minus_unused_projections() -> None:
    model = HD3Stereo(StereoNetConfig(width=1.0, split=False))
    ours = sum(p.numel() for p in model.parameters())
    unused = sum(
        torch.Size(s).numel() for k, s in published_hd3_stereo_shapes("").items()
        if k.startswith(UNUSED) and not k.endswith(("running_mean", "running_var", "num_batches_tracked"))
    )
    assert published_parameter_count() == 38_651_692
    assert unused == 41_728
    assert ours == published_parameter_count() - unused


@pytest.mark.parametrize(
    ("published_key", "local"),
    [
        ("module.hd3net.encoder.base.base_layer.0.weight", ["backbone.dla.stem.0.weight"]),
        ("module.hd3net.encoder.base.level3.tree2.root.conv.weight",
         ["backbone.dla.level3.tree2.root.conv.weight"]),
        ("module.hd3net.encoder.dla_up.ida_2.proj_1.1.running_var",
         ["backbone.up.stages.2.proj.1.1.running_var"]),
        ("module.hd3net.encoder.dla_up.ida_4.up_5.weight", ["backbone.up.stages.4.up.5.weight"]),
        ("module.hd3net.encoder.dla_up.ida_1.node_2.0.weight", ["backbone.up.stages.1.nodes.1.0.weight"]),
        ("module.hd3net.cost_bn_3.bias", ["cost_bn.3.bias"]),
        ("module.hd3net.Decoder_2.mapping.block1.shortcut.0.weight",
         ["decoders.0.2.body.block1.shortcut.weight", "decoders.1.2.body.block1.shortcut.weight"]),
        ("module.hd3net.Decoder_5.cls.2.bias",
         ["decoders.0.5.density_head.2.bias", "decoders.1.5.density_head.2.bias"]),
        ("hd3net.Decoder_0.up.2.weight",
         ["decoders.0.0.embed_head.2.weight", "decoders.1.0.embed_head.2.weight"]),
        ("module.hd3net.Decoder_5.dc_conv_0.0.weight", []),
    ],
)
def test_key_mapping_by_hand(published_key: str, local: list[str]) -> None:
    assert published_to_local(published_key, num_chains=2) == local


@pytest.mark.parametrize("split", [False, True])
def test_every_tensor_lands_in_place(published: dict[str, torch.Tensor], split: bool,
                                     split_model: HD3Stereo) -> None:
    model = split_model if split else HD3Stereo(StereoNetConfig(width=1.0, split=False))
    load_hd3_checkpoint(model, {"state_dict": published, "epoch": 1})
    own = model.state_dict()
    chains = 2 if split else 1
    filled = set()
    for key, tensor in published.items():
        targets = published_to_local(key, chains)
        if key.removeprefix("module.hd3net.").startswith(UNUSED):
            assert all(t not in own for t in targets)
            continue
        assert len(targets) == (chains if ".Decoder_" in key else 1)
        for t in targets:
            assert torch.equal(own[t], tensor), t  # its own constant, so nothing was swapped
            filled.add(t)
    assert filled == set(own)  # and nothing in the model was left out


def test_both_split_decoders_start_equal(published: dict[str, torch.Tensor], split_model: HD3Stereo) -> None:
    load_hd3_checkpoint(split_model, published)
    fg, bg = split_model.decoders
    for (ka, a), (kb, b) in zip(fg.state_dict().items(), bg.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(a, b)


def test_renamed_key_is_reported(published: dict[str, torch.Tensor]) -> None:
    model = HD3Stereo(StereoNetConfig(width=1.0))
    broken = dict(published)
    broken["module.hd3net.cost_bn_9.weight"] = broken.pop("module.hd3net.cost_bn_2.weight")
    with pytest.raises(HD3CheckpointError) as err:
        load_hd3_checkpoint(model, broken, source="hd3s_things.pth")
    msg = str(err.value)
    assert "hd3s_things.pth" in msg and "cost_bn_9.weight" in msg and "cost_bn.2.weight" in msg


def test_shape_mismatch_and_context_hint(published: dict[str, torch.Tensor]) -> None:
    model = HD3Stereo(StereoNetConfig(width=1.0))
    broken = dict(published)
    broken["module.hd3net.Decoder_1.cls.2.weight"] = torch.zeros(9, 64, 1, 1)
    broken["module.hd3net.Decoder_5.dc_conv_0.0.weight"] = torch.zeros(128, 51, 3, 3)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    with pytest.raises(HD3CheckpointError, match="shape mismatches") as err:
        load_hd3_checkpoint(model, broken)
    assert "context-module" in str(err.value) and "dc_conv_0" in str(err.value)
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())  # nothing loaded


def test_narrow_model_rejects_published_weights(published: dict[str, torch.Tensor]) -> None:
    with pytest.raises(HD3CheckpointError, match="width 1.0"):
        load_hd3_checkpoint(HD3Stereo(StereoNetConfig(width=0.5)), published)


def test_a_model_that_skips_coarse_levels_rejects_published_weights(published: dict[str, torch.Tensor]) -> None:
    model = HD3Stereo(StereoNetConfig(width=1.0, first_level=1, corr_range=(4,) * 5))
    with pytest.raises(HD3CheckpointError, match="first_level must be 0"):
        load_hd3_checkpoint(model, published)


def test_read_checkpoint_errors_name_the_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(HD3CheckpointError, match="not found"):
        read_hd3_checkpoint(tmp_path / "missing.pth")
    bad = tmp_path / "truncated.pth"
    bad.write_bytes(b"PK\x03\x04 not a checkpoint")
    with pytest.raises(HD3CheckpointError, match="truncated.pth"):
        read_hd3_checkpoint(bad)
