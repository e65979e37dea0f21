"""benchmarks/diag_box_errors.py on hand-made label files: a detection 0.3 m too long is matched to its
pedestrian, its l error read back, and replacing its l by the ground truth's makes the box exact."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "diag_box_errors.py"

# KITTI label lines: type trunc occ alpha l t r b h w l x y z ry [score]
GT = """Pedestrian 0.00 0 0.00 100.00 50.00 120.00 110.00 1.70 0.60 0.50 1.00 1.60 15.00 0.30
Pedestrian 0.00 0 0.00 200.00 50.00 204.00 60.00 1.70 0.60 0.50 3.00 1.60 40.00 0.00
Car 0.00 0 0.00 300.00 50.00 400.00 110.00 1.50 1.60 3.90 -3.00 1.60 12.00 0.00
"""
DET = """Pedestrian -1 -1 0.00 100.00 50.00 120.00 110.00 1.70 0.60 0.80 1.00 1.60 15.00 0.30 0.9
Car -1 -1 0.00 300.00 50.00 400.00 110.00 1.50 1.60 3.90 -3.00 1.60 12.00 0.00 0.8
"""


def _module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("diag_box_errors", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_too_long_box_is_matched_and_its_length_error_read_back(tmp_path: Path) -> None:
    diag = _module()
    (tmp_path / "labels").mkdir()
    (tmp_path / "results").mkdir()
    (tmp_path / "labels" / "000000.txt").write_text(GT)
    (tmp_path / "results" / "000000.txt").write_text(DET)
    # the second pedestrian is 10 px high: not moderate at scale 1 (25 px), so one moderate pedestrian
    n_gt, gt, det = diag.matches(tmp_path / "labels", tmp_path / "results", "Pedestrian", 1.0)
    assert n_gt == 1 and len(gt) == 1
    err = diag.errors(gt, det)
    assert err[0, 2] == pytest.approx(0.3) and np.abs(np.delete(err[0], 2)).max() == pytest.approx(0.0)
    # the same boxes but 0.5 m against 0.8 m long: IoU 0.5 / 0.8
    assert diag.pair_iou(gt, det)[0] == pytest.approx(0.625)
    fixed = det.copy()
    fixed[:, 2] = gt[:, 2]
    assert diag.pair_iou(gt, fixed)[0] == pytest.approx(1.0)
    # at half scale the 2D limit is 12.5 px: still only the first
    assert diag.matches(tmp_path / "labels", tmp_path / "results", "Pedestrian", 0.5)[0] == 1
    assert diag.matches(tmp_path / "labels", tmp_path / "results", "Car", 1.0)[0] == 1
