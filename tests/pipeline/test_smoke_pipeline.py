"""Whole-pipeline smoke run: real `dvc repro` of every stage on a tiny synthetic dataset, then the
caching contract (nothing re-runs; a stereo override re-runs only stereo stages).

The project is built and committed once per test run (``pristine``: the first xdist worker to need it builds
it, the other waits for it and reuses it; tests/shared.py). Its tests come in two xdist groups, one per worker
under ``--dist loadgroup``, each on its own copy (``built``); each test starts from the commit (``project``:
tracked files from git, outputs from the DVC cache), so the tests hold in any order and alone."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
import yaml

from pipeline.store import DETECTIONS, StoreReader
from stages.compose_params import compose
from tests.shared import built_once, copy_project, seed_numba_cache
from tests.stage_deps import import_closure, stage_modules
from tests.stage_params import stages_reached

# the integration tier (tests/tiers.py); its tests in two xdist groups (SMOKE, OVERRIDES) of about equal length
pytestmark = pytest.mark.integration
SMOKE = pytest.mark.xdist_group("smoke")  # the build, the checks of the built project, the run cache
OVERRIDES = pytest.mark.xdist_group("smoke-overrides")  # stereo and masks overrides, shards
ROOT = Path(__file__).resolve().parents[2]
# The tiny stereo network (two training steps) predicts no valid disparity, so stereo clouds would be
# empty and the detector would have nothing to train on: the smoke run's clouds come from the LiDAR
# (clouds.source=lidar, the upper-bound source). Stereo clouds are built and checked in tests/clouds.
# The detector trains in one process (profile.detector.nproc=1; the tiny profile inherits 2 from cpu_small):
# training under torchrun is tests/detector's, and the smoke run trains the detector twice.
TINY = ["profile=tiny", "data.synth.n_train=4", "data.synth.n_val=2", "data.synth.n_test=2",
        "data.synth.scale=0.25", "clouds.source=lidar", "profile.detector.nproc=1"]


def _run(args: list[str], cwd: Path) -> str:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)  # set by this process's import of pipeline: the project picks its own
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{' '.join(args)} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    return proc.stdout


def _build(repo: Path) -> None:
    for name in ("pipeline", "stages", "conf", "dvc.yaml", ".dvc", ".dvcignore", ".gitignore"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, repo / name, ignore=shutil.ignore_patterns("__pycache__", "tmp", "cache"))
        else:
            shutil.copy2(src, repo / name)
    (repo / "params.yaml").write_text(compose(TINY, conf_dir=ROOT / "conf"))
    seed_numba_cache(ROOT, repo)  # the kernels this checkout compiled so far need not be compiled again
    _run(["git", "init", "-q"], repo)
    _run(["dvc", "repro"], repo)
    _run(["git", "add", "-A"], repo)
    _run(["git", "-c", "user.name=test", "-c", "user.email=test@example.invalid", "commit", "-qm", "tiny"], repo)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny project after its `dvc repro`, committed: built once per test run, never changed."""
    return built_once(tmp_path_factory, "smoke-project", _build)


@pytest.fixture(scope="module")
def built(pristine: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """This worker's working copy of the pristine project."""
    return copy_project(pristine, tmp_path_factory.mktemp("smoke") / "project")


@pytest.fixture
def project(built: Path) -> Path:
    """The built project at its commit (the tiny defaults, every output in place), whatever an earlier test left.

    What a test changes shows in git: params.yaml, dvc.lock (an `exp run` or `repro` writes the stages it
    ran), a code edit. Then the tracked files come back from git and the outputs from the DVC cache."""
    if _run(["git", "status", "--porcelain"], built):
        _run(["git", "reset", "-q", "--hard"], built)
        _run(["git", "clean", "-qfd"], built)
        _run(["dvc", "checkout", "--force"], built)
        assert json.loads(_run(["dvc", "status", "--json"], built)) == {}
    return built


@SMOKE
def test_every_stage_ran_and_wrote_its_outputs(project: Path) -> None:
    data = project / "data"
    assert (data / "raw/synthetic/ImageSets/train.txt").read_text().split() == ["000000", "000001", "000002", "000003"]
    for store in ("derived/frames.zarr", "derived/depth_gt.zarr", "derived/masks_gt.zarr", "derived/disparity/car.zarr"):
        assert (data / store / "zarr.json").is_file(), store
    assert (data / "models/stereo/car.pt").is_file()
    metrics = json.loads((data / "metrics/stereo.json").read_text())
    # the two-step tiny network may predict no valid disparity at all: then there is no EPE, and the
    # pixels it missed are counted as invalid predictions (never scored as if they were right)
    counts = metrics["counts"]["disparity"]["all"]
    assert counts["evaluated"] + counts["invalid_pred"] > 0
    assert (metrics["epe"] is None) == (counts["evaluated"] == 0)
    assert metrics["epe"] is None or (metrics["epe"] > 0 and 0 <= metrics["d1"] <= 1)
    timing = json.loads((data / "derived/disparity/timing.json").read_text())  # timings stay out of the metrics
    assert timing["groups"]["car"]["network_seconds_per_frame"] > 0 and "seconds_per_frame" not in metrics
    assert metrics["baselines"]["constant"]["epe"] > 0 and metrics["baselines"]["sgbm"]["epe"] > 0
    assert set(metrics["absrel"]) == {"all", "fg", "fg_far"} and set(metrics["silog"]) == {"all", "fg", "fg_far"}
    assert "spearman" in metrics["confidence"]
    assert (data / "plots/stereo/confidence_car.csv").read_text().startswith("confidence_lo,")
    assert (data / "logs/stereo_car/metrics.json").is_file()
    # test-time masks (masks=learned by default), clouds, export
    assert (data / "models/seg.pt").is_file() and (data / "derived/masks_pred.zarr/zarr.json").is_file()
    assert (data / "logs/seg/metrics.json").is_file()
    seg = json.loads((data / "metrics/segmentation.json").read_text())
    assert seg["masks"] == "learned" and seg["split"] == "val" and "background" in seg["iou"]
    assert set(seg["foreground"]) >= {"foreground", "car"}
    clouds = json.loads((data / "metrics/clouds.json").read_text())
    assert clouds["masks"] == "learned" and clouds["oracle"] is False and clouds["source"] == "lidar"
    assert clouds["group"] == "car" and clouds["val"]["frames"] == 2 and clouds["frames_with_gt_plane"] == 2
    assert clouds["plane_fallback_frames"] >= 0 and clouds["splits"]["train"]["frames"] == 4
    assert (data / "derived/clouds/car.zarr/zarr.json").is_file()
    export = data / "derived/kitti_export/car"
    assert sorted(p.stem for p in (export / "training/velodyne").glob("*.bin")) == [f"{i:06d}" for i in range(6)]
    assert (export / "ImageSets/val.txt").read_text().split() == ["000004", "000005"]
    assert len(list((export / "training/planes").glob("*.txt"))) == 6
    # detector (tiny profile): model, detections, KITTI result files merged over groups, detection metrics
    assert (data / "models/detector/car.pt").is_file() and (data / "logs/detector_car_rcnn/metrics.json").is_file()
    assert (data / "derived/detections/car.zarr/zarr.json").is_file()
    for results in ("derived/detections/car_txt/val", "derived/kitti_results/val"):
        assert sorted(p.stem for p in (data / results).glob("*.txt")) == ["000004", "000005"], results
    det = json.loads((data / "metrics/detection.json").read_text())
    assert det["classes"] == ["Car"] and det["n_frames"] == 2 and det["min_height"] == [10.0, 6.25, 6.25]
    assert "scaled by data.synth.scale=0.25" in det["height_rule"]
    assert set(det["n_valid_gt"]["Car"]) == {"easy", "moderate", "hard"}
    assert 0 <= det["ap"]["Car"]["loose"]["3d"]["R40"]["moderate"] <= 100
    assert "seconds_per_frame" not in det  # timings live in the detections store, not in git
    assert StoreReader(data / "derived/detections/car.zarr", DETECTIONS).attrs["summary"]["val"]["seconds_per_frame"] > 0
    assert (data / "plots/detection/pr_Car.json").is_file()
    # the report of the run, and the submission archive of the unlabelled test split
    report = (data / "report/report.md").read_text()
    assert "Table IV" in report and (data / "report/pr_Car.png").is_file()
    assert (data / "report/bev_car_000004.png").is_file() and "![bev_car_000004.png]" in report
    # Fig. 5 needs scored pixels, which the untrained tiny network may not give: drawn, or skipped with the reason
    assert (data / "report/fig5_confidence_car.png").is_file() or "skipped fig5: no confidence bins" in report
    test_ids = (data / "raw/synthetic/ImageSets/test.txt").read_text().split()
    assert len(test_ids) == 2 and sorted(p.stem for p in (data / "derived/kitti_results/test").glob("*.txt")) == test_ids
    name = yaml.safe_load((project / "params.yaml").read_text())["submission"]["name"]
    with zipfile.ZipFile(data / "submission" / f"{name}.zip") as archive:
        assert sorted(archive.namelist()) == [f"{i}.txt" for i in test_ids]


@SMOKE
def test_second_repro_runs_nothing(project: Path) -> None:
    out = _run(["dvc", "repro"], project)
    assert "Running stage" not in out


@SMOKE
def test_lock_hashes_only_tracked_files_of_code_folders(project: Path) -> None:
    """numba caches, __pycache__ and *.pyc never enter a folder dependency's hash (same on every machine)."""
    lock = yaml.safe_load((project / "dvc.lock").read_text())["stages"]
    assert list((project / ".cache" / "numba").rglob("*.nbi")), "the run compiled numba kernels into .cache/"
    folders = 0
    for stage in lock.values():
        for dep in stage["deps"]:
            if dep["path"].split("/")[0] in ("pipeline", "stages") and "nfiles" in dep:
                tracked = _run(["git", "ls-files", dep["path"]], project).split()
                assert dep["nfiles"] == len(tracked), (dep["path"], dep["nfiles"], len(tracked))
                folders += 1
    assert folders > 0


@SMOKE
def test_an_edit_deep_in_the_graph_reruns_exactly_the_stages_that_import_it(project: Path) -> None:
    edited = "pipeline/geometry/boxes.py"
    expected = {s for s, m in stage_modules(project / "dvc.yaml").items() if edited in import_closure(m, project)}
    assert {"synthesize", "mask_gt"} <= expected and "depth_gt" not in expected
    path = project / edited
    original = path.read_text()
    try:
        path.write_text(original + "\n# an edit\n")
        changed = set(json.loads(_run(["dvc", "status", "--json"], project)))
        # foreach stages report as name@item
        assert {s.split("@")[0] for s in changed} == expected, changed
    finally:
        path.write_text(original)
    assert json.loads(_run(["dvc", "status", "--json"], project)) == {}
    # each ablation row's params (conf/ablation) flag exactly the stages tests/stage_params.py predicts
    params = project / "params.yaml"
    original = params.read_text()
    try:
        for row in sorted(p.stem for p in (ROOT / "conf/ablation").glob("*.yaml")):
            composed = compose([*TINY, f"ablation={row}"], conf_dir=ROOT / "conf")
            params.write_text(composed)
            predicted = stages_reached(yaml.safe_load(original), yaml.safe_load(composed), project / "dvc.yaml")
            assert set(json.loads(_run(["dvc", "status", "--json"], project))) == predicted, row
    finally:
        params.write_text(original)
    assert json.loads(_run(["dvc", "status", "--json"], project)) == {}


@OVERRIDES
def test_stereo_override_reruns_only_stereo_stages(project: Path) -> None:
    params = project / "params.yaml"
    original = params.read_text()
    try:
        # `dvc exp run -S` composes conf/ with the overrides (Hydra) and re-runs only what depends on them
        overrides = [arg for o in [*TINY, "stereo=hd3_single"] for arg in ("-S", o)]
        # the README's dry run of an override: compose it into params.yaml, then `dvc repro --dry`
        # (`dvc exp run --dry` fails in DVC: it dry-runs in a temporary copy that holds no outputs)
        _run(["python", "-m", "stages.compose_params", *TINY, "stereo=hd3_single"], project)
        dry = _run(["dvc", "repro", "--dry"], project)
        params.write_text(original)
        out = _run(["dvc", "exp", "run", *overrides], project)
        ran = set(re.findall(r"Running stage '([^']+)'", out))
        # the dry run names the stages the override changes directly; those after them follow
        # (the report reads stereo.model.split too, to label its rows)
        assert set(re.findall(r"Running stage '([^']+)'", dry)) == {"train_stereo@car", "report"}
        # the stages after the disparity (clouds, export, detector) follow; nothing before the stereo model runs
        assert {"train_stereo@car", "infer_stereo", "clouds", "report"} <= ran, out
        assert not ran & {"synthesize", "ingest", "depth_gt", "mask_gt", "train_seg", "segment@learned"}, out
        # the smoke run's clouds come from the LiDAR: clouds re-runs on the new disparity, writes the same
        # store, and everything after it comes from the cache
        assert not ran & {"export_clouds", "train_detector@car", "detect@car", "evaluate"}, out
        assert yaml.safe_load(params.read_text())["stereo"]["name"] == "hd3_single"
        shown = _run(["dvc", "exp", "show", "--json"], project)
        assert "hd3_single" in shown and "epe" in shown
        # upstream params changes are seen at the stage that reads them (downstream follows on repro)
        params.write_text(compose([*TINY, "stereo=hd3_single", "depth_gt.method=fast"], conf_dir=ROOT / "conf"))
        assert set(json.loads(_run(["dvc", "status", "--json"], project))) == {"depth_gt"}
        params.write_text(compose([*TINY, "stereo=hd3_single", "mask_gt.lift=0.1"], conf_dir=ROOT / "conf"))
        assert set(json.loads(_run(["dvc", "status", "--json"], project))) == {"mask_gt"}
        params.write_text(compose([*TINY, "data.synth.seed=5"], conf_dir=ROOT / "conf"))
        assert "synthesize" in json.loads(_run(["dvc", "status", "--json"], project))
    finally:
        params.write_text(original)


@OVERRIDES
def test_masks_override_reruns_only_the_stages_from_the_masks_on(project: Path) -> None:
    """The stereo models are trained on GT masks: a test-time masks source re-runs infer_stereo onwards only."""
    params = project / "params.yaml"
    original = params.read_text()
    before = {"synthesize", "ingest", "depth_gt", "mask_gt", "train_stereo@car", "train_seg", "segment@learned"}
    try:  # from the defaults (the fixture: whatever stereo model an earlier test left)
        for source, producer in (("labels", set()), ("external", {"masks_external@external"})):
            # composed into params.yaml as `dvc exp run -S` does (that path is the stereo override's test), then
            # up to export_clouds (the clouds and their export): every stage before the masks is upstream of it
            params.write_text(compose([*TINY, f"masks={source}"], conf_dir=ROOT / "conf"))
            out = _run(["dvc", "repro", "export_clouds"], project)
            ran = set(re.findall(r"Running stage '([^']+)'", out))
            assert producer | {"infer_stereo", "clouds", "export_clouds"} <= ran, out
            assert not ran & before, out
            clouds = json.loads((project / "data/metrics/clouds.json").read_text())
            assert clouds["oracle"] is (source == "labels") and clouds["masks"].startswith(source)
        store = project / "data/derived/masks_external.zarr"
        assert (store / "zarr.json").is_file() and json.loads((store / "zarr.json").read_text())["attributes"]["source"] == "external"
    finally:
        params.write_text(original)


@OVERRIDES
def test_shard_stages_run_side_by_side_and_merge_to_the_same_outputs(project: Path) -> None:
    """fanout.shards=[0,1] as the README runs it: the two inference shards as two `dvc repro -s` side by
    side, then `dvc repro`. The merged metrics equal those of one shard, and no training stage re-runs."""
    params = project / "params.yaml"
    original = params.read_text()
    metrics = ("stereo.json", "clouds.json", "detection.json")
    try:
        before = {m: json.loads((project / "data/metrics" / m).read_text()) for m in metrics}  # one shard (the fixture)
        params.write_text(compose([*TINY, "fanout.shards=[0,1]"], conf_dir=ROOT / "conf"))
        env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
        env.pop("NUMBA_CACHE_DIR", None)
        procs = {k: subprocess.Popen(["dvc", "repro", "-s", f"infer_stereo_shard@{k}"], cwd=project, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for k in (0, 1)}  # fmt: skip
        for k, proc in procs.items():
            out, _ = proc.communicate(timeout=600)
            if proc.returncode != 0 and "Unable to acquire lock" in out:
                # the two took DVC's repository lock at the same moment (its retry is short on a loaded
                # machine): the one refused runs again, as a user would (the other has run meanwhile)
                out = _run(["dvc", "repro", "-s", f"infer_stereo_shard@{k}"], project)
            else:
                assert proc.returncode == 0, out
        lock = yaml.safe_load((project / "dvc.lock").read_text())["stages"]
        assert {"infer_stereo_shard@0", "infer_stereo_shard@1"} <= set(lock)
        out = _run(["dvc", "repro"], project)
        ran = set(re.findall(r"Running stage '([^']+)'", out))
        fanned = {"infer_stereo", "clouds_shard@0", "clouds_shard@1", "clouds", "detect_shard@car-0",
                  "detect_shard@car-1", "detect@car"}  # fmt: skip
        assert fanned <= ran <= fanned | {"evaluate", "submission", "report"}, out
        after = {m: json.loads((project / "data/metrics" / m).read_text()) for m in metrics}
        assert after == before
        assert json.loads(_run(["dvc", "status", "--json"], project)) == {}
    finally:
        params.write_text(original)


@SMOKE
def test_a_training_run_seen_before_is_restored_from_the_run_cache(project: Path) -> None:
    """No training output is ``persist``, so DVC keeps a run-cache entry for every training stage: back at
    params an earlier run had, the stage restores that run's model and logs instead of training again (a
    queue of ablation rows or seeds trains each distinct network once: `dvc exp run` reproduces through the
    same run cache as `dvc repro`, which this test calls)."""
    params = project / "params.yaml"
    original = params.read_text()
    training = {"train_stereo@car", "train_seg", "train_detector@car"}
    models = ("data/models/stereo/car.pt", "data/models/seg.pt", "data/models/detector/car.pt")
    try:
        before = {m: (project / m).read_bytes() for m in models}  # the defaults, seed 0 (the fixture)
        # the training stages alone (--single-item) at seed 1, each on the inputs the defaults' run left; the
        # stages between and after them keep the defaults' outputs
        params.write_text(compose([*TINY, "seed=1"], conf_dir=ROOT / "conf"))
        out = _run(["dvc", "repro", "--single-item", *sorted(training)], project)
        assert training <= set(re.findall(r"Running stage '([^']+)'", out)), out
        assert any((project / m).read_bytes() != before[m] for m in models)
        params.write_text(original)
        out = _run(["dvc", "repro"], project)
        ran = set(re.findall(r"Running stage '([^']+)'", out))
        restored = set(re.findall(r"Stage '([^']+)' is cached - skipping run", out))
        assert not ran & training and training <= restored, out
        assert {m: (project / m).read_bytes() for m in models} == before
        assert (project / "data/logs/stereo_car/plots/metrics/train/lr.tsv").is_file()
        assert json.loads(_run(["dvc", "status", "--json"], project)) == {}
    finally:
        params.write_text(original)
