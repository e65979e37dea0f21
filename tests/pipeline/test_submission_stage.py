"""A synthetic world with a labelless testing/ split runs through synthesize and ingest, and stage
submission packs result files of that split (hand-made here: the detector stages write them) into a zip."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from pipeline.kitti.errors import KittiFormatError
from pipeline.store import FRAMES, StoreReader
from stages import ingest, submission, synthesize
from stages.compose_params import compose

# the integration tier; the module fixture is built once: its tests share one xdist worker (--dist loadgroup)
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("submission")]
ROOT = Path(__file__).resolve().parents[2]
TINY_TEST = ["profile=tiny", "data.synth.n_train=1", "data.synth.n_val=1", "data.synth.n_test=2",
             "data.synth.scale=0.25", "data.splits=[train,val,test]"]  # fmt: skip


def _params(root: Path, overrides: list[str]) -> dict[str, Any]:
    params = yaml.safe_load(compose(overrides, conf_dir=ROOT / "conf"))
    params["paths"].update(synthetic_root=str(root / "raw"), frames=str(root / "frames.zarr"),
                           detection_results=str(root / "results"))  # fmt: skip
    params["data"]["root"] = str(root / "raw")
    params["submission"] = {"name": "tiny_exp", "dir": str(root / "submission")}
    return params


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("world")
    (root / "params.yaml").write_text(yaml.safe_dump(_params(root, TINY_TEST)))
    synthesize.main(["--params", str(root / "params.yaml")])
    ingest.main(["--params", str(root / "params.yaml")])
    return root


def test_testing_split_is_synthesized_and_ingested_without_labels(world: Path) -> None:
    raw = world / "raw"
    assert (raw / "ImageSets/test.txt").read_text().split() == ["000000", "000001"]
    assert sorted(p.name for p in (raw / "testing").iterdir()) == ["calib", "image_2", "image_3", "velodyne"]
    store = StoreReader(world / "frames.zarr", FRAMES)
    assert store.split_ids["test"] == ["000000", "000001"]
    test = store.split("test")
    assert not test.has("labels") and store.split("train").has("labels")
    assert len(test.ragged("lidar", 1)) > 1000
    h, w = test.image_shape(0)  # a quarter of KITTI's size, as the labelled splits
    assert 80 < h < 100 and 290 < w < 320


def _write_results(world: Path, texts: list[str]) -> None:
    folder = world / "results" / "test"
    folder.mkdir(parents=True, exist_ok=True)
    for i, text in enumerate(texts):
        (folder / f"{i:06d}.txt").write_text(text)


def test_submission_stage_writes_the_archive_and_refuses_bad_files(world: Path) -> None:
    params = yaml.safe_load((world / "params.yaml").read_text())
    h, w = StoreReader(world / "frames.zarr", FRAMES).split("test").image_shape(0)
    car = f"Car -1 -1 -1.58 10.00 20.00 {w - 1:.2f} {h - 1:.2f} 1.65 1.67 3.64 -0.65 1.71 16.70 -1.59 0.93\n"
    _write_results(world, [car, ""])
    summary = submission.run(params)
    assert summary["frames"] == 2 and summary["detections"] == {"Car": 1} and summary["empty_frames"] == 1
    out = world / "submission" / "tiny_exp.zip"
    with zipfile.ZipFile(out) as archive:
        assert archive.namelist() == ["000000.txt", "000001.txt"] and archive.read("000000.txt").decode() == car
    # a box beyond the (small) synthetic image is refused, naming frame and file
    _write_results(world, [car, car.replace(f"{w - 1:.2f} ", f"{w + 5:.2f} ")])
    with pytest.raises(KittiFormatError, match=rf"frame 000001: .*test/000001\.txt: line 1: 2D box .* {w}x{h} image"):
        submission.run(params)
    # data=kitti insists on the 7,518 frames of KITTI's testing split
    params["data"]["name"] = "kitti"
    _write_results(world, [car, ""])
    with pytest.raises(KittiFormatError, match="lists 2 frames, the server expects 7518"):
        submission.run(params)


def test_no_test_results_gives_a_note_and_a_missing_frame_an_error(world: Path) -> None:
    """masks=labels leaves the unlabelled test frames without clouds: no results folder, a note; a folder
    that lacks a frame's file is an error naming it."""
    params = yaml.safe_load((world / "params.yaml").read_text())
    results = Path(params["paths"]["detection_results"]) / "test"
    shutil.rmtree(results, ignore_errors=True)
    assert submission.run(params) == {}
    note = (Path(params["submission"]["dir"]) / submission.NOTE).read_text()
    assert str(results) in note and "masks=labels" in note
    _write_results(world, [""])
    (results / "000001.txt").unlink(missing_ok=True)
    with pytest.raises(KittiFormatError, match=r"test/000001\.txt.*result file missing"):
        submission.run(params)


def test_without_a_test_split_the_stage_writes_a_note(tmp_path: Path, world: Path) -> None:
    params = _params(tmp_path, ["profile=tiny"])
    ids = StoreReader(world / "frames.zarr", FRAMES).split_ids
    assert "test" in ids
    # a frames store without a test split: ingest the same world's train and val only
    params["data"]["root"] = str(world / "raw")
    params["data"]["splits"] = ["train", "val"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    ingest.main(["--params", str(tmp_path / "params.yaml")])
    assert submission.run(params) == {}
    assert [p.name for p in (tmp_path / "submission").iterdir()] == [submission.NOTE]


def test_evaluate_writes_test_results_that_the_submission_accepts(tmp_path: Path, kitti_calib: Any) -> None:
    """detect's stores (val and test) -> evaluate's merged result files -> a valid archive (W x H image)."""
    from pipeline.geometry.boxes import image_boxes
    from pipeline.kitti.labels import Labels, labels_to_columns
    from pipeline.store import DETECTIONS, StoreWriter
    from stages import evaluate

    h, w = 375, 1242
    boxes = np.array([[1.5, 1.6, 3.9, 1.0, 1.65, 20.0, 0.3], [1.5, 1.6, 3.9, -9.0, 1.65, 10.0, 1.2]], np.float32)
    bbox = image_boxes(boxes.astype(np.float64), kitti_calib, (h, w))  # the second box is clipped at the border
    gt = Labels(type=["Car"], truncated=[0.0], occluded=[0], alpha=[0.0], bbox=bbox[:1], dimensions=boxes[:1, :3],
                location=boxes[:1, 3:6], rotation_y=boxes[:1, 6])  # fmt: skip
    img = np.zeros((h, w, 3), np.uint8)
    with StoreWriter(tmp_path / "frames.zarr", FRAMES, producer="test", attrs={"classes": []}) as st:
        for split, ids in (("val", ["000007"]), ("test", ["000000", "000001"])):
            sw = st.split(split, ids, map_shape=(h, w))
            for i in range(len(ids)):
                extra = {"labels": labels_to_columns(gt)} if split == "val" else {}
                sw.write(i, left=img, right=img, calib=kitti_calib.as_array(), lidar=np.ones((3, 4), np.float32),
                         **extra)  # fmt: skip
    (tmp_path / "det").mkdir()
    with StoreWriter(tmp_path / "det" / "car.zarr", DETECTIONS, producer="detect", attrs={"classes": ["Car"]}) as st:
        for split, ids in (("val", ["000007"]), ("test", ["000000", "000001"])):
            sw = st.split(split, ids)
            for i in range(len(ids)):
                n = 2 if i == 0 else 0  # the second test frame has no detection: an empty file
                sw.write(i, boxes={"box": boxes[:n], "bbox": bbox[:n], "alpha": np.zeros(n, np.float32),
                                   "score": np.full(n, 0.9, np.float32), "type": np.zeros(n, np.uint8)},
                         seconds=np.float64(0.1))  # fmt: skip
    params = _params(tmp_path, ["profile=tiny"])
    params["paths"].update(detections_dir=str(tmp_path / "det"), metrics_dir=str(tmp_path / "metrics"),
                           plots_dir=str(tmp_path / "plots"))  # fmt: skip
    params["profile"]["stereo_groups"] = ["car"]
    evaluate.run(params)
    assert (tmp_path / "results" / "test" / "000001.txt").read_text() == ""
    summary = submission.run(params)
    assert summary == {"frames": 2, "detections": {"Car": 2}, "empty_frames": 1, "total_detections": 2}
    assert bbox[1, 0] == 0.0 and bbox[1, 2] > 0  # clipped to the image by detect, accepted by the validation
