"""Ingest of a tiny hand-made KITTI root: the store holds what the files hold, bad files fail by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.geometry.frames import velo_to_rect
from pipeline.kitti.calib import Calibration, write_calib
from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.images import write_image
from pipeline.kitti.ingest import ingest
from pipeline.kitti.labels import columns_to_labels, parse_labels, write_labels
from pipeline.kitti.layout import KittiRoot, write_split
from pipeline.kitti.velodyne import write_velodyne
from pipeline.store import FRAMES, StoreReader

LABEL = "Car 0.00 0 -1.58 10.0 5.0 20.0 15.0 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59\n"


def make_root(tmp: Path, calib: Calibration, sizes: list[tuple[int, int]]) -> KittiRoot:
    root = KittiRoot(tmp / "kitti")
    root.make_dirs("training")
    rng = np.random.default_rng(0)
    frames = [f"{i:06d}" for i in range(len(sizes))]
    for frame, (h, w) in zip(frames, sizes, strict=True):
        write_image(root.image_2("train", frame), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
        write_image(root.image_3("train", frame), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
        write_calib(root.calib("train", frame), calib)
        write_velodyne(root.velodyne("train", frame), rng.uniform(-5, 30, (50, 4)).astype(np.float32))
        write_labels(root.label_2("train", frame), parse_labels(LABEL * (int(frame) + 1), "x"))
    write_split(root.split_file("train"), frames[:2])
    write_split(root.split_file("val"), frames[2:])
    return root


def test_ingest_round_trip(tmp_path: Path, kitti_calib: Calibration) -> None:
    root = make_root(tmp_path, kitti_calib, [(20, 30), (22, 31), (21, 30)])
    out = tmp_path / "frames.zarr"
    summary = ingest(root.root, ["train", "val"], out, workers=1, progress=False)
    assert summary["splits"]["train"] == {"frames": 2, "points": 100, "objects": 3, "map_shape": [22, 31]}
    store = StoreReader(out, FRAMES)
    assert store.split_ids == {"train": ["000000", "000001"], "val": ["000002"]}
    train = store.split("train")
    assert train.image_shape(0) == (20, 30) and train.image_shape(1) == (22, 31)
    from pipeline.kitti.images import read_image
    from pipeline.kitti.velodyne import read_velodyne

    np.testing.assert_array_equal(train.map("right", 1), read_image(root.image_3("train", "000001")))
    scan = read_velodyne(root.velodyne("train", "000001"))
    lidar = train.ragged("lidar", 1)
    np.testing.assert_allclose(lidar[:, :3], velo_to_rect(scan, kitti_calib), atol=1e-4)
    np.testing.assert_array_equal(lidar[:, 3], scan[:, 3])
    labels = columns_to_labels(train.ragged("labels", 1, "values"), train.ragged("labels", 1, "type"))
    assert list(labels.type) == ["Car", "Car"] and labels.location[0, 2] == pytest.approx(46.70)
    np.testing.assert_array_equal(Calibration.from_array(train.frame("calib", 0)).P2, kitti_calib.P2)


@pytest.mark.integration
def test_parallel_ingest_is_identical(tmp_path: Path, kitti_calib: Calibration) -> None:
    root = make_root(tmp_path, kitti_calib, [(20, 30), (22, 31), (21, 30)])
    ingest(root.root, ["train"], tmp_path / "a.zarr", workers=1, progress=False)
    ingest(root.root, ["train"], tmp_path / "b.zarr", workers=2, progress=False)
    a, b = StoreReader(tmp_path / "a.zarr", FRAMES).split("train"), StoreReader(tmp_path / "b.zarr", FRAMES).split("train")
    for i in range(2):
        np.testing.assert_array_equal(a.map("left", i), b.map("left", i))
        np.testing.assert_array_equal(a.ragged("lidar", i), b.ragged("lidar", i))


def test_error_survives_a_process_pool() -> None:
    """A worker's error is pickled back to the parent: it must rebuild with its frame and file."""
    import pickle

    err = pickle.loads(pickle.dumps(KittiFormatError("root/calib/000003.txt", "calibration is missing P3", "000003")))
    assert isinstance(err, KittiFormatError) and (err.path, err.frame) == ("root/calib/000003.txt", "000003")
    assert str(err) == "frame 000003: root/calib/000003.txt: calibration is missing P3"


@pytest.mark.integration
@pytest.mark.parametrize("workers", [1, 2])
def test_bad_inputs_name_frame_and_file_and_keep_old_store(tmp_path: Path, kitti_calib: Calibration, workers: int) -> None:
    root = make_root(tmp_path, kitti_calib, [(20, 30), (22, 31), (21, 30)])
    out = tmp_path / "frames.zarr"
    ingest(root.root, ["train", "val"], out, workers=1, progress=False)

    def _expect_failure(root: KittiRoot, out: Path, pattern: str) -> None:
        with pytest.raises(KittiFormatError, match=pattern):
            ingest(root.root, ["train", "val"], out, workers=workers, progress=False)

    write_image(root.image_3("train", "000001"), np.zeros((22, 32, 3), np.uint8))
    _expect_failure(root, out, r"frame 000001: .*image_2/000001\.png: left image is 22x31 but .*image_3/000001\.png is 22x32")
    write_image(root.image_3("train", "000001"), np.zeros((22, 31, 3), np.uint8))

    path = root.velodyne("val", "000002")
    path.write_bytes(path.read_bytes()[:-3])
    _expect_failure(root, out, r"frame 000002: .*velodyne/000002\.bin: size .* not a multiple of 16")
    write_velodyne(path, np.zeros((4, 4), np.float32))

    calib_path = root.calib("train", "000000")
    calib_path.write_text("\n".join(ln for ln in calib_path.read_text().splitlines() if not ln.startswith("P3")))
    _expect_failure(root, out, r"frame 000000: .*calib/000000\.txt: calibration is missing P3")
    write_calib(calib_path, kitti_calib)

    root.label_2("train", "000001").write_text(LABEL.replace(" -1.59", ""))
    _expect_failure(root, out, r"frame 000001: .*label_2/000001\.txt: line 1 has 14 fields")
    write_labels(root.label_2("train", "000001"), parse_labels(LABEL, "x"))

    write_split(root.split_file("val"), ["000002", "000009"])
    _expect_failure(root, out, r"val\.txt: lists frame 000009 but .*000009\.png does not exist")

    # every failure above left the earlier store intact
    assert len(StoreReader(out, FRAMES).split("val")) == 1


def test_testing_split_without_labels(tmp_path: Path, kitti_calib: Calibration) -> None:
    root = make_root(tmp_path, kitti_calib, [(20, 30), (22, 31), (21, 30)])
    root.make_dirs("testing")
    rng = np.random.default_rng(1)
    for frame in ("000000", "000001"):  # testing ids restart at 000000, as on KITTI
        write_image(root.image_2("test", frame), rng.integers(0, 255, (20, 30, 3), dtype=np.uint8))
        write_image(root.image_3("test", frame), rng.integers(0, 255, (20, 30, 3), dtype=np.uint8))
        write_calib(root.calib("test", frame), kitti_calib)
        write_velodyne(root.velodyne("test", frame), rng.uniform(-5, 30, (10, 4)).astype(np.float32))
    write_split(root.split_file("test"), ["000000", "000001"])
    out = tmp_path / "frames.zarr"
    summary = ingest(root.root, ["train", "val", "test"], out, workers=1, progress=False)
    assert summary["splits"]["test"]["objects"] == 0
    store = StoreReader(out, FRAMES)
    assert store.split_ids["test"] == ["000000", "000001"]
    # KITTI ships no ImageSets/test.txt: the test split is then every image of testing/image_2
    root.split_file("test").unlink()
    ingest(root.root, ["train", "val", "test"], out, workers=1, progress=False)
    assert StoreReader(out, FRAMES).split_ids["test"] == ["000000", "000001"]
    assert store.split("train").has("labels") and not store.split("test").has("labels")
    assert len(store.split("test").ragged("lidar", 1)) == 10
