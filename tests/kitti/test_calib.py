"""KITTI calibration parsing, writing and the rig quantities derived from it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.geometry.frames import focal_length, principal_point, stereo_baseline
from pipeline.kitti.calib import CALIB_ARRAY_SIZE, Calibration, parse_calib, read_calib, write_calib
from pipeline.kitti.errors import KittiFormatError


def test_published_values_and_baseline(kitti_calib: Calibration) -> None:
    assert kitti_calib.P2[0, 0] == pytest.approx(707.0493)
    assert principal_point(kitti_calib) == pytest.approx((604.0814, 180.5066))
    assert focal_length(kitti_calib) == pytest.approx((707.0493, 707.0493))
    # (45.75831 + 334.1081) / 707.0493 m
    assert stereo_baseline(kitti_calib) == pytest.approx(0.5372567, abs=1e-6)
    assert kitti_calib.Tr_velo_to_cam[2, 3] == pytest.approx(-0.3321029)


def test_round_trip_file_and_array(tmp_path: Path, kitti_calib: Calibration) -> None:
    path = tmp_path / "000000.txt"
    write_calib(path, kitti_calib)
    again = read_calib(path)
    for key in ("P0", "P1", "P2", "P3", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo"):
        np.testing.assert_array_equal(getattr(again, key), getattr(kitti_calib, key))
    row = kitti_calib.as_array()
    assert row.shape == (CALIB_ARRAY_SIZE,) == (81,)
    np.testing.assert_array_equal(Calibration.from_array(row).P3, kitti_calib.P3)


def test_scaling_keeps_baseline(kitti_calib: Calibration) -> None:
    half = kitti_calib.scaled(0.5)
    assert half.P2[0, 0] == pytest.approx(707.0493 / 2)
    assert half.P2[1, 2] == pytest.approx(180.5066 / 2)
    assert half.P2[2, 3] == kitti_calib.P2[2, 3]
    assert stereo_baseline(half) == pytest.approx(stereo_baseline(kitti_calib))


def test_aliases_accepted(kitti_calib_text: str) -> None:
    text = kitti_calib_text.replace("R0_rect", "R_rect").replace("Tr_velo_to_cam", "Tr_velo_cam")
    calib = parse_calib(text, "x.txt")
    assert calib.R0_rect[0, 0] == pytest.approx(0.9999128)


@pytest.mark.parametrize("key", ["P2", "P3", "R0_rect", "Tr_velo_to_cam"])
def test_missing_matrix_names_file_and_key(tmp_path: Path, kitti_calib_text: str, key: str) -> None:
    path = tmp_path / "000007.txt"
    path.write_text("\n".join(ln for ln in kitti_calib_text.splitlines() if not ln.startswith(key + ":")))
    with pytest.raises(KittiFormatError, match=rf"000007\.txt.*missing {key}"):
        read_calib(path)


def test_malformed_values(tmp_path: Path, kitti_calib_text: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(kitti_calib_text.replace("P2: 7.070493000000e+02", "P2: seven"))
    with pytest.raises(KittiFormatError, match=r"bad\.txt.*P2.*non-numeric"):
        read_calib(path)
    path.write_text(kitti_calib_text.replace(" 4.981016000000e-03", ""))
    with pytest.raises(KittiFormatError, match=r"P2 has 11 values"):
        read_calib(path)
    with pytest.raises(KittiFormatError, match="file not found"):
        read_calib(tmp_path / "missing.txt")


def test_swapped_cameras_rejected(kitti_calib: Calibration) -> None:
    swapped = Calibration(**{**kitti_calib.__dict__, "P2": kitti_calib.P3, "P3": kitti_calib.P2})
    with pytest.raises(ValueError, match="positive baseline"):
        stereo_baseline(swapped)
