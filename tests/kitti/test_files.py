"""Labels, velodyne, images, planes and split lists: round trips and clear errors on bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.images import read_image, read_label_map, write_image, write_label_map
from pipeline.kitti.labels import Labels, parse_labels, read_labels, write_labels
from pipeline.kitti.layout import KittiRoot, check_split_files, read_split, write_split
from pipeline.kitti.planes import parse_plane, read_plane, write_plane
from pipeline.kitti.velodyne import read_velodyne, write_velodyne

# KITTI object training/label_2/000000.txt and a result line with a score.
LABEL_000000 = "Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01\n"
DONTCARE = "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\n"


def test_label_fields() -> None:
    labels = parse_labels(LABEL_000000 + DONTCARE, "000000.txt")
    assert list(labels.type) == ["Pedestrian", "DontCare"]
    assert labels.occluded[0] == 0 and labels.truncated[0] == 0
    np.testing.assert_allclose(labels.bbox[0], [712.40, 143.00, 810.73, 307.92], rtol=1e-6)
    np.testing.assert_allclose(labels.boxes()[0], [1.89, 0.48, 1.20, 1.84, 1.47, 8.41, 0.01], rtol=1e-6)
    assert labels.score is None


def test_label_round_trip_with_score(tmp_path: Path) -> None:
    labels = parse_labels(LABEL_000000, "x")
    labels.score = np.array([0.875], np.float32)
    write_labels(tmp_path / "r.txt", labels)
    again = read_labels(tmp_path / "r.txt", with_score=True)
    assert again.score is not None and again.score[0] == pytest.approx(0.875)
    np.testing.assert_allclose(again.numeric(), labels.numeric(), atol=5e-3)
    assert len(read_labels(tmp_path / "r.txt", with_score=None)) == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("Car 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41\n", "14 fields, expected 15"),
        ("Car 0.00 0 x 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01\n", "non-numeric"),
        ("Truck2 0.00 0 0 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01\n", "unknown object type"),
        (LABEL_000000.replace("0.01\n", "0.01 0.9\n"), "16 fields, expected 15"),
    ],
)
def test_malformed_labels(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "000042.txt"
    path.write_text(LABEL_000000 + text)
    with pytest.raises(KittiFormatError, match=rf"000042\.txt: line 2\b.*{message}"):
        read_labels(path)


def test_empty_label_file(tmp_path: Path) -> None:
    (tmp_path / "e.txt").write_text("")
    assert len(read_labels(tmp_path / "e.txt")) == 0
    assert Labels().boxes().shape == (0, 7)


def test_velodyne_round_trip_and_truncation(tmp_path: Path) -> None:
    pts = np.arange(40, dtype=np.float32).reshape(10, 4)
    path = tmp_path / "000001.bin"
    write_velodyne(path, pts)
    np.testing.assert_array_equal(read_velodyne(path), pts)
    path.write_bytes(path.read_bytes()[:-6])
    with pytest.raises(KittiFormatError, match=r"000001\.bin: size 154 bytes is not a multiple of 16"):
        read_velodyne(path)


def test_images(tmp_path: Path) -> None:
    img = (np.arange(5 * 7 * 3) % 256).astype(np.uint8).reshape(5, 7, 3)
    write_image(tmp_path / "a.png", img)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), img)
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(KittiFormatError, match=r"bad\.png: not a readable image"):
        read_image(tmp_path / "bad.png")
    labels = np.array([[0, 13], [255, 18]], np.uint8)
    write_label_map(tmp_path / "s.png", labels)
    np.testing.assert_array_equal(read_label_map(tmp_path / "s.png"), labels)


def test_plane_normalised_and_oriented(tmp_path: Path) -> None:
    plane = parse_plane("# Matrix\nWIDTH 4\nHEIGHT 1\n0 2 0 -3.4\n", "p.txt")
    np.testing.assert_allclose(plane, [0, -1, 0, 1.7])
    write_plane(tmp_path / "p.txt", plane)
    np.testing.assert_allclose(read_plane(tmp_path / "p.txt"), plane)
    with pytest.raises(KittiFormatError, match="3 coefficients"):
        parse_plane("0 1 2\n", "q.txt")


def test_split_lists(tmp_path: Path) -> None:
    write_split(tmp_path / "train.txt", ["000003", "7"])
    assert read_split(tmp_path / "train.txt") == ["000003", "000007"]
    (tmp_path / "dup.txt").write_text("1\n1\n")
    with pytest.raises(KittiFormatError, match="listed twice"):
        read_split(tmp_path / "dup.txt")


def test_split_naming_missing_frame(tmp_path: Path) -> None:
    root = KittiRoot(tmp_path)
    root.make_dirs("training")
    write_split(root.split_file("val"), ["000005"])
    with pytest.raises(KittiFormatError, match=r"val\.txt.*lists frame 000005 but .*image_2/000005\.png"):
        check_split_files(root, "val", ["000005"], need_labels=True)
