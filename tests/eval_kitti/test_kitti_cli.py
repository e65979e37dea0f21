"""The evaluation on directories of KITTI files and its command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from kitti_eval_builders import as_det, obj, table

from pipeline.eval.kitti import evaluate, evaluate_dirs, main
from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.labels import Labels, write_labels

CAR = obj("Car")


def write_set(root: Path, n: int = 50, with_results: int = 50) -> tuple[Path, Path]:
    """``n`` frames of one Car each; result files (a perfect detection) for the first ``with_results``."""
    gt_dir, det_dir = root / "label_2", root / "results"
    gt_dir.mkdir()
    det_dir.mkdir()
    for i in range(n):
        write_labels(gt_dir / f"{i:06d}.txt", table([CAR]))
        if i < with_results:
            write_labels(det_dir / f"{i:06d}.txt", table([as_det(CAR, 0.9)], det=True))
    return gt_dir, det_dir


def test_cli_writes_the_nested_json_and_prints_the_summary(tmp_path, capsys):
    gt_dir, det_dir = write_set(tmp_path)
    out = tmp_path / "metrics" / "kitti.json"
    assert main(["--gt", str(gt_dir), "--det", str(det_dir), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["ap"]) == {"Car", "Pedestrian", "Cyclist"}
    for setting in ("strict", "loose"):
        for metric in ("bbox", "bev", "3d", "aos"):
            assert result["ap"]["Car"][setting][metric]["R11"]["moderate"] == 100.0
            assert result["ap"]["Car"][setting][metric]["R40"]["hard"] == 100.0
    assert result["n_valid_gt"]["Car"] == {"easy": 50, "moderate": 50, "hard": 50}
    assert result["ap"]["Pedestrian"]["strict"]["bbox"]["R40"]["easy"] == 0.0
    text = capsys.readouterr().out
    assert "Car AP_R11@0.70, 0.70, 0.70 (strict):" in text
    assert "Car AP_R40@0.70, 0.50, 0.50 (loose):" in text
    assert "bbox AP:100.0000, 100.0000, 100.0000" in text


def test_a_missing_result_file_counts_as_no_detections(tmp_path):
    gt_dir, det_dir = write_set(tmp_path, n=50, with_results=25)
    result = evaluate_dirs(gt_dir, det_dir)
    gt = [table([CAR])] * 50
    det = [table([as_det(CAR, 0.9)], det=True)] * 25 + [Labels()] * 25
    assert result["ap"] == evaluate(gt, det)["ap"]
    # Recall reaches 1/2: 21 thresholds (recall positions 0..20 of 40), each with precision 1.
    assert result["ap"]["Car"]["strict"]["bbox"]["R11"]["moderate"] == pytest.approx(6 / 11 * 100)
    assert result["ap"]["Car"]["strict"]["bbox"]["R40"]["moderate"] == pytest.approx(50.0)


def test_split_file_selects_frames(tmp_path):
    gt_dir, det_dir = write_set(tmp_path, n=50, with_results=50)
    split = tmp_path / "val.txt"
    split.write_text("".join(f"{i:06d}\n" for i in range(0, 50, 2)) + "\n")
    out = tmp_path / "m.json"
    main(
        [
            "--gt",
            str(gt_dir),
            "--det",
            str(det_dir),
            "--split",
            str(split),
            "--classes",
            "Car",
            "--out",
            str(out),
        ]
    )
    result = json.loads(out.read_text())
    assert result["n_frames"] == 25
    assert set(result["ap"]) == {"Car"}
    assert result["n_valid_gt"]["Car"]["easy"] == 25
    split.write_text("000000\n999999\n")
    with pytest.raises(KittiFormatError, match="999999.txt"):
        main(["--gt", str(gt_dir), "--det", str(det_dir), "--split", str(split), "--out", str(out)])


def test_malformed_files_raise_naming_the_file(tmp_path):
    gt_dir, det_dir = write_set(tmp_path, n=3, with_results=3)
    bad = det_dir / "000001.txt"
    bad.write_text("Car 0 0 0 100 100 200 200 1.5 1.6 4.0 0 1.6 20 0\n")  # 15 fields: no score
    with pytest.raises(KittiFormatError, match="000001.txt"):
        evaluate_dirs(gt_dir, det_dir)
    bad.write_text("")
    (gt_dir / "000002.txt").write_text("Car 0 0 0 100 100 200 abc 1.5 1.6 4.0 0 1.6 20 0\n")
    with pytest.raises(KittiFormatError, match="000002.txt"):
        evaluate_dirs(gt_dir, det_dir)
    with pytest.raises(KittiFormatError, match="nowhere"):
        evaluate_dirs(tmp_path / "nowhere", det_dir)
