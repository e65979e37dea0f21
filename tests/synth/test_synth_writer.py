"""Writing the dataset: KITTI layout read back by the project's readers, byte-identical output for any
number of workers, and atomic replacement of the dataset root."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.kitti.calib import read_calib
from pipeline.kitti.images import read_image, read_label_map
from pipeline.kitti.labels import read_labels
from pipeline.kitti.layout import KittiRoot, check_split_files, read_split
from pipeline.kitti.planes import read_plane
from pipeline.kitti.velodyne import read_velodyne
from pipeline.synth import writer
from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import render_frame
from pipeline.synth.labels import difficulty
from pipeline.synth.writer import synthesize

TINY = SynthConfig(seed=5, n_train=2, n_val=1, n_test=1, scale=0.25, lidar_azimuth_step_deg=0.5)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:  # type: ignore[type-arg]
    root = tmp_path_factory.mktemp("synth") / "synthetic"
    return root, synthesize(root, TINY, workers=1)


def test_layout_and_splits(written) -> None:  # type: ignore[no-untyped-def]
    root, summary = written
    kroot = KittiRoot(root)
    assert read_split(kroot.split_file("train")) == ["000000", "000001"]
    assert read_split(kroot.split_file("val")) == ["000002"]
    assert read_split(kroot.split_file("trainval")) == ["000000", "000001", "000002"]
    assert read_split(kroot.split_file("test")) == ["000000"]
    check_split_files(kroot, "train", ["000000", "000001"], need_labels=True)
    check_split_files(kroot, "val", ["000002"], need_labels=True)
    check_split_files(kroot, "test", ["000000"], need_labels=False)
    assert not (root / "testing" / "label_2").exists()
    for sub in ("planes", "semantic"):
        assert len(list((root / "training" / sub).iterdir())) == 3
    assert summary["frames"] == {"train": 2, "val": 1, "test": 1}
    assert summary["bytes"] == sum(len(b) for name, b in _files(root).items() if "ImageSets" not in name)
    for cls, levels in summary["difficulty"].items():
        assert levels["easy"] <= levels["moderate"] <= levels["hard"] <= summary["objects"][cls]
    assert not list(root.parent.glob(".synthetic.*"))  # no temporary directory left behind


def test_difficulty_counts_per_split_are_those_of_the_split_frames(written) -> None:  # type: ignore[no-untyped-def]
    _, summary = written
    by_split = summary["difficulty_by_split"]
    assert set(by_split) == {"train", "val", "test"}
    val = render_frame(TINY, 2).labels  # the one val frame
    levels = difficulty(val, TINY.scale)
    for cls, counts in by_split["val"].items():
        for code, name in enumerate(("easy", "moderate", "hard")):
            assert counts[name] == int(np.count_nonzero((val.type == cls) & (levels >= 0) & (levels <= code)))
    for cls, pooled in summary["difficulty"].items():
        for name, n in pooled.items():
            assert n == sum(by_split[split][cls][name] for split in by_split)


def test_written_files_read_back_with_the_kitti_readers(written) -> None:  # type: ignore[no-untyped-def]
    root, _ = written
    kroot = KittiRoot(root)
    for index, split, frame_id in ((1, "train", "000001"), (2, "val", "000002"), (3, "test", "000000")):
        frame = render_frame(TINY, index)
        assert np.array_equal(read_image(kroot.image_2(split, frame_id)), frame.image_2)
        assert np.array_equal(read_image(kroot.image_3(split, frame_id)), frame.image_3)
        assert np.array_equal(read_velodyne(kroot.velodyne(split, frame_id)), frame.velodyne)
        calib = read_calib(kroot.calib(split, frame_id))
        for key in ("P2", "P3", "R0_rect", "Tr_velo_to_cam"):
            np.testing.assert_allclose(getattr(calib, key), getattr(frame.calib, key), rtol=1e-11, atol=1e-14)
        if split == "test":
            continue
        labels = read_labels(kroot.label_2(split, frame_id))
        assert list(labels.type) == list(frame.labels.type)
        np.testing.assert_allclose(labels.numeric(), frame.labels.numeric(), atol=0.0051)
        np.testing.assert_allclose(read_plane(kroot.plane(split, frame_id)), frame.plane, atol=1e-6)
        assert np.array_equal(read_label_map(kroot.semantic(split, frame_id)), frame.semantic)


@pytest.mark.integration
def test_worker_count_does_not_change_a_byte(written, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, _ = written
    parallel = tmp_path / "parallel"
    synthesize(parallel, TINY, workers=2)
    assert _files(parallel) == _files(root)


def test_replaces_an_existing_root_only_when_complete(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "data"
    root.mkdir()
    (root / "old.txt").write_text("previous dataset")
    config = SynthConfig(seed=1, n_train=2, n_val=1, scale=0.2, lidar_azimuth_step_deg=1.0)
    real = writer.write_frame

    def failing(kroot, subset, frame_id, cfg, index):  # type: ignore[no-untyped-def]
        if index == 2:
            raise RuntimeError("killed")
        return real(kroot, subset, frame_id, cfg, index)

    monkeypatch.setattr(writer, "write_frame", failing)
    with pytest.raises(RuntimeError, match="killed"):
        synthesize(root, config)
    assert (root / "old.txt").read_text() == "previous dataset"  # the old dataset is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]  # and the partial one is gone
    monkeypatch.setattr(writer, "write_frame", real)
    (tmp_path / ".data.tmp-999999").mkdir()  # as a run killed outright would leave it
    synthesize(root, config)
    assert not (root / "old.txt").exists()
    assert len(list((root / "training" / "image_2").iterdir())) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_rejects_bad_worker_count(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="workers"):
        synthesize(tmp_path / "x", TINY, workers=0)
