"""HD3Stereo: shapes through every level, split-fusion equalities, masked gradients, input checks."""

from __future__ import annotations

import pytest
import torch

from pipeline.stereo.images import crop_to_shape, normalize_images, pad_to_multiple, padded_size
from pipeline.stereo.losses import stereo_loss
from pipeline.stereo.model import HD3Stereo, StereoNetConfig

TINY = {"width": 0.125, "tree_levels": (1, 1, 1, 1, 1, 1, 1)}
H, W = 64, 128


def _images(seed: int = 0, b: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    right = torch.randn(b, 3, H, W, generator=g)
    left = torch.roll(right, shifts=6, dims=-1)  # a constant 6 px disparity, roughly
    return left, right


def _blocky_mask(b: int = 2) -> torch.Tensor:
    """Foreground in the left half, plus a 2x2 block: pure fg, pure bg and mixed cells at every level."""
    m = torch.zeros(b, 1, H, W)
    m[..., : W // 2] = 1.0
    m[..., 10:12, 90:92] = 1.0
    return m


def _perturb(module: torch.nn.Module, seed: int, std: float = 0.2) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=g) * std)


def _split_and_single() -> tuple[HD3Stereo, HD3Stereo]:
    torch.manual_seed(0)
    split = HD3Stereo(StereoNetConfig(split=True, **TINY)).eval()
    _perturb(split.decoders[0], 1)
    _perturb(split.decoders[1], 2)
    single = HD3Stereo(StereoNetConfig(split=False, **TINY)).eval()
    single.backbone.load_state_dict(split.backbone.state_dict())
    single.cost_bn.load_state_dict(split.cost_bn.state_dict())
    return split, single


def _assert_same_outputs(a: dict, b: dict) -> None:  # type: ignore[type-arg]
    # disparity (px, up to ~100 here), confidence and log densities: float32 rounding of the blend, grown
    # over the levels, reaches 8e-5 px (disparity, AVX-512) and 2e-4 on some CPUs; the other decoder's
    # output differs by more than 1e-3 (test_all_fg_or_all_bg_mask_equals_that_decoder_alone checks that)
    torch.testing.assert_close(a["disparity"], b["disparity"], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(a["confidence"], b["confidence"], atol=1e-4, rtol=1e-4)
    for la, lb in zip(a["log_density"], b["log_density"], strict=True):
        torch.testing.assert_close(la, lb, atol=1e-3, rtol=1e-3)


@pytest.mark.parametrize("split", [False, True])
def test_shapes_through_every_level(split: bool) -> None:
    model = HD3Stereo(StereoNetConfig(split=split, **TINY))
    left, right = _images()
    out = model(left, right, _blocky_mask())
    assert out["strides"] == [64, 32, 16, 8, 4, 2]
    for lvl, s in enumerate(out["strides"]):
        assert out["log_density"][lvl].shape == (2, 9, H // s, W // s)
        assert out["disparity_levels"][lvl].shape == (2, 1, H // s, W // s)
        assert out["prior_levels"][lvl].shape == (2, 1, H // s, W // s)
        torch.testing.assert_close(out["log_density"][lvl].exp().sum(1), torch.ones(2, H // s, W // s))
    assert len(out["logits"]) == (2 if split else 1)
    assert out["disparity"].shape == out["confidence"].shape == (2, 1, H, W)
    assert (out["disparity"] >= 0).all()
    assert (out["confidence"] >= 0).all() and (out["confidence"] <= 1).all()


def test_backbone_pyramid_channels_at_published_width() -> None:
    model = HD3Stereo(StereoNetConfig(width=1.0)).eval()
    assert model.backbone.pyramid_channels == (512, 512, 256, 128, 64, 32)
    feats = model.backbone(torch.zeros(1, 3, 64, 64))
    assert [tuple(f.shape[1:]) for f in feats] == [
        (512, 1, 1), (512, 2, 2), (256, 4, 4), (128, 8, 8), (64, 16, 16), (32, 32, 32)
    ]


def test_fewer_levels_end_at_a_coarser_stride_and_use_every_parameter() -> None:
    model = HD3Stereo(StereoNetConfig(corr_range=(4, 4, 4, 4, 4), **TINY))
    out = model(*_images())
    assert out["strides"][-1] == 4 and out["disparity"].shape == (2, 1, H, W)
    out["disparity"].sum().backward()
    assert all(p.grad is not None for p in model.parameters())  # DDP needs no unused parameters


@pytest.mark.parametrize("split", [False, True])
def test_first_level_skips_the_coarse_levels_and_uses_every_parameter(split: bool) -> None:
    model = HD3Stereo(StereoNetConfig(split=split, first_level=1, corr_range=(4, 4, 4, 4), **TINY))
    assert model.config.output_stride == 4
    out = model(*_images(), _blocky_mask())
    assert out["strides"] == [32, 16, 8, 4]
    assert out["log_density"][0].shape == (2, 9, H // 32, W // 32)
    assert not out["prior_levels"][0].any()  # the first decoded level starts from no prior, as level 0 does
    assert out["disparity"].shape == (2, 1, H, W)
    out["disparity"].sum().backward()
    # the stride-64 map still feeds the aggregation of the finer ones: no parameter is left unused
    assert all(p.grad is not None for p in model.parameters())


def test_first_level_and_levels_must_fit_the_pyramid() -> None:
    with pytest.raises(ValueError, match="1..4 levels with first_level 2"):
        StereoNetConfig(first_level=2, corr_range=(4,) * 5)
    with pytest.raises(ValueError, match="first_level must be in 0..5"):
        StereoNetConfig(first_level=6, corr_range=(4,))
    assert StereoNetConfig(first_level=5, corr_range=(4,)).output_stride == 2


def test_sync_split_decoders() -> None:
    split, _ = _split_and_single()
    split.sync_split_decoders()
    for a, b in zip(split.decoders[0].state_dict().values(), split.decoders[1].state_dict().values(),
                    strict=True):
        assert torch.equal(a, b)


def test_split_model_from_a_single_one_gives_its_outputs_for_any_mask() -> None:
    """load_shared_decoder: both split chains get the single decoder (the paper's common start), so the
    split model computes what the single one does, whatever the mask."""
    _, single = _split_and_single()
    _perturb(single, 5)
    split = HD3Stereo(StereoNetConfig(split=True, **TINY)).eval()
    split.load_shared_decoder(single)
    left, right = _images()
    soft = torch.rand(2, 1, H, W, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        _assert_same_outputs(split(left, right, soft), single(left, right))
        _assert_same_outputs(split(left, right, _blocky_mask()), single(left, right))
    with torch.no_grad():  # copies, not shared tensors: training one chain leaves the other alone
        next(split.decoders[0].parameters()).add_(1.0)
    assert not torch.equal(next(split.decoders[0].parameters()), next(split.decoders[1].parameters()))
    assert not torch.equal(next(split.decoders[0].parameters()), next(single.decoders[0].parameters()))


def test_split_model_from_a_single_one_needs_the_same_structure() -> None:
    single = HD3Stereo(StereoNetConfig(split=False, **TINY))
    with pytest.raises(ValueError, match="structures differ"):
        HD3Stereo(StereoNetConfig(split=True, **{**TINY, "decoder_channels": 16})).load_shared_decoder(single)
    with pytest.raises(ValueError, match="single-decoder model into a split one"):
        HD3Stereo(StereoNetConfig(split=True, **TINY)).load_shared_decoder(HD3Stereo(StereoNetConfig(split=True, **TINY)))


@pytest.mark.parametrize("chain", [0, 1])
def test_all_fg_or_all_bg_mask_equals_that_decoder_alone(chain: int) -> None:
    split, single = _split_and_single()
    single.decoders[0].load_state_dict(split.decoders[chain].state_dict())
    left, right = _images()
    mask = torch.full((2, 1, H, W), 1.0 if chain == 0 else 0.0)
    with torch.no_grad():
        _assert_same_outputs(split(left, right, mask), single(left, right))
        other = split(left, right, 1.0 - mask)
    assert not torch.allclose(other["log_density"][-1], single(left, right)["log_density"][-1], atol=1e-3)


@pytest.mark.parametrize("fuse_embeddings", [False, True])
def test_split_with_equal_decoders_equals_single(fuse_embeddings: bool) -> None:
    split, single = _split_and_single()
    if fuse_embeddings:
        split = HD3Stereo(StereoNetConfig(split=True, fuse_embeddings=True, **TINY)).eval()
        split.backbone.load_state_dict(single.backbone.state_dict())
        split.cost_bn.load_state_dict(single.cost_bn.state_dict())
    single.decoders[0].load_state_dict(split.decoders[0].state_dict())
    split.decoders[1].load_state_dict(split.decoders[0].state_dict())
    left, right = _images()
    soft = torch.rand(2, 1, H, W, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        _assert_same_outputs(split(left, right, soft), single(left, right))
        _assert_same_outputs(split(left, right, _blocky_mask()), single(left, right))


def test_gradients_reach_each_decoder_only_through_its_pixels() -> None:
    split, _ = _split_and_single()
    split.train()
    left, right = _images()
    mask = _blocky_mask()
    out = split(left, right, mask)
    for chain in out["logits"]:
        for t in chain:
            t.retain_grad()
    gt = torch.full((2, 1, H, W), 6.0)
    loss = stereo_loss(out, gt, mask, lambda_fg=0.7, alpha=0.0)
    assert torch.isfinite(loss["total"])
    loss["total"].backward()
    for lvl, m in enumerate(out["fg_levels"]):
        g_fg, g_bg = out["logits"][0][lvl].grad, out["logits"][1][lvl].grad
        bg_only, fg_only = (m == 0).expand_as(g_fg), (m == 1).expand_as(g_bg)
        assert (g_fg[bg_only] == 0).all() and (g_bg[fg_only] == 0).all()
        assert g_fg.abs().sum() > 0 and g_bg.abs().sum() > 0


@pytest.mark.parametrize("fuse_embeddings", [False, True])
def test_all_background_mask_gives_fg_decoder_no_gradient(fuse_embeddings: bool) -> None:
    torch.manual_seed(0)
    model = HD3Stereo(StereoNetConfig(split=True, fuse_embeddings=fuse_embeddings, **TINY))
    left, right = _images()
    mask = torch.zeros(2, 1, H, W)
    out = model(left, right, mask)
    loss = stereo_loss(out, torch.full((2, 1, H, W), 6.0), mask, lambda_fg=0.5, alpha=0.0)
    loss["total"].backward()
    fg_grads = [p.grad for p in model.decoders[0].parameters()]
    bg_grads = [p.grad for p in model.decoders[1].parameters()]
    assert all(g is None or (g == 0).all() for g in fg_grads)
    assert any(g is not None and g.abs().sum() > 0 for g in bg_grads)
    assert all(torch.isfinite(g).all() for g in bg_grads if g is not None)


def test_input_checks() -> None:
    model = HD3Stereo(StereoNetConfig(split=True, **TINY))
    left, right = _images()
    with pytest.raises(ValueError, match="fg_mask"):
        model(left, right)
    with pytest.raises(ValueError, match="multiple of 64"):
        model(left[..., :100], right[..., :100], _blocky_mask()[..., :100])
    with pytest.raises(ValueError, match="one size"):
        model(left, right[..., :64], _blocky_mask())
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        model(left, right, _blocky_mask() * 2.0)
    with pytest.raises(ValueError, match="corr_range"):
        StereoNetConfig(corr_range=())


def test_integer_instance_masks_count_as_foreground() -> None:
    split, _ = _split_and_single()
    left, right = _images()
    ids = (_blocky_mask() * 7).to(torch.uint8)
    with torch.no_grad():
        _assert_same_outputs(split(left, right, ids), split(left, right, _blocky_mask()))


def test_pad_crop_and_normalise() -> None:
    assert padded_size(375, 1242) == (384, 1280)
    x = torch.rand(1, 3, 375, 1242)
    padded, shape = pad_to_multiple(x, 64)
    assert padded.shape == (1, 3, 384, 1280) and shape == (375, 1242)
    torch.testing.assert_close(crop_to_shape(padded, shape), x)
    assert (padded[..., 375:, :1242] == x[..., 374:375, :]).all()  # replicated bottom row
    mask, _ = pad_to_multiple(torch.ones(1, 1, 375, 1242, dtype=torch.uint8), 64, mode="constant")
    assert mask[..., 375:, :].sum() == 0 and mask[..., :375, 1242:].sum() == 0
    img8 = (x * 255).round().to(torch.uint8)
    torch.testing.assert_close(normalize_images(img8), normalize_images(img8.float() / 255))
    gray = torch.full((1, 3, 2, 2), 0.485)
    assert normalize_images(gray)[0, 0].abs().max() < 1e-6
