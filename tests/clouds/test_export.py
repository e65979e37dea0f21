"""KITTI-layout export: read back with the KITTI readers, convert to the rect frame, equal to the cloud."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.clouds.build import build_clouds
from pipeline.geometry.frames import velo_to_rect
from pipeline.kitti.calib import read_calib
from pipeline.kitti.export import cloud_to_velodyne, export_clouds
from pipeline.kitti.labels import read_labels
from pipeline.kitti.layout import KittiRoot, read_split
from pipeline.kitti.planes import read_plane
from pipeline.kitti.velodyne import read_velodyne
from pipeline.store import CLOUDS, StoreReader
from tests.clouds.conftest import Stores, clouds_config


@pytest.mark.parametrize("files", ["hardlink", "symlink", "copy"])
def test_round_trip(stores: Stores, tmp_path: Path, files: str) -> None:
    clouds = tmp_path / "clouds.zarr"
    build_clouds(stores.frames, stores.masks, clouds, ["Car"], clouds_config(camera_height=1.6, min_inliers=50),
                 disparity=stores.disparity, progress=False)  # fmt: skip
    out = tmp_path / "export" / "car"
    summary = export_clouds(clouds, stores.frames, stores.root, out, files=files)
    assert summary["train"]["frames"] == 2 and summary["val"]["frames"] == 1
    root = KittiRoot(out)
    assert read_split(root.split_file("train")) == stores.ids["train"]
    assert read_split(root.split_file("trainval")) == stores.ids["train"] + stores.ids["val"]
    store = StoreReader(clouds, CLOUDS)
    for split, frames in stores.ids.items():
        cs = store.split(split)
        for i, frame in enumerate(frames):
            calib = read_calib(root.calib(split, frame))  # the exported folder's own calibration
            scan = read_velodyne(root.velodyne(split, frame))
            cloud = cs.ragged("points", i, "values")
            assert scan.dtype == np.float32 and scan.shape == cloud.shape
            back = velo_to_rect(scan, calib)
            np.testing.assert_allclose(back, cloud[:, :3], rtol=0, atol=1e-5 * max(1.0, float(np.abs(cloud).max(initial=1))))
            np.testing.assert_array_equal(scan[:, 3], cloud[:, 3])
            np.testing.assert_allclose(read_plane(root.plane(split, frame)), cs.frame("plane", i), atol=1e-6)
            assert len(read_labels(root.label_2(split, frame))) == 1
            assert root.image_2(split, frame).is_file()
    # the velodyne frame really is the velodyne frame: KITTI's x forward = rect z
    scan = read_velodyne(root.velodyne("val", "000002"))
    assert np.corrcoef(scan[:, 0], store.split("val").ragged("points", 0)[:, 2])[0, 1] > 0.99
    assert (out / "training" / "velodyne" / "000001.bin").stat().st_size == 0  # the empty cloud: an empty scan


def test_cloud_to_velodyne_inverts_the_calibration(stores: Stores) -> None:
    calib = stores.world.calib
    rect = np.array([[1.0, 1.5, 10.0, 0.25], [-3.0, 0.2, 40.0, 1.0]], np.float32)
    velo = cloud_to_velodyne(rect, calib)
    np.testing.assert_allclose(velo_to_rect(velo, calib), rect[:, :3], atol=1e-5)
    assert cloud_to_velodyne(np.zeros((0, 4), np.float32), calib).shape == (0, 4)


def test_missing_source_file_is_named(stores: Stores, tmp_path: Path) -> None:
    clouds = tmp_path / "clouds.zarr"
    build_clouds(stores.frames, stores.masks, clouds, ["Car"], clouds_config(camera_height=1.6), disparity=stores.disparity,
                 progress=False)  # fmt: skip
    KittiRoot(stores.root).image_2("val", "000002").unlink()
    with pytest.raises(FileNotFoundError, match=r"image_2/000002.png: missing in the source KITTI root"):
        export_clouds(clouds, stores.frames, stores.root, tmp_path / "x", files="copy")
    assert not (tmp_path / "x").exists()
