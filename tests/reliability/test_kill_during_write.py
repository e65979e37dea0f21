"""SIGKILL a store-writing stage mid-write: its declared output is absent or the previous complete store,
and a re-run completes (cleaning the killed writer's temporary). Real stages on a tiny synthetic world."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import pytest
import yaml

from pipeline.stereo.model import HD3Stereo, StereoNetConfig
from pipeline.stereo.persist import save_stereo_model
from pipeline.store import CLOUDS, DEPTH_GT, DISPARITY, FRAMES, MASKS, StoreReader, StoreSchema
from stages import synthesize
from stages.compose_params import compose
from tests.reliability.killing import fingerprint, kill_mid_write, temporaries

ROOT = Path(__file__).resolve().parents[2]
TINY = ["profile=tiny", "data.synth.n_train=2", "data.synth.n_val=1", "data.synth.scale=0.25"]


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("killworld")
    params: dict[str, Any] = yaml.safe_load(compose(TINY, conf_dir=ROOT / "conf"))
    params["paths"].update(synthetic_root=str(root / "raw"), frames=str(root / "frames.zarr"),
                           depth_gt=str(root / "depth_gt.zarr"), masks_gt=str(root / "masks_gt.zarr"), metrics_dir=str(root / "metrics"),
                           disparity_dir=str(root / "disparity"), stereo_models=str(root / "models"),
                           plots_dir=str(root / "plots"), clouds_dir=str(root / "clouds"))  # fmt: skip
    params["data"]["root"] = str(root / "raw")
    params["masks"].update(name="labels", store=str(root / "masks_gt.zarr"), run_segment=[], run_external=[])
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    synthesize.main(["--params", str(root / "params.yaml")])
    return root


def check_kill_and_rerun(module: str, params: Path, out: Path, schema: StoreSchema, store: str | None = None,
                         staging: Path | None = None) -> None:  # fmt: skip
    """Kill ``module`` twice mid-write -- without and with a previous output -- and re-run it in-process.

    ``out`` is the declared output: a store, or a folder holding ``store`` (then assembled by the stage
    in ``staging`` and swapped in whole)."""
    writing = (staging / store) if staging is not None and store is not None else out

    def rerun() -> None:
        importlib.import_module(module).main(["--params", str(params)])
        assert StoreReader(out / store if store else out, schema).splits == ["train", "val"]
        assert temporaries(writing) == [], "the re-run left (or did not clean) a temporary store"
        assert staging is None or not staging.exists()

    assert not out.exists()
    pid = kill_mid_write(module, params, writing)
    assert not out.exists(), "a killed first run left something at the declared path"
    assert temporaries(writing) == [writing.parent / f".{writing.name}.tmp-{pid}"]
    rerun()
    before = fingerprint(out)
    kill_mid_write(module, params, writing)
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


def test_infer_stereo_killed_mid_write(world: Path) -> None:
    """infer_stereo assembles every group's store in a staging folder and swaps the folder in whole."""
    _upstream(world, "stages.ingest", "stages.depth_gt", "stages.mask_gt")
    _stereo_model(world)
    check_kill_and_rerun("stages.infer_stereo", world / "params.yaml", world / "disparity", DISPARITY, store="car.zarr",
                         staging=world / ".disparity.tmp")  # fmt: skip


def test_clouds_killed_mid_write(world: Path) -> None:
    """clouds, like infer_stereo, builds its folder of group stores in a staging folder."""
    _upstream(world, "stages.ingest", "stages.depth_gt", "stages.mask_gt")
    if not (world / "disparity").exists():
        _stereo_model(world)
        importlib.import_module("stages.infer_stereo").main(["--params", str(world / "params.yaml")])
    check_kill_and_rerun("stages.clouds", world / "params.yaml", world / "clouds", CLOUDS, store="car.zarr",
                         staging=world / ".clouds.tmp")  # fmt: skip
