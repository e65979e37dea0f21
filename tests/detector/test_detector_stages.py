"""The detector stages on a hand-made frames store with whole-scan LiDAR clouds (tiny profile, seconds)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from pipeline.detector.data import DetectorInputError
from pipeline.detector.lidar_clouds import write_lidar_clouds
from pipeline.kitti.labels import Labels, columns_to_labels, labels_to_columns
from pipeline.store import DETECTIONS, FRAMES, StoreReader, StoreWriter
from pipeline.train.errors import CheckpointError
from stages import detect, evaluate, train_detector
from stages.compose_params import compose

# the integration tier; the module fixture is built once: its tests share one xdist worker (--dist loadgroup)
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("detector_stages")]
ROOT = Path(__file__).resolve().parents[2]
H, W = 375, 1242


def _car_points(rng: np.random.Generator, box: np.ndarray, n: int = 150) -> np.ndarray:
    h, w, l, x, y, z, ry = box
    a = rng.uniform(-l / 2, l / 2, n)
    b = rng.uniform(-w / 2, w / 2, n)
    dy = rng.uniform(-h, 0, n)
    c, s = np.cos(ry), np.sin(ry)
    return np.column_stack([x + a * c + b * s, y + dy, z - a * s + b * c, np.full(n, 0.3)])


def _frame(rng: np.random.Generator, calib: Any) -> dict[str, Any]:
    n_cars = int(rng.integers(1, 3))
    boxes = np.array([[1.5, 1.6, 3.9, rng.uniform(-6, 6), 1.65, rng.uniform(8, 30), rng.uniform(-3, 3)]
                      for _ in range(n_cars)])  # fmt: skip
    ground = np.column_stack([rng.uniform(-20, 20, 1500), np.full(1500, 1.65), rng.uniform(3, 50, 1500),
                              np.full(1500, 0.2)])  # fmt: skip
    pts = np.concatenate([ground] + [_car_points(rng, b) for b in boxes]).astype(np.float32)
    labels = Labels(type=["Car"] * n_cars, truncated=np.zeros(n_cars), occluded=np.zeros(n_cars),
                    alpha=np.zeros(n_cars), bbox=np.tile([[500, 150, 600, 250]], (n_cars, 1)),
                    dimensions=boxes[:, :3], location=boxes[:, 3:6], rotation_y=boxes[:, 6])  # fmt: skip
    img = np.zeros((H, W, 3), np.uint8)
    return {"left": img, "right": img, "calib": calib.as_array(), "lidar": {"values": pts},
            "labels": labels_to_columns(labels), "plane": np.array([0.0, -1.0, 0.0, 1.65])}  # fmt: skip


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pipeline.geometry.calibration import Calibration
    from pipeline.kitti.calib import parse_calib
    from tests.conftest import KITTI_CALIB_000000

    calib = parse_calib(KITTI_CALIB_000000, "000000.txt")
    assert isinstance(calib, Calibration)
    root = tmp_path_factory.mktemp("det")
    rng = np.random.default_rng(0)
    with StoreWriter(root / "frames.zarr", FRAMES, producer="test", attrs={"classes": []}) as w:
        for split, n in (("train", 4), ("val", 2)):
            ids = [f"{split[0]}{i:05d}" for i in range(n)]
            sw = w.split(split, ids, map_shape=(H, W))
            for i in range(n):
                sw.write(i, **_frame(rng, calib))
    (root / "clouds").mkdir()
    write_lidar_clouds(root / "frames.zarr", root / "clouds" / "car.zarr", ["Car"])
    params = yaml.safe_load(compose(["profile=tiny"], conf_dir=ROOT / "conf"))
    params["paths"].update(frames=str(root / "frames.zarr"), clouds_dir=str(root / "clouds"),
                           detector_models=str(root / "models"), detections_dir=str(root / "det"), detection_results=str(root / "results"),
                           checkpoints_dir=str(root / "ckpt"), logs_dir=str(root / "logs"),
                           metrics_dir=str(root / "metrics"), plots_dir=str(root / "plots"))  # fmt: skip
    params["profile"]["stereo_groups"] = ["car"]
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    return root


def _params(root: Path) -> dict[str, Any]:
    return yaml.safe_load((root / "params.yaml").read_text())


@pytest.fixture()
def trained(workdir: Path) -> Path:
    """``workdir`` with its trained model: the one of test_train_detect_evaluate, else trained here."""
    if not (workdir / "models" / "car.pt").exists():
        train_detector.train("car", _params(workdir))
    return workdir


def test_train_detect_evaluate(workdir: Path) -> None:
    params = _params(workdir)
    train_detector.train("car", params)
    assert (workdir / "models" / "car.pt").is_file()
    assert not (workdir / "ckpt" / "detector_car").exists()
    detect.detect("car", params)
    store = StoreReader(workdir / "det" / "car.zarr", DETECTIONS)
    assert store.splits == ["val"] and store.attrs["classes"] == ["Car"]
    files = sorted((workdir / "det" / "car_txt" / "val").glob("*.txt"))
    assert [f.stem for f in files] == ["v00000", "v00001"]
    for f in files:  # KITTI result lines: 16 fields
        assert all(len(line.split()) == 16 for line in f.read_text().splitlines())
    # deterministic: a second run writes the same detections
    first = [f.read_text() for f in files]
    detect.detect("car", params)
    assert [f.read_text() for f in files] == first
    metrics = evaluate.run(params)
    saved = json.loads((workdir / "metrics" / "detection.json").read_text())
    assert (
        saved["classes"] == ["Car"] and "n_valid_gt" in saved and "scaled by data.synth.scale" in saved["height_rule"]
    )
    assert saved["min_height"] == [40 * 0.5, 25 * 0.5, 25 * 0.5]
    assert "seconds_per_frame" not in saved  # timings stay out of the committed metrics
    assert metrics["headline"]["Car"].keys() >= {"3d_R40_loose_moderate", "bev_R11_strict_moderate"}
    assert (workdir / "plots" / "detection" / "pr_Car.json").is_file()
    assert sorted(p.name for p in (workdir / "results" / "val").glob("*.txt")) == ["v00000.txt", "v00001.txt"]
    # the recall of the val GT boxes by the RPN's proposals and by the detections, counted over every GT Car
    frames = StoreReader(workdir / "frames.zarr", FRAMES).split("val")
    n_gt = sum(int(np.sum(columns_to_labels(frames.ragged("labels", i, "values"), frames.ragged("labels", i, "type")).type
                          == "Car")) for i in range(len(frames)))  # fmt: skip
    recall = saved["recall_val"]["car"]
    assert n_gt > 0 and recall["proposals"]["gt"] == recall["detections"]["gt"] == n_gt
    for r in recall.values():
        assert 0 <= r["recall_0.7"] <= r["recall_0.5"] <= 1


def test_a_cached_cloud_set_gives_the_stores_arrays_read_only(workdir: Path) -> None:
    """Training keeps each frame in memory after its first read, up to its budget: the same arrays as reading
    the stores, and an augmentation that wrote into a kept one in place fails loudly instead of changing the
    next epoch; frames beyond the budget are read again each time."""
    from pipeline.detector.data import CloudSet

    args = (workdir / "clouds" / "car.zarr", workdir / "frames.zarr", "train", ("Car",), True)
    plain, cached = CloudSet(*args), CloudSet(*args, cache_bytes=2**30)
    for i in range(len(plain)):
        a, b, again = plain[i], cached[i], cached[i]
        assert a.keys() == b.keys()
        for key, value in a.items():
            assert np.array_equal(value, b[key]) and np.array_equal(value, again[key]), key
        assert b["points"] is again["points"]  # read once
        with pytest.raises(ValueError, match="read-only"):
            b["points"][0, 0] = 1.0
        b["points"] = np.zeros((1, 4), np.float32)  # the sample dict is the caller's own
        assert cached[i]["points"].shape == a["points"].shape
    first = sum(v.nbytes for v in plain[0].values() if isinstance(v, np.ndarray))  # room for frame 0 alone
    small = CloudSet(*args, cache_bytes=first)
    kept = [small[i]["points"] is small[i]["points"] for i in range(len(plain))]
    assert kept[0] and not any(kept[1:]) and small.cached_bytes == first
    assert all(np.array_equal(small[i]["points"], plain[i]["points"]) for i in range(len(plain)))
    assert not any(plain[i]["points"] is plain[i]["points"] for i in range(len(plain)))  # no budget: no cache


def test_confidence_model_refuses_clouds_without_confidence(trained: Path, tmp_path: Path) -> None:
    params = _params(trained)
    model = trained / "models" / "car.pt"
    from pipeline.detector.model import load_detector, save_detector

    m, meta = load_detector(model)
    meta["channel"] = "confidence"  # as if trained on stereo clouds
    save_detector(tmp_path / "car.pt", m, {k: v for k, v in meta.items() if k not in ("kind", "config")})
    params["paths"]["detector_models"] = str(tmp_path)
    with pytest.raises(DetectorInputError, match="trained with the 4th point channel"):
        detect.detect("car", params)


def test_a_checkpoint_of_another_model_is_refused(workdir: Path, tmp_path: Path) -> None:
    import torch

    from pipeline.train.checkpoint import save_model

    other = tmp_path / "other.pt"
    save_model(other, torch.nn.Linear(2, 2), {"kind": "stereo"})
    from pipeline.detector.model import load_detector

    with pytest.raises(CheckpointError, match="not a PointRCNN"):
        load_detector(other)


@pytest.mark.slow
def test_training_killed_after_the_rpn_resumes_to_the_same_model(workdir: Path, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    import torch

    def run(params: dict[str, Any], name: str, kill_when: Path | None = None) -> Path:
        params["paths"]["detector_models"] = str(tmp_path / name)
        params["paths"]["checkpoints_dir"] = str(tmp_path / "ckpt")
        params["paths"]["logs_dir"] = str(tmp_path / f"logs_{name}")
        file = tmp_path / f"{name}.yaml"
        file.write_text(yaml.safe_dump(params))
        cmd = [sys.executable, "-m", "stages.train_detector", "--group", "car", "--params", str(file)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if kill_when is not None:
            while proc.poll() is None and not kill_when.exists():
                time.sleep(0.05)
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err.decode()[-3000:]
        return tmp_path / name / "car.pt"

    params = _params(workdir)
    params["profile"]["detector"]["rpn"]["epochs"] = 2
    clean = run(json.loads(json.dumps(params)), "clean")
    resumed = run(
        json.loads(json.dumps(params)), "resumed", kill_when=tmp_path / "ckpt" / "detector_car" / "rpn" / "last.pt"
    )
    a = torch.load(clean, weights_only=False)["state_dict"]
    b = torch.load(resumed, weights_only=False)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_training_under_torchrun_with_two_gloo_processes(trained: Path, tmp_path: Path) -> None:
    """profile.detector.nproc=2: both phases train under DDP (the RCNN beside a frozen RPN) in one
    process group, rank 0 writes a model with the single process's step counts, and detect runs on
    it. (With a group per phase, the second init_process_group left a rank waiting now and then.)"""
    import subprocess
    import sys

    from pipeline.detector.model import load_detector

    params = _params(trained)
    params["profile"]["detector"]["nproc"] = 2
    params["paths"].update(detector_models=str(tmp_path / "models"), checkpoints_dir=str(tmp_path / "ckpt"),
                           logs_dir=str(tmp_path / "logs"), detections_dir=str(tmp_path / "det"))  # fmt: skip
    file = tmp_path / "params.yaml"
    file.write_text(yaml.safe_dump(params))
    cmd = [sys.executable, "-m", "stages.train_detector", "--group", "car", "--params", str(file)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=600)
    assert proc.returncode == 0, proc.stderr.decode()[-3000:]
    _, meta = load_detector(tmp_path / "models" / "car.pt")
    _, single = load_detector(trained / "models" / "car.pt")
    assert (meta["rpn_steps"], meta["rcnn_steps"]) == (single["rpn_steps"], single["rcnn_steps"]) > (0, 0)
    assert not (tmp_path / "ckpt" / "detector_car").exists()
    assert (tmp_path / "logs" / "detector_car_rpn" / "metrics.json").is_file()
    detect.detect("car", params)
    assert len(list((tmp_path / "det" / "car_txt" / "val").glob("*.txt"))) == 2


def test_an_empty_cloud_gets_no_detections_and_is_counted(trained: Path, tmp_path: Path) -> None:
    from pipeline.store import CLOUDS

    workdir = trained
    src = StoreReader(workdir / "clouds" / "car.zarr", CLOUDS)
    out = tmp_path / "clouds" / "car.zarr"
    with StoreWriter(
        out, CLOUDS, producer="test", attrs={k: v for k, v in src.attrs.items() if k in ("source", "lidar_channel")}
    ) as w:
        for split in src.splits:
            r = src.split(split)
            sw = w.split(split, r.frame_ids)
            for i in range(len(r)):
                keep = slice(0, 0) if (split, i) == ("val", 0) else slice(None)
                sw.write(i, points={"values": r.ragged("points", i, "values")[keep], "kind": r.ragged("points", i, "kind")[keep]},
                         plane=r.frame("plane", i), plane_fallback=r.frame("plane_fallback", i), counts=r.frame("counts", i))  # fmt: skip
    params = _params(workdir)
    params["paths"].update(clouds_dir=str(tmp_path / "clouds"), detections_dir=str(tmp_path / "det"))
    params["paths"]["detector_models"] = str(workdir / "models")
    m, meta = __import__("pipeline.detector.model", fromlist=["load_detector"]).load_detector(
        workdir / "models" / "car.pt"
    )
    assert meta["channel"] == "lidar:one"
    summary = detect.detect("car", params)
    assert summary["val"]["empty_cloud_frames"] == 1
    assert (tmp_path / "det" / "car_txt" / "val" / "v00000.txt").read_text() == ""
