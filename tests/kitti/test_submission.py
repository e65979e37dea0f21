"""KITTI submission archive: hand-made result folders, each defect refused with its frame and file."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.submission import KITTI_TEST_FRAMES, validate_results, write_submission

# a 16-field result line: Car, 2D box (100, 120, 300, 200) in a 375 x 1242 image, 3D box, score 0.93
CAR = "Car -1 -1 -1.58 100.00 120.00 300.00 200.00 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59 0.93\n"
PED = "Pedestrian -1 -1 0.20 700.00 140.00 760.00 300.00 1.80 0.60 0.80 1.84 1.47 8.41 0.01 0.51\n"
SHAPE = (375, 1242)
FRAMES = ["000000", "000001", "000002"]


def _folder(tmp: Path, texts: list[str]) -> Path:
    folder = tmp / "results"
    folder.mkdir()
    for frame, text in zip(FRAMES, texts, strict=True):
        (folder / f"{frame}.txt").write_text(text)
    return folder


def _shapes() -> dict[str, tuple[int, int]]:
    return dict.fromkeys(FRAMES, SHAPE)


def test_valid_folder_gives_a_zip_with_the_files_at_its_root(tmp_path: Path) -> None:
    folder = _folder(tmp_path, [CAR + PED, "", CAR])
    out = tmp_path / "submission" / "exp.zip"
    summary = write_submission(folder, out, FRAMES, _shapes())
    assert summary.as_dict() == {"frames": 3, "detections": {"Car": 2, "Pedestrian": 1}, "empty_frames": 1,
                                 "total_detections": 3}  # fmt: skip
    with zipfile.ZipFile(out) as archive:
        assert archive.namelist() == ["000000.txt", "000001.txt", "000002.txt"]
        assert archive.read("000000.txt").decode() == CAR + PED and archive.read("000001.txt") == b""
    first = out.read_bytes()
    write_submission(folder, out, FRAMES, _shapes())  # deterministic: the same bytes, the same DVC hash
    assert out.read_bytes() == first
    assert sorted(p.name for p in out.parent.iterdir()) == ["exp.zip"]  # no temporary left


def test_kitti_frame_count_is_enforced(tmp_path: Path) -> None:
    folder = _folder(tmp_path, [CAR, CAR, CAR])
    with pytest.raises(KittiFormatError, match=f"lists 3 frames, the server expects {KITTI_TEST_FRAMES}"):
        validate_results(folder, FRAMES, _shapes(), expected_frames=KITTI_TEST_FRAMES)


def test_missing_and_extra_files(tmp_path: Path) -> None:
    folder = _folder(tmp_path, [CAR, CAR, CAR])
    (folder / "000001.txt").unlink()
    with pytest.raises(KittiFormatError, match=r"frame 000001: .*results/000001\.txt: result file missing"):
        validate_results(folder, FRAMES, _shapes())
    (folder / "000001.txt").write_text("")
    (folder / "000007.txt").write_text(CAR)
    with pytest.raises(KittiFormatError, match=r"results/000007\.txt: not a result file of the test split"):
        validate_results(folder, FRAMES, _shapes())


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (CAR.replace(" 0.93\n", "\n"), r"line 2 has 15 fields, expected 16"),
        (CAR.replace(" -1.59 ", " -1.59 0.5 "), r"line 2 has 17 fields, expected 16"),
        (CAR.replace(" 0.93\n", " nan\n"), r"line 2 has a non-finite field"),
        (CAR.replace(" 46.70 ", " inf "), r"line 2 has a non-finite field"),
        (CAR.replace("Car", "Bus"), r"line 2: unknown object type 'Bus'"),
        (CAR.replace("Car", "DontCare"), r"line 2: class 'DontCare' is not submitted"),
        (CAR.replace("300.00 200.00", "90.00 200.00"), r"line 2: 2D box .* no positive width and height"),
        (CAR.replace("120.00 300.00 200.00", "120.00 300.00 120.00"), r"line 2: 2D box .* no positive width"),
        (CAR.replace("300.00 200.00", "1243.50 200.00"), r"line 2: 2D box .* leaves the 1242x375 image by more than 1"),
        (CAR.replace("100.00 120.00", "100.00 -2.00"), r"line 2: 2D box .* leaves the 1242x375 image"),
        (CAR.replace("1.65 1.67 3.64", "1.65 0.00 3.64"), r"line 2: 3D box size .* is not positive"),
    ],
)
def test_defective_lines_name_frame_file_and_line(tmp_path: Path, line: str, message: str) -> None:
    folder = _folder(tmp_path, [CAR, "", PED + line])
    out = tmp_path / "exp.zip"
    with pytest.raises(KittiFormatError, match=rf"^frame 000002: .*results/000002\.txt: {message}"):
        write_submission(folder, out, FRAMES, _shapes())
    assert not out.exists() and not list(tmp_path.glob(".exp.zip*"))


def test_clip_tolerance(tmp_path: Path) -> None:
    # a box clipped to the continuous border (right = W = 1242.00) is inside the 1 px tolerance
    folder = _folder(tmp_path, [CAR.replace("300.00 200.00", "1242.00 375.00"), "", ""])
    assert validate_results(folder, FRAMES, _shapes()).frames == 3
    with pytest.raises(KittiFormatError, match="leaves the 1242x375 image by more than 0"):
        validate_results(folder, FRAMES, _shapes(), tolerance=0.0)


def test_a_failed_rewrite_keeps_the_previous_archive(tmp_path: Path) -> None:
    folder = _folder(tmp_path, [CAR, "", ""])
    out = tmp_path / "exp.zip"
    write_submission(folder, out, FRAMES, _shapes())
    before = out.read_bytes()
    (folder / "000001.txt").write_text(CAR.replace(" 0.93", " x"))
    with pytest.raises(KittiFormatError, match="frame 000001: .*non-numeric"):
        write_submission(folder, out, FRAMES, _shapes())
    assert out.read_bytes() == before
