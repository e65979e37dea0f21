"""Fan-out by shard (pipeline/shards.py): the frames of each shard, the merge of shard stores, and the
property that matters -- infer_stereo, clouds and detect give the same merged outputs and metrics with
three shards as with one (real stages on a tiny synthetic world; timings aside)."""

from __future__ import annotations

import importlib
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from pipeline.detector.config import DetectorConfig, DetectorNetConfig, DetectorTrainConfig
from pipeline.detector.data import channel_kind
from pipeline.detector.model import PointRCNN, save_detector
from pipeline.shards import FanoutConfig, merge_stores, shard_dir, shard_frames, shard_range, shards_root
from pipeline.stereo.model import HD3Stereo, StereoNetConfig
from pipeline.stereo.persist import save_stereo_model
from pipeline.store import CLOUDS, DETECTIONS, DISPARITY, FRAMES, StoreError, StoreReader
from stages.compose_params import compose
from stages.config import ParamsError, load_section
from tests.reliability.killing import fingerprint

# the stage runs (`runs`, built once: its tests share one xdist worker under --dist loadgroup) are the
# integration tier; the shard arithmetic is the fast one
pytestmark = pytest.mark.xdist_group("fanout")
ROOT = Path(__file__).resolve().parents[2]
TINY = ["profile=tiny", "data.synth.n_train=3", "data.synth.n_val=2", "data.synth.n_test=0", "data.splits=[train,val]",
        "data.synth.scale=0.25", "detector.score_threshold=0.0"]  # fmt: skip


# --------------------------------------------------------------------------------------------------
# which frames a shard holds


def test_shard_ranges_are_contiguous_blocks_in_order() -> None:
    assert [shard_range(10, k, 3) for k in range(3)] == [range(0, 4), range(4, 7), range(7, 10)]
    assert [len(shard_range(2, k, 3)) for k in range(3)] == [1, 1, 0]  # more shards than frames: empty ones
    assert shard_range(0, 0, 1) == range(0, 0)
    for n in (0, 1, 7, 50):
        for count in (1, 2, 3, 8):
            got = np.concatenate([np.arange(n)[shard_range(n, k, count).start : shard_range(n, k, count).stop]
                                  for k in range(count)])  # fmt: skip
            assert got.tolist() == list(range(n))
            assert [len(shard_range(n, k, count)) for k in range(count)] == [
                len(a) for a in np.array_split(np.arange(n), count)]  # fmt: skip
    with pytest.raises(ValueError, match="shard 3 of 3"):
        shard_range(5, 3, 3)
    assert shard_frames({"train": ["a", "b", "c"], "val": ["d"]}, 1, 2) == {"train": range(2, 3), "val": range(1, 1)}


def test_shard_paths_sit_beside_the_output() -> None:
    assert shards_root("data/derived/disparity") == Path("data/derived/disparity_shards")
    assert shard_dir("data/derived/disparity", 2) == Path("data/derived/disparity_shards/2")
    assert shard_dir("data/derived/detections", 0, "car") == Path("data/derived/detections_shards/car/0")


@pytest.mark.parametrize("shards", [[], [1], [0, 2], [1, 0]])
def test_fanout_shards_must_be_0_to_n_minus_1(shards: list[int]) -> None:
    with pytest.raises(ValueError, match=r"'fanout.shards' must be the list \[0, 1, ..., n-1\]"):
        load_section({"fanout": {"shards": shards}}, "fanout", FanoutConfig)


def test_fanout_params_of_the_wrong_type_or_an_unknown_shard() -> None:
    with pytest.raises(ParamsError, match="fanout"):
        load_section({"fanout": {"shards": "0,1"}}, "fanout", FanoutConfig)
    with pytest.raises(ParamsError, match="fanout.count"):
        load_section({"fanout": {"shards": [0], "count": 1}}, "fanout", FanoutConfig)
    with pytest.raises(ValueError, match=r"shard 2 is not one of fanout.shards \[0, 1\]"):
        load_section({"fanout": {"shards": [0, 1]}}, "fanout", FanoutConfig).check(2)


# --------------------------------------------------------------------------------------------------
# the stages, with one and with three shards


def _params(root: Path, shards: list[int]) -> dict[str, Any]:
    params: dict[str, Any] = yaml.safe_load(compose(TINY, conf_dir=ROOT / "conf"))
    params["paths"].update(synthetic_root=str(root / "raw"), frames=str(root / "frames.zarr"),
                           depth_gt=str(root / "depth_gt.zarr"), masks_gt=str(root / "masks_gt.zarr"),
                           metrics_dir=str(root / "metrics"), disparity_dir=str(root / "disparity"),
                           stereo_models=str(root / "models" / "stereo"), plots_dir=str(root / "plots"),
                           clouds_dir=str(root / "clouds"), detector_models=str(root / "models" / "detector"),
                           detections_dir=str(root / "detections"))  # fmt: skip
    params["data"]["root"] = str(root / "raw")
    params["masks"].update(name="labels", store=str(root / "masks_gt.zarr"), run_segment=[], run_external=[])
    params["fanout"]["shards"] = shards
    return params


def _run(module: str, params_file: Path, *args: str) -> None:
    importlib.import_module(module).main(["--params", str(params_file), *args])


def _centroid_detector(rpn: Any, rcnn: Any, inp: torch.Tensor, raw: torch.Tensor, cfg: Any,
                       proposals: bool = False) -> list[dict[str, np.ndarray]]:
    """One Car box (h, w, l = 1.5, 1.6, 3.9 m) at the centroid of each frame's sampled points (rect)."""
    out = []
    for pts in raw.numpy():
        c = pts[:, :3].mean(axis=0)
        box = np.array([[1.5, 1.6, 3.9, c[0], c[1] + 0.75, c[2], 0.0]])
        out.append({"boxes": box, "score": np.array([float(pts[:, 3].mean())]), "cls": np.zeros(1, np.int64),
                    **({"proposals": box} if proposals else {})})  # fmt: skip
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """The same world run with 1 and with 3 shards (shared upstream stores and models)."""
    base = tmp_path_factory.mktemp("fanout")
    one = base / "one"
    one.mkdir()
    p1 = one / "params.yaml"
    p1.write_text(yaml.safe_dump(_params(one, [0])))
    for module in ("stages.synthesize", "stages.ingest", "stages.depth_gt", "stages.mask_gt"):
        _run(module, p1)
    net = StereoNetConfig(width=0.125, split=True, corr_range=(4, 4, 4), tree_levels=(1,) * 7)
    torch.manual_seed(0)
    save_stereo_model(one / "models" / "stereo" / "car.pt", HD3Stereo(net), net, {})  # untrained, fixed weights
    three = base / "three"
    three.mkdir()
    for name in ("raw", "frames.zarr", "depth_gt.zarr", "masks_gt.zarr", "models"):
        shutil.copytree(one / name, three / name, symlinks=True)
    p3 = three / "params.yaml"
    p3.write_text(yaml.safe_dump(_params(three, [0, 1, 2])))
    for params_file in (p1, p3):
        _run("stages.infer_stereo", params_file)
        _run("stages.clouds", params_file)
    # one detector for both (its random weights must be the same)
    params = _params(one, [0])
    prof = load_section(params, "profile.detector", DetectorTrainConfig)
    assert prof is not None
    torch.manual_seed(0)
    model = PointRCNN(DetectorNetConfig.build(("Car",), load_section(params, "detector", DetectorConfig), prof))
    for root in (one, three):
        save_detector(root / "models" / "detector" / "car.pt", model, {"channel": channel_kind(root / "clouds" / "car.zarr")})
    # An untrained detector proposes nothing; a stand-in that puts one box at the centroid of the
    # sampled input points (seeded per frame index) carries real boxes through shards and merge.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(importlib.import_module("pipeline.detector.run"), "detect_batch", _centroid_detector)
        # three shards as three separate stage runs, then the merge (as dvc repro runs them)
        for k in range(3):
            _run("stages.detect", p3, "--group", "car", "--shard", str(k))
        _run("stages.detect", p3, "--group", "car", "--merge")
        _run("stages.detect", p1, "--group", "car")
    return {1: one, 3: three}


def _maps(path: Path, names: tuple[str, ...]) -> dict[str, list[np.ndarray]]:
    store = StoreReader(path, DISPARITY)
    return {f"{s}/{n}": [store.split(s).map(n, i) for i in range(len(store.split(s)))]
            for s in store.splits for n in names}  # fmt: skip


@pytest.mark.integration
def test_three_shards_hold_every_frame_once(runs: dict[int, Path]) -> None:
    root = runs[3]
    frames = StoreReader(root / "frames.zarr", FRAMES)
    held: dict[str, list[str]] = {s: [] for s in frames.splits}
    for k in range(3):
        part = StoreReader(shard_dir(root / "disparity", k) / "car.zarr", DISPARITY)
        for s in frames.splits:
            held[s] += part.split_ids[s]
    assert held == frames.split_ids
    assert [len(StoreReader(shard_dir(root / "clouds", k) / "car.zarr", CLOUDS).split_ids["val"]) for k in range(3)] \
        == [1, 1, 0]  # fmt: skip


@pytest.mark.integration
def test_merged_disparity_and_stereo_metrics_do_not_depend_on_the_shards(runs: dict[int, Path]) -> None:
    a = _maps(runs[1] / "disparity" / "car.zarr", ("disparity", "confidence"))
    b = _maps(runs[3] / "disparity" / "car.zarr", ("disparity", "confidence"))
    assert a.keys() == b.keys()
    for key in a:
        for x, y in zip(a[key], b[key], strict=True):
            np.testing.assert_array_equal(x, y)
    one, three = (json.loads((r / "metrics" / "stereo.json").read_text()) for r in (runs[1], runs[3]))
    for m, r in ((one, runs[1]), (three, runs[3])):
        assert m["settings"]["test_masks"].pop("store") == str(r / "masks_gt.zarr")
    assert one == three  # timings are not in stereo.json
    assert one["epe"] > 0
    timing = json.loads((runs[3] / "disparity" / "timing.json").read_text())
    assert timing["shards"] == 3


@pytest.mark.integration
def test_merged_clouds_are_byte_identical(runs: dict[int, Path]) -> None:
    """Every chunk file the same bytes; the root attributes the same but for the masks store's path."""
    a, b = (fingerprint(r / "clouds") for r in (runs[1], runs[3]))
    assert a is not None and b is not None
    assert a.pop("car.zarr/zarr.json") != b.pop("car.zarr/zarr.json")  # the masks path differs: checked below
    assert a == b
    attrs = [dict(StoreReader(r / "clouds" / "car.zarr", CLOUDS).attrs) for r in (runs[1], runs[3])]
    assert [x.pop("masks") for x in attrs] == [str(r / "masks_gt.zarr") for r in (runs[1], runs[3])]
    assert attrs[0] == attrs[1]
    one, three = (json.loads((r / "metrics" / "clouds.json").read_text()) for r in (runs[1], runs[3]))
    assert one == three
    assert one["val"]["frames"] == 2


@pytest.mark.integration
def test_merged_detections_do_not_depend_on_the_shards(runs: dict[int, Path]) -> None:
    assert fingerprint(runs[1] / "detections" / "car_txt") == fingerprint(runs[3] / "detections" / "car_txt")
    stores = [StoreReader(r / "detections" / "car.zarr", DETECTIONS) for r in (runs[1], runs[3])]
    assert stores[0].split_ids == stores[1].split_ids == {"val": StoreReader(runs[1] / "frames.zarr", FRAMES).split_ids["val"]}
    n = 0
    for i in range(2):
        x, y = (s.split("val").ragged("boxes", i, "box") for s in stores)
        np.testing.assert_array_equal(x, y)
        n += len(x)
    assert n > 0, "the untrained detector gave no box at score threshold 0: the comparison would be vacuous"

    def no_time(summary: dict[str, Any]) -> dict[str, Any]:
        return {s: {k: v for k, v in r.items() if k != "seconds_per_frame"} for s, r in summary.items()}

    one, three = (no_time(s.attrs["summary"]) for s in stores)  # type: ignore[arg-type]
    assert one == three
    assert one["val"]["frames"] == 2 and one["val"]["recall"]["proposals"]["gt"] > 0


@pytest.mark.integration
def test_merge_refuses_shards_of_another_fanout(runs: dict[int, Path], tmp_path: Path) -> None:
    """Shards written for 3 but merged as 2 (or in the wrong order) are an error naming the shard store."""
    root = runs[3]
    frames = StoreReader(root / "frames.zarr", FRAMES)
    parts = [shard_dir(root / "disparity", k) / "car.zarr" for k in range(3)]
    expected = {s: frames.split_ids[s] for s in frames.splits}
    with pytest.raises(StoreError, match="hold 2 of the 3 frames of split 'train'"):
        merge_stores(parts[:2], tmp_path / "m.zarr", DISPARITY, "test", expected)
    with pytest.raises(StoreError, match=r"disparity_shards/2/car.zarr: split 'train' holds frames 000002 where the shards should continue with 000001"):
        merge_stores([parts[0], parts[2], parts[1]], tmp_path / "m.zarr", DISPARITY, "test", expected)
    assert not (tmp_path / "m.zarr").exists()
    # the clouds merge checks its shards' records were written for the same fanout
    params = _params(root, [0, 1])
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(params))
    before = fingerprint(root / "clouds")
    with pytest.raises((StoreError, ValueError), match="shard"):
        _run("stages.clouds", tmp_path / "p.yaml", "--merge")
    assert fingerprint(root / "clouds") == before, "a refused merge changed the previous clouds"
    before = fingerprint(root / "disparity")
    with pytest.raises(ValueError, match=r"disparity_shards/0/shard.json: written as shard 0 of 3, fanout.shards has 2"):
        _run("stages.infer_stereo", tmp_path / "p.yaml", "--merge")
    assert fingerprint(root / "disparity") == before


@pytest.mark.integration
def test_a_missing_shard_is_an_error_naming_it(runs: dict[int, Path], tmp_path: Path) -> None:
    root = tmp_path / "w"
    shutil.copytree(runs[3], root, symlinks=True)
    shutil.rmtree(shard_dir(root / "detections", 1, "car"))
    params = _params(root, [0, 1, 2])
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    with pytest.raises(FileNotFoundError, match=r"detections_shards/car/1/records.json"):
        _run("stages.detect", root / "params.yaml", "--group", "car", "--merge")
