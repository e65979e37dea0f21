"""BEV views and the split vs single depth comparison: drawn from hand-made arrays and hand-made stores."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import fields
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import yaml

from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import stereo_baseline
from pipeline.kitti.calib import parse_calib
from pipeline.kitti.labels import CLASSES, Labels, labels_to_columns
from pipeline.report.figures import bev_view, depth_comparison
from pipeline.report.scenes import SceneInputs, car_points, scene_figures
from pipeline.store import CLOUDS, DETECTIONS, DISPARITY, FRAMES, MASKS, StoreWriter
from stages.config import PathsConfig
from tests.conftest import KITTI_CALIB_000000

CAR = np.array([1.5, 1.6, 3.9, 0.0, 1.65, 15.0, -np.pi / 2])  # h w l x y z ry: facing away, 15 m ahead


def _rgb(path: Path) -> np.ndarray:
    img = mpimg.imread(path)
    assert img.ndim == 3
    return img[..., :3]


def _red(img: np.ndarray) -> np.ndarray:
    return (img[..., 0] > 0.75) & (img[..., 1] < 0.25) & (img[..., 2] < 0.25)


def _green(img: np.ndarray) -> np.ndarray:
    return (img[..., 1] > 0.55) & (img[..., 0] < 0.2) & (img[..., 2] < 0.2)


def _near(img: np.ndarray, rgb: tuple[float, float, float]) -> int:
    return int((np.abs(img - np.asarray(rgb)).max(axis=-1) < 0.08).sum())


def test_bev_view_draws_gt_red_left_and_detections_green_right(tmp_path: Path) -> None:
    gt = CAR.copy()
    gt[3] = -10.0
    det = CAR.copy()
    det[3] = 10.0
    out = tmp_path / "bev.png"
    extent = ((-15.0, 15.0), (5.0, 25.0))
    assert bev_view(np.zeros((0, 3)), np.zeros(0), gt[None], det[None], out, "t", np.array([0.9]), extent)
    img = _rgb(out)
    red, green = np.nonzero(_red(img)), np.nonzero(_green(img))
    assert len(red[0]) > 50 and len(green[0]) > 50
    # x grows to the right: the GT car at x = -10 m is left of the detection at x = +10 m, both at one z
    assert red[1].mean() + 100 < green[1].mean()
    assert abs(np.median(red[0]) - np.median(green[0])) < 15
    # no detections: no green box; no GT: no red box
    only_gt = tmp_path / "gt.png"
    assert bev_view(np.zeros((0, 3)), np.zeros(0), gt[None], np.zeros((0, 7)), only_gt, "t", extent=extent)
    assert _red(_rgb(only_gt)).sum() > 50 and _green(_rgb(only_gt)).sum() < 5
    # nothing at all to draw: no file
    assert not bev_view(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 7)), np.zeros((0, 7)), tmp_path / "x.png", "t")
    assert not (tmp_path / "x.png").exists()
    with pytest.raises(ValueError, match="confidence has 1 values for 2 points"):
        bev_view(np.zeros((2, 3)), np.zeros(1), gt[None], det[None], out, "t")


def test_bev_view_colours_points_by_confidence(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-3, 3, 3000), np.full(3000, 1.0), rng.uniform(10, 20, 3000)])
    counts = {}
    for conf in (0.0, 1.0):
        out = tmp_path / f"c{conf}.png"
        assert bev_view(points, np.full(3000, conf), CAR[None], np.zeros((0, 7)), out, "t")
        img = _rgb(out)
        counts[conf] = (_near(img, (0.267, 0.005, 0.329)), _near(img, (0.993, 0.906, 0.144)))  # viridis 0 and 1
    # confidence 0 paints the points dark purple, confidence 1 yellow (the colour bar holds a little of both)
    assert counts[0.0][0] > counts[1.0][0] + 500 and counts[1.0][1] > counts[0.0][1] + 500


def test_depth_comparison_reports_the_share_of_points_in_the_box(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    inside = np.column_stack([rng.uniform(-0.7, 0.7, 100), rng.uniform(0.3, 1.6, 100), rng.uniform(13.2, 16.8, 100)])
    smeared = inside.copy()
    smeared[:50, 2] += 8.0  # half the points 8 m too far: out of the box
    out = tmp_path / "fig1.png"
    shares = depth_comparison([("single", smeared), ("split", inside)], CAR, out, "one car")
    assert shares == [0.5, 1.0] and out.read_bytes()[:4] == b"\x89PNG"
    # the box footprint is widened by 0.3 m: a point 0.2 m beside the car counts, 0.5 m does not
    beside = np.array([[1.0, 1.0, 15.0], [1.3, 1.0, 15.0]])
    assert depth_comparison([("a", beside)], CAR, tmp_path / "b.png", "t") == [0.5]
    assert depth_comparison([("a", np.zeros((0, 3))), ("b", np.zeros((0, 3)))], CAR, tmp_path / "n.png", "t") is None


def _calib() -> Calibration:
    calib = parse_calib(KITTI_CALIB_000000, "000000.txt")
    assert isinstance(calib, Calibration)
    return calib


def _car_pixels(calib: Calibration, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the pixels that see the car's central cross-section (x in +-0.5 m, y 0.5..1.4 m) at 15 m."""
    f, cu, cv = calib.P2[0, 0], calib.P2[0, 2], calib.P2[1, 2]
    v, u = np.mgrid[: shape[0], : shape[1]]
    return (np.abs(u - cu) <= f * 0.5 / 15) & (v >= cv + f * 0.5 / 15) & (v <= cv + f * 1.4 / 15)


@pytest.fixture(scope="module")
def stores(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("scenes")
    calib = _calib()
    shape = (375, 1242)
    ids = ["000007", "000008", "000009"]
    ped = np.array([1.7, 0.6, 0.8, 5.0, 1.65, 10.0, 0.0])
    frame_boxes = {"000007": [], "000008": [CAR, ped], "000009": [CAR]}  # frame 7 has no car
    with StoreWriter(root / "frames.zarr", FRAMES, producer="test", attrs={"classes": list(CLASSES)}) as w:
        split = w.split("val", ids, map_shape=shape)
        for i, f in enumerate(ids):
            boxes = np.array(frame_boxes[f]).reshape(-1, 7)
            n = len(boxes)
            labels = Labels(type=np.array(["Car", "Pedestrian"][:n]), truncated=np.zeros(n, np.float32),
                            occluded=np.zeros(n, np.int8), alpha=np.zeros(n, np.float32),
                            bbox=np.tile(np.float32([500, 150, 600, 250]), (n, 1)),
                            dimensions=boxes[:, :3].astype(np.float32), location=boxes[:, 3:6].astype(np.float32),
                            rotation_y=boxes[:, 6].astype(np.float32))  # fmt: skip
            img = np.zeros((*shape, 3), np.uint8)
            split.write(i, left=img, right=img, calib=calib.as_array(), lidar={"values": np.zeros((0, 4), np.float32)},
                        labels=labels_to_columns(labels))  # fmt: skip
    (root / "clouds").mkdir()
    rng = np.random.default_rng(2)
    with StoreWriter(root / "clouds/car.zarr", CLOUDS, producer="test", attrs={"group": "car"}) as w:
        split = w.split("val", ids)
        for i in range(len(ids)):
            pts = np.column_stack(
                [rng.uniform(-5, 5, 200), np.ones(200), rng.uniform(5, 30, 200), rng.uniform(0, 1, 200)]
            )
            split.write(i, points={"values": pts.astype(np.float32), "kind": np.zeros(200, np.uint8)},
                        plane=np.array([0.0, -1.0, 0.0, 1.65]), plane_fallback=False, counts=np.array([200, 0, 200]))  # fmt: skip
    (root / "detections").mkdir()
    with StoreWriter(root / "detections/car.zarr", DETECTIONS, producer="test", attrs={"classes": ["Car"]}) as w:
        split = w.split("val", ids)
        for i in range(len(ids)):
            split.write(i, boxes={"box": CAR[None].astype(np.float32), "bbox": np.float32([[500, 150, 600, 250]]),
                                  "alpha": np.zeros(1, np.float32), "score": np.float32([0.8]),
                                  "type": np.zeros(1, np.uint8)}, seconds=0.01)  # fmt: skip
    car = _car_pixels(calib, shape)
    with StoreWriter(root / "masks_gt.zarr", MASKS, producer="test", attrs={"classes": ["Car", "Pedestrian"]}) as w:
        split = w.split("val", ids, map_shape=shape)
        for i, f in enumerate(ids):
            has_car = f != "000007"
            instance = np.where(car & has_car, 1, 0).astype(np.uint16)
            k = int(has_car)
            split.write(i, instance=instance, instances={"type": np.zeros(k, np.uint8),
                        "label_index": np.zeros(k, np.int32), "score": np.ones(k, np.float32)})  # fmt: skip
    fu_b = calib.P2[0, 0] * stereo_baseline(calib)
    checker = (np.indices(shape).sum(axis=0) % 2).astype(bool)
    for name, far in (("split", 15.0), ("single", 25.0)):  # "single": every other pixel 10 m too far
        (root / name).mkdir()
        depth = np.where(checker, far, 15.0)
        with StoreWriter(root / name / "car.zarr", DISPARITY, producer="test") as w:
            split = w.split("val", ids, map_shape=shape)
            for i in range(len(ids)):
                split.write(i, disparity=(fu_b / depth).astype(np.float32), confidence=np.ones(shape, np.float32),
                            seconds=0.1)  # fmt: skip
    return root


def _inputs(root: Path, **kw: object) -> SceneInputs:
    base = dict(frames=str(root / "frames.zarr"), clouds_dir=str(root / "clouds"),
                detections_dir=str(root / "detections"), class_groups={"car": ["Car"], "ped_cyc": ["Pedestrian"]},
                bev_frames=2, masks_gt=str(root / "masks_gt.zarr"))  # fmt: skip
    return SceneInputs(**{**base, **kw})  # type: ignore[arg-type]


def test_scene_figures_from_stores(stores: Path, tmp_path: Path) -> None:
    compare = [("single decoder", str(stores / "single")), ("split decoders", str(stores / "split"))]
    names, skipped = scene_figures(_inputs(stores, compare=compare), tmp_path)
    # the first val frames with a car's GT box come first (frame 7 has none)
    assert names == ["bev_car_000008.png", "bev_car_000009.png", "fig1_depth_car.png"]
    for name in names:
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    # ped_cyc has no clouds store: skipped, naming the missing store
    assert set(skipped) == {"bev_ped_cyc"} and "no clouds store" in skipped["bev_ped_cyc"]
    # no second experiment's disparity: the comparison is skipped with the reason
    names, skipped = scene_figures(_inputs(stores, bev_frames=0, compare=compare[:1], compare_why_not="one only"),
                                   tmp_path / "none")  # fmt: skip
    assert names == [] and skipped == {"fig1_depth": "one only"}
    names, skipped = scene_figures(_inputs(stores, bev_frames=0, compare=[("a", str(stores / "split")),
                                                                           ("b", str(stores / "absent"))]), tmp_path)  # fmt: skip
    assert names == [] and "no disparity store of 'b'" in skipped["fig1_depth"]


def test_car_points_are_the_masked_pixels_back_projected(stores: Path) -> None:
    calib = _calib()
    shape = (375, 1242)
    car = _car_pixels(calib, shape)
    disparity = np.full(shape, calib.P2[0, 0] * stereo_baseline(calib) / 15.0, np.float32)
    pts = car_points(disparity, car.astype(np.uint16), 1, calib)
    assert len(pts) == car.sum() and np.allclose(pts[:, 2], 15.0, atol=0.01)  # P2 holds camera 2's small offset
    assert np.all(np.abs(pts[:, 0]) < 0.6) and np.all((pts[:, 1] > 0.4) & (pts[:, 1] < 1.5))
    with pytest.raises(ValueError, match="differ in shape"):
        car_points(disparity[:10], car.astype(np.uint16), 1, calib)


@pytest.mark.integration
def test_report_stage_draws_the_bev_views_and_with_a_second_disparity_fig1(stores: Path, tmp_path: Path) -> None:
    from stages import report as report_stage
    from tests.report.test_report_tables import params

    p = params("none", 0)
    p["paths"] = {f.name: str(tmp_path / f.name) for f in fields(PathsConfig)}
    p["paths"].update(frames=str(stores / "frames.zarr"), clouds_dir=str(stores / "clouds"),
                      detections_dir=str(stores / "detections"), masks_gt=str(stores / "masks_gt.zarr"),
                      disparity_dir=str(stores / "split"))  # fmt: skip
    p["profile"] = {**p.get("profile", {}), "stereo_groups": ["car"]}
    p["class_groups"] = {"car": ["Car"], "ped_cyc": ["Pedestrian", "Cyclist"]}
    p["stereo"] = {"model": {"split": True}}
    p["report"] = {"dir": str(tmp_path / "report"), "bev_frames": 1}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(p))
    assert report_stage.main(["--params", str(tmp_path / "params.yaml")]) == 0
    text = (tmp_path / "report/report.md").read_text()
    assert "![bev_car_000008.png](bev_car_000008.png)" in text and not (tmp_path / "report/bev_car_000009.png").exists()
    assert "skipped fig1_depth: needs the disparity stores of a split and a single-decoder experiment" in text
    # this run has split decoders: the other experiment's single-decoder disparity completes Fig. 1
    args = ["--params", str(tmp_path / "params.yaml"), "--single-disparity", str(stores / "single")]
    assert report_stage.main(args) == 0
    assert "![fig1_depth_car.png](fig1_depth_car.png)" in (tmp_path / "report/report.md").read_text()


GIT = ["git", "-c", "user.name=test", "-c", "user.email=test@example.invalid"]


def _git_dvc(args: list[str], cwd: Path) -> str:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{' '.join(args)}: {proc.stdout[-2000:]} {proc.stderr[-2000:]}"
    return proc.stdout.strip()


def _repo_with_disparity(stores: Path, tmp_path: Path) -> tuple[Path, str, str]:
    """A git + DVC repository whose first commit tracks the "single" disparity folder at disp/ and whose
    second tracks the "split" one there: returns the repository and the two commits."""
    repo = tmp_path / "repo"
    repo.mkdir()
    _git_dvc(["git", "init", "-q"], repo)
    _git_dvc(["dvc", "init", "-q"], repo)
    _git_dvc(["dvc", "config", "core.analytics", "false"], repo)
    revs = []
    for name in ("single", "split"):
        shutil.rmtree(repo / "disp", ignore_errors=True)
        shutil.copytree(stores / name, repo / "disp")
        _git_dvc(["dvc", "add", "-q", "disp"], repo)
        _git_dvc(["git", "add", "-A"], repo)
        _git_dvc([*GIT, "commit", "-q", "-m", name], repo)
        revs.append(_git_dvc(["git", "rev-parse", "HEAD"], repo))
    return repo, revs[0], revs[1]


@pytest.mark.integration
def test_fetch_disparity_reads_an_earlier_commits_store_from_the_dvc_cache(stores: Path, tmp_path: Path) -> None:
    from pipeline.store import StoreReader
    from stages.report import fetch_disparity

    repo, single_rev, _ = _repo_with_disparity(stores, tmp_path)
    got = fetch_disparity(single_rev, "disp", tmp_path / "got", repo=str(repo))
    want = StoreReader(stores / "single" / "car.zarr", DISPARITY).split("val")
    have = StoreReader(got / "car.zarr", DISPARITY).split("val")  # the workspace holds "split": not read
    assert have.frame_ids == want.frame_ids
    for i in range(len(want.frame_ids)):
        assert np.array_equal(have.map("disparity", i), want.map("disparity", i))
    with pytest.raises(FileNotFoundError, match=r"no disparity store nowhere/car.zarr at revision " + single_rev):
        fetch_disparity(single_rev, "nowhere", tmp_path / "none", repo=str(repo))


@pytest.mark.integration
def test_report_draws_fig1_beside_the_least_different_experiment_of_the_other_kind(
    stores: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from stages import report as report_stage
    from tests.report.test_report_tables import _rev, params

    repo, single_rev, split_rev = _repo_with_disparity(stores, tmp_path)
    p = params("none", 0)  # this run: split decoders, its disparity in the workspace (the "split" store)
    p["paths"] = {f.name: str(tmp_path / f.name) for f in fields(PathsConfig)}
    p["paths"].update(frames=str(stores / "frames.zarr"), clouds_dir=str(stores / "clouds"),
                      detections_dir=str(stores / "detections"), masks_gt=str(stores / "masks_gt.zarr"),
                      disparity_dir="disp")  # fmt: skip
    p["profile"] = {**p.get("profile", {}), "stereo_groups": ["car"]}
    p["class_groups"] = {"car": ["Car"]}
    p["report"] = {"dir": str(tmp_path / "report"), "bev_frames": 0}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(p))
    single = {**params("hd3_baseline", 0), "paths": {"disparity_dir": "disp"}}
    # another seed, otherwise the closest of all (only the decoder kind differs): the seed rules it out
    other_seed = {**params("none", 1), "stereo": {"model": {"split": False}, "loss": {"alpha": 0.1}},
                  "paths": {"disparity_dir": "disp"}}  # fmt: skip
    further = {**params("hd3_baseline", 0, profile="paper"), "paths": {"disparity_dir": "disp"}}
    shown = [{**_rev("main", p, {}), "rev": split_rev, "experiments": [
        {"revs": [{**_rev("hd3b-s1", other_seed, {}), "rev": "0" * 40}], "name": "hd3b-s1"},  # another seed
        {"revs": [{**_rev("hd3b-paper", further, {}), "rev": "1" * 40}], "name": "hd3b-paper"},  # one more param off
        {"revs": [{**_rev("hd3b-s0", single, {}), "rev": single_rev}], "name": "hd3b-s0"},
    ]}]  # fmt: skip
    (tmp_path / "shown.json").write_text(json.dumps(shown))
    monkeypatch.chdir(repo)
    assert (
        report_stage.main(["--params", str(tmp_path / "params.yaml"), "--exp-show", str(tmp_path / "shown.json")]) == 0
    )
    md = (tmp_path / "report/report.md").read_text()
    assert "![fig1_depth_car.png](fig1_depth_car.png)" in md
    # naming the experiment of the other seed instead: its commit does not exist, so the figure is skipped
    assert report_stage.main(["--params", str(tmp_path / "params.yaml"), "--exp-show", str(tmp_path / "shown.json"),
                              "--compare-with", "hd3b-s1"]) == 0  # fmt: skip
    md = (tmp_path / "report/report.md").read_text()
    assert "fig1_depth_car.png)" not in md and "at revision " + "0" * 40 in md
    with pytest.raises(SystemExit, match="no such experiment"):
        report_stage.main(["--params", str(tmp_path / "params.yaml"), "--exp-show", str(tmp_path / "shown.json"),
                           "--compare-with", "nope"])  # fmt: skip
