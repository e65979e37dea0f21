"""Model files and checkpoint reads: round trip, and a clear error (model untouched) for every bad file."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from pipeline.train import CheckpointError, load_checkpoint, load_model, read_model_meta, save_model
from pipeline.train.checkpoint import atomic_torch_save


def _net(width: int = 4) -> nn.Module:
    torch.manual_seed(width)
    return nn.Sequential(nn.Linear(3, width), nn.BatchNorm1d(width), nn.Linear(width, 2))


def _snapshot(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items()}


def _unchanged(model: nn.Module, snap: dict[str, torch.Tensor]) -> bool:
    return all(torch.equal(v, snap[k]) for k, v in model.state_dict().items())


def test_model_file_round_trip_with_meta(tmp_path: Path) -> None:
    src, dst = _net(), _net()
    with torch.no_grad():
        for p in dst.parameters():
            p.zero_()
    meta = {"config": {"width": 4, "levels": [1, 2]}, "note": "toy"}
    save_model(tmp_path / "models" / "toy.pt", src, meta)
    assert read_model_meta(tmp_path / "models" / "toy.pt") == meta
    assert load_model(tmp_path / "models" / "toy.pt", dst) == meta
    assert _unchanged(dst, _snapshot(src))
    assert [p.name for p in (tmp_path / "models").iterdir()] == ["toy.pt"]  # no temporary file left


def test_save_model_refuses_non_json_meta(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="JSON"):
        save_model(tmp_path / "m.pt", _net(), {"bad": object()})
    assert not (tmp_path / "m.pt").exists()


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="nothere.pt: file does not exist"):
        load_model(tmp_path / "nothere.pt", _net())


def test_truncated_file_is_an_error_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "trunc.pt"
    save_model(path, _net(), {})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    model = _net()
    snap = _snapshot(model)
    with pytest.raises(CheckpointError, match=r"trunc\.pt: cannot be read") as err:
        load_checkpoint(path, model)
    assert err.value.path == str(path)
    assert _unchanged(model, snap)


def test_garbage_and_foreign_torch_files_are_rejected(tmp_path: Path) -> None:
    (tmp_path / "garbage.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="garbage.pt"):
        load_checkpoint(tmp_path / "garbage.pt", _net())
    torch.save(_net().state_dict(), tmp_path / "bare.pt")  # a plain state dict, not our format
    with pytest.raises(CheckpointError, match="bare.pt: not a cg-stereo"):
        load_checkpoint(tmp_path / "bare.pt", _net())


def test_other_models_keys_are_an_error_and_nothing_is_loaded(tmp_path: Path) -> None:
    save_model(tmp_path / "other.pt", nn.Linear(3, 2), {})
    model = _net()
    snap = _snapshot(model)
    wanted = (
        r"other\.pt: does not match Sequential: missing keys 0\.bias, 0\.weight.*unexpected keys bias, weight"
    )
    with pytest.raises(CheckpointError, match=wanted):
        load_model(tmp_path / "other.pt", model)
    assert _unchanged(model, snap)


def test_wrong_shapes_are_an_error_and_nothing_is_loaded(tmp_path: Path) -> None:
    save_model(tmp_path / "wide.pt", _net(6), {})
    model = _net(4)
    snap = _snapshot(model)
    with pytest.raises(
        CheckpointError, match=r"shape mismatch for 0\.weight \(file \(6, 3\), model \(4, 3\)\)"
    ):
        load_model(tmp_path / "wide.pt", model, strict=False)  # shapes are checked even when not strict
    assert _unchanged(model, snap)


def test_non_strict_load_allows_missing_and_extra_keys(tmp_path: Path) -> None:
    big = nn.Sequential(nn.Linear(3, 4), nn.Linear(4, 2))
    save_model(tmp_path / "big.pt", big, {})
    small = nn.Sequential(nn.Linear(3, 4))
    load_model(tmp_path / "big.pt", small, strict=False)
    assert torch.equal(small[0].weight, big[0].weight)
    with pytest.raises(CheckpointError, match="unexpected keys 1.bias, 1.weight"):
        load_model(tmp_path / "big.pt", small)


def test_load_checkpoint_reads_training_checkpoints_and_load_model_refuses_them(tmp_path: Path) -> None:
    src = _net()
    ckpt = {
        "format": "cg-stereo-train-checkpoint",
        "version": 1,
        "model": src.state_dict(),
        "progress": {"step": 7, "epoch": 1, "position": 2},
    }
    atomic_torch_save(ckpt, tmp_path / "last.pt")
    dst = _net(4)
    with torch.no_grad():
        dst[0].weight.zero_()
    assert load_checkpoint(tmp_path / "last.pt", dst)["step"] == 7
    assert torch.equal(dst[0].weight, src[0].weight)
    with pytest.raises(CheckpointError, match="expected a cg-stereo-model file"):
        load_model(tmp_path / "last.pt", dst)


def test_unknown_format_version_is_rejected(tmp_path: Path) -> None:
    atomic_torch_save(
        {"format": "cg-stereo-model", "version": 99, "state_dict": {}, "meta": {}}, tmp_path / "v.pt"
    )
    with pytest.raises(CheckpointError, match="format version 99"):
        read_model_meta(tmp_path / "v.pt")


def test_checkpoint_error_survives_a_process_pool() -> None:
    """Raised in a worker, the error is pickled back: it must rebuild with its file and problem."""
    import pickle

    err = pickle.loads(pickle.dumps(CheckpointError("data/models/x.pt", "truncated file")))
    assert isinstance(err, CheckpointError) and (err.path, err.problem) == ("data/models/x.pt", "truncated file")
    assert str(err) == "data/models/x.pt: truncated file"
