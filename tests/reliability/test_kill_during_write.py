"""SIGKILL a writing stage mid-write: its declared output is absent or the previous complete one, and a
re-run completes (cleaning the killed writer's temporary). Real stages on a tiny synthetic world: every
stage that writes a store (ingest, depth_gt, mask_gt, segment, the shards and merges of infer_stereo, clouds
and detect) and the stages that write plain files (export_clouds, evaluate)."""

from __future__ import annotations

import importlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from pipeline.detector.config import DetectorConfig, DetectorNetConfig, DetectorTrainConfig
from pipeline.detector.data import channel_kind
from pipeline.detector.model import PointRCNN, save_detector
from pipeline.masks.segment import seg_classes
from pipeline.masks.segnet import SegNet, SegNetConfig, save_seg_model
from pipeline.stereo.model import HD3Stereo, StereoNetConfig
from pipeline.stereo.persist import save_stereo_model
from pipeline.store import CLOUDS, DEPTH_GT, DETECTIONS, DISPARITY, FRAMES, MASKS, StoreReader, StoreSchema
from stages import synthesize
from stages.compose_params import compose
from stages.config import load_section
from tests.reliability.killing import STORE_WRITE, fingerprint, kill_mid_write, temporaries

# the integration tier; the module fixture is built once: its tests share one xdist worker (--dist loadgroup)
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("kill")]
ROOT = Path(__file__).resolve().parents[2]
# train and val only, whatever the default splits are: the kill tests need no test split
TINY = ["profile=tiny", "data.synth.n_train=2", "data.synth.n_val=1", "data.synth.n_test=0", "data.splits=[train,val]",
        "data.synth.scale=0.25"]  # fmt: skip


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("killworld")
    params: dict[str, Any] = yaml.safe_load(compose(TINY, conf_dir=ROOT / "conf"))
    params["paths"].update(synthetic_root=str(root / "raw"), frames=str(root / "frames.zarr"),
                           depth_gt=str(root / "depth_gt.zarr"), masks_gt=str(root / "masks_gt.zarr"), metrics_dir=str(root / "metrics"),
                           disparity_dir=str(root / "disparity"), stereo_models=str(root / "models"),
                           plots_dir=str(root / "plots"), clouds_dir=str(root / "clouds"),
                           seg_model=str(root / "models" / "seg.pt"), export_dir=str(root / "export"),
                           detector_models=str(root / "models" / "detector"), detections_dir=str(root / "detections"),
                           detection_results=str(root / "results"))  # fmt: skip
    params["data"]["root"] = str(root / "raw")
    params["masks"].update(name="labels", store=str(root / "masks_gt.zarr"), run_segment=[], run_external=[])
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    synthesize.main(["--params", str(root / "params.yaml")])
    return root


def check_kill_and_rerun(module: str, params: Path, out: Path, schema: StoreSchema | None, store: str | None = None,
                         staging: Path | None = None, args: tuple[str, ...] = (), splits: tuple[str, ...] = ("train", "val"),
                         hook: str = STORE_WRITE, complete: Callable[[Path], None] | None = None) -> None:  # fmt: skip
    """Kill ``module`` twice mid-write -- without and with a previous output -- and re-run it in-process.

    ``out`` is the declared output: a store, or a folder holding ``store`` (then assembled by the stage
    in ``staging`` and swapped in whole). The re-run's output must be a complete store of ``schema`` with
    ``splits`` (``complete(written output)`` checks it instead for a folder of plain files); ``hook`` is
    the function the kill comes after (the store writer's frame write by default)."""
    writing = (staging / store) if staging is not None and store is not None else out

    def rerun() -> None:
        importlib.import_module(module).main(["--params", str(params), *args])
        done = out / store if store else out
        if complete is not None:
            complete(done)
        else:
            assert schema is not None
            assert StoreReader(done, schema).splits == list(splits)
        assert temporaries(writing) == [], "the re-run left (or did not clean) a temporary store"
        assert staging is None or not staging.exists()

    assert not out.exists()
    pid = kill_mid_write(module, params, writing, args=args, hook=hook)
    assert not out.exists(), "a killed first run left something at the declared path"
    assert temporaries(writing) == [writing.parent / f".{writing.name}.tmp-{pid}"]
    rerun()
    before = fingerprint(out)
    kill_mid_write(module, params, writing, args=args, hook=hook)
    assert fingerprint(out) == before, "a killed re-run changed the previous complete output"
    rerun()


def test_ingest_killed_mid_write(world: Path) -> None:
    check_kill_and_rerun("stages.ingest", world / "params.yaml", world / "frames.zarr", FRAMES)


def _upstream(world: Path, *modules: str) -> None:
    for module, out in zip(("stages.ingest", "stages.depth_gt", "stages.mask_gt"),
                           ("frames.zarr", "depth_gt.zarr", "masks_gt.zarr"), strict=True):  # fmt: skip
        if module in modules and not (world / out).exists():  # when a test runs alone
            importlib.import_module(module).main(["--params", str(world / "params.yaml")])


def test_depth_gt_killed_mid_write(world: Path) -> None:
    _upstream(world, "stages.ingest")
    check_kill_and_rerun("stages.depth_gt", world / "params.yaml", world / "depth_gt.zarr", DEPTH_GT)
    assert (world / "metrics" / "depth_gt.json").is_file()


def test_mask_gt_killed_mid_write(world: Path) -> None:
    _upstream(world, "stages.ingest", "stages.depth_gt")
    check_kill_and_rerun("stages.mask_gt", world / "params.yaml", world / "masks_gt.zarr", MASKS)


def _stereo_model(world: Path) -> None:
    net = StereoNetConfig(width=0.125, split=True, corr_range=(4, 4, 4), tree_levels=(1,) * 7)
    save_stereo_model(world / "models" / "car.pt", HD3Stereo(net), net, {})  # untrained: the output's content is moot


def test_infer_stereo_shard_killed_mid_write(world: Path) -> None:
    """infer_stereo_shard@0 assembles every group's store of its shard in a staging folder and swaps it in whole."""
    _upstream(world, "stages.ingest", "stages.depth_gt", "stages.mask_gt")
    _stereo_model(world)
    shard = world / "disparity_shards" / "0"
    check_kill_and_rerun("stages.infer_stereo", world / "params.yaml", shard, DISPARITY, store="car.zarr",
                         staging=shard.with_name(".0.tmp"), args=("--shard", "0"))  # fmt: skip


def test_infer_stereo_merge_killed_mid_write(world: Path) -> None:
    """infer_stereo (the merge of the shards) builds its folder of group stores in a staging folder too."""
    _upstream(world, "stages.ingest", "stages.depth_gt", "stages.mask_gt")
    if not (world / "disparity_shards" / "0").exists():
        _stereo_model(world)
        importlib.import_module("stages.infer_stereo").main(["--params", str(world / "params.yaml"), "--shard", "0"])
    check_kill_and_rerun("stages.infer_stereo", world / "params.yaml", world / "disparity", DISPARITY, store="car.zarr",
                         staging=world / ".disparity.tmp", args=("--merge",))  # fmt: skip


def _disparity(world: Path) -> None:
    _upstream(world, "stages.ingest", "stages.depth_gt", "stages.mask_gt")
    if not (world / "disparity").exists():
        _stereo_model(world)
        importlib.import_module("stages.infer_stereo").main(["--params", str(world / "params.yaml")])


def test_clouds_shard_killed_mid_write(world: Path) -> None:
    """clouds_shard@0, like infer_stereo's shards, builds its folder of group stores in a staging folder."""
    _disparity(world)
    shard = world / "clouds_shards" / "0"
    check_kill_and_rerun("stages.clouds", world / "params.yaml", shard, CLOUDS, store="car.zarr",
                         staging=shard.with_name(".0.tmp"), args=("--shard", "0"))  # fmt: skip
    assert (shard / "car.records.json").is_file()


def test_clouds_merge_killed_mid_write(world: Path) -> None:
    _disparity(world)
    if not (world / "clouds_shards" / "0").exists():
        importlib.import_module("stages.clouds").main(["--params", str(world / "params.yaml"), "--shard", "0"])
    check_kill_and_rerun("stages.clouds", world / "params.yaml", world / "clouds", CLOUDS, store="car.zarr",
                         staging=world / ".clouds.tmp", args=("--merge",))  # fmt: skip


def _seg_params(world: Path) -> Path:
    """params of ``masks=learned`` (segment writes ``masks_pred.zarr``) with an untrained seg model."""
    params = yaml.safe_load((world / "params.yaml").read_text())
    params["masks"].update(name="learned", store=str(world / "masks_pred.zarr"), run_segment=["learned"])
    file = world / "segment.yaml"
    file.write_text(yaml.safe_dump(params))
    net = SegNetConfig(classes=seg_classes(list(StoreReader(world / "masks_gt.zarr", MASKS).attrs["classes"])),  # type: ignore[arg-type]
                       width=0.125, levels=3)  # fmt: skip
    save_seg_model(world / "models" / "seg.pt", SegNet(net), {"steps": 0})  # untrained: the output's content is moot
    return file


def test_segment_killed_mid_write(world: Path) -> None:
    _upstream(world, "stages.ingest", "stages.depth_gt", "stages.mask_gt")
    check_kill_and_rerun("stages.segment", _seg_params(world), world / "masks_pred.zarr", MASKS)
    assert (world / "metrics" / "segmentation.json").is_file()


def _clouds(world: Path) -> None:
    _disparity(world)
    if not (world / "clouds").exists():
        importlib.import_module("stages.clouds").main(["--params", str(world / "params.yaml")])


def _exported(out: Path) -> None:
    """A complete KITTI export of the tiny world: every train and val frame's velodyne file and plane."""
    ids = {s: (out / "ImageSets" / f"{s}.txt").read_text().split() for s in ("train", "val", "trainval")}
    assert len(ids["train"]) == 2 and len(ids["val"]) == 1 and ids["trainval"] == ids["train"] + ids["val"]
    assert sorted(p.stem for p in (out / "training" / "velodyne").glob("*.bin")) == sorted(ids["trainval"])
    assert sorted(p.stem for p in (out / "training" / "planes").glob("*.txt")) == sorted(ids["trainval"])


def test_export_clouds_killed_mid_write(world: Path) -> None:
    """export_clouds writes plain files, one group folder at a time: killed while writing velodyne files."""
    _clouds(world)
    check_kill_and_rerun("stages.export_clouds", world / "params.yaml", world / "export", None, store="car",
                         staging=world / ".export.tmp", hook="pipeline.kitti.export:write_velodyne",
                         complete=_exported)  # fmt: skip


def _detector_model(world: Path) -> None:
    params = yaml.safe_load((world / "params.yaml").read_text())
    prof = load_section(params, "profile.detector", DetectorTrainConfig)
    assert prof is not None
    net = DetectorNetConfig.build(("Car",), load_section(params, "detector", DetectorConfig), prof)
    save_detector(world / "models" / "detector" / "car.pt", PointRCNN(net),
                  {"channel": channel_kind(world / "clouds" / "car.zarr")})  # untrained: the output's content is moot  # fmt: skip


def test_detect_shard_killed_mid_write(world: Path) -> None:
    """detect_shard@car-0: the shard's store, result files and records, staged together (val only)."""
    _clouds(world)
    _detector_model(world)
    shard = world / "detections_shards" / "car" / "0"
    check_kill_and_rerun("stages.detect", world / "params.yaml", shard, DETECTIONS, store="detections.zarr",
                         staging=shard.with_name(".0.tmp"), args=("--group", "car", "--shard", "0"),
                         splits=("val",))  # fmt: skip
    assert (shard / "records.json").is_file() and sorted(p.name for p in (shard / "txt").iterdir()) == ["val"]


def _detect_shard(world: Path) -> None:
    _clouds(world)
    _detector_model(world)
    if not (world / "detections_shards" / "car" / "0").exists():
        importlib.import_module("stages.detect").main(["--params", str(world / "params.yaml"), "--group", "car",
                                                       "--shard", "0"])  # fmt: skip


def test_detect_killed_mid_write(world: Path) -> None:
    """detect@car, the merge: its store (val only: detect skips train)."""
    _detect_shard(world)
    check_kill_and_rerun("stages.detect", world / "params.yaml", world / "detections" / "car.zarr", DETECTIONS,
                         args=("--group", "car", "--merge"), splits=("val",))  # fmt: skip
    assert sorted(p.name for p in (world / "detections" / "car_txt").iterdir()) == ["val"]


def test_detect_result_files_killed_mid_write(world: Path, tmp_path: Path) -> None:
    """detect's other declared output, ``<group>_txt``: absent after a first merge killed mid-write."""
    _detect_shard(world)
    params = yaml.safe_load((world / "params.yaml").read_text())
    params["paths"]["detections_dir"] = str(tmp_path / "detections")  # no previous output
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    shutil.copytree(world / "detections_shards", tmp_path / "detections_shards")
    kill_mid_write("stages.detect", tmp_path / "params.yaml", tmp_path / "detections" / "car.zarr",
                   args=("--group", "car", "--merge"))  # fmt: skip
    assert not (tmp_path / "detections" / "car.zarr").exists()
    assert not (tmp_path / "detections" / "car_txt").exists(), "a killed first run left a partial car_txt"


def test_evaluate_killed_mid_write(world: Path) -> None:
    """evaluate's outputs -- the merged result files, detection.json, the PR curves -- stay the previous
    complete ones (or absent) when it is killed while writing result files or while writing the curves."""
    if not (world / "detections" / "car.zarr").exists():
        _clouds(world)
        _detector_model(world)
        importlib.import_module("stages.detect").main(["--params", str(world / "params.yaml"), "--group", "car"])
    params = world / "params.yaml"
    outs = (world / "results", world / "metrics" / "detection.json", world / "plots" / "detection")
    staged = (world / ".results.tmp", world / "metrics" / ".detection.json.tmp", world / "plots" / ".detection.tmp")
    kills = (("pipeline.kitti.labels:write_labels", staged[0]), ("stages.evaluate:pr_rows", staged[2]))

    def state() -> list[dict[str, str] | None]:
        return [fingerprint(p) for p in outs]

    def rerun() -> None:
        importlib.import_module("stages.evaluate").main(["--params", str(params)])
        assert [p.stem for p in (world / "results" / "val").glob("*.txt")] == \
            StoreReader(world / "detections" / "car.zarr", DETECTIONS).split("val").frame_ids  # fmt: skip
        assert (world / "plots" / "detection" / "pr_Car.json").is_file()
        assert "headline" in json.loads((world / "metrics" / "detection.json").read_text())
        assert not any(p.exists() for p in staged), "the re-run left (or did not clean) a staging path"

    assert state() == [None] * 3
    for hook, temporary in kills:
        kill_mid_write("stages.evaluate", params, outs[0], hook=hook, temporary=temporary)
        assert state() == [None] * 3, f"a first run killed after {hook} left something at a declared path"
    rerun()
    before = state()
    for hook, temporary in kills:
        kill_mid_write("stages.evaluate", params, outs[0], hook=hook, temporary=temporary)
        assert state() == before, f"a re-run killed after {hook} changed the previous complete outputs"
    rerun()
    assert state() == before  # evaluation is deterministic
