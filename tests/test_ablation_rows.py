"""The ablation rows of conf/ablation (the paper's Tables IV and V) and the stages each one re-runs.

Fast: composes params (Hydra, as `dvc exp run -S ablation=<row>` does) and resolves dvc.yaml; no DVC run.
tests/pipeline/test_smoke_pipeline.py checks the same prediction against `dvc status` on a real run.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import pytest
import yaml

from stages.compose_params import compose
from tests.stage_params import ROOT, resolve_stages, stages_reached

ROWS = sorted(p.stem for p in (ROOT / "conf/ablation").glob("*.yaml"))
UPSTREAM = {"synthesize", "ingest", "depth_gt", "mask_gt"}  # the data: no ablation row touches it
EXPECTED = {
    "none": set(),  # the default composition itself (Table IV's full row, Table V's estimated masks)
    # detection declares the whole detector section, so the confidence switch names it too (its new model
    # would re-run it anyway)
    "hd3_baseline": {"train_stereo@car", "train_detector@car", "detect_shard@car-0", "report"},
    "split_depth": {"train_stereo@car", "train_detector@car", "detect_shard@car-0", "report"},
    # the default stereo; only the confidence channel goes
    "split_depth_pc": {"train_detector@car", "detect_shard@car-0", "report"},
    # stereo models train on GT masks either way
    "labelled_masks": {"infer_stereo_shard@0", "infer_stereo", "clouds_shard@0", "clouds", "report"},
}


@cache
def _params(*overrides: str) -> dict[str, Any]:
    return yaml.safe_load(compose(list(overrides)))


def test_every_row_of_tables_iv_and_v_has_a_file() -> None:
    assert set(ROWS) == set(EXPECTED)


@pytest.mark.parametrize("row", ROWS)
def test_row_reaches_the_stages_of_its_overrides(row: str) -> None:
    reached = stages_reached(_params(), _params(f"ablation={row}"))
    assert not reached & UPSTREAM, reached
    assert reached == EXPECTED[row]
    if row != "none":
        assert reached, f"ablation={row} changes no stage's params: it would re-run nothing"


def test_rows_set_the_paper_settings() -> None:
    rows = {row: _params(f"ablation={row}") for row in ROWS}
    table = {row: (p["stereo"]["model"]["split"], p["stereo"]["loss"]["alpha"] > 0, p["detector"]["use_confidence"],
                   p["masks"]["name"]) for row, p in rows.items()}  # fmt: skip
    assert table["hd3_baseline"] == (False, False, False, "learned")
    assert table["split_depth"] == (True, False, False, "learned")
    assert table["split_depth_pc"] == (True, True, False, "learned")
    assert table["none"] == (True, True, True, "learned")
    assert table["labelled_masks"] == (True, True, True, "labels")
    # labelled masks: the segmentation stage is gone (nothing to predict), the oracle store is mask_gt's
    assert "segment@learned" in resolve_stages(rows["none"]) and "segment@learned" not in resolve_stages(
        rows["labelled_masks"]
    )
    assert rows["labelled_masks"]["masks"]["store"] == rows["none"]["paths"]["masks_gt"]


def test_rows_compose_with_a_profile_and_a_seed() -> None:
    """`-S profile=tiny -S ablation=<row> -S seed=<n>`: the row's reach is the same on another profile, and a
    seed reaches every training stage (so the seeds of a row tell its spread)."""
    for row in ROWS:
        assert stages_reached(_params("profile=tiny"), _params("profile=tiny", f"ablation={row}")) == EXPECTED[row]
    seeded = stages_reached(_params("ablation=hd3_baseline"), _params("ablation=hd3_baseline", "seed=1"))
    assert {"train_stereo@car", "train_seg", "train_detector@car"} <= seeded and not seeded & UPSTREAM


def test_stages_reached_on_a_hand_made_graph(tmp_path: Path) -> None:
    dvc_yaml = tmp_path / "dvc.yaml"
    dvc_yaml.write_text(yaml.safe_dump({"stages": {
        "a": {"cmd": "python -m stages.a", "deps": ["${paths.x}"], "params": ["s.k"], "outs": ["out_a"]},
        "b": {"foreach": "${groups}", "do": {"cmd": "python -m stages.b --g ${item}", "params": ["t", "c.${item}"],
                                             "outs": ["out_${item}"]}},
        "c": {"cmd": "python -m stages.c", "params": ["s"], "outs": [{"out_c": {"cache": False}}]},
    }}))  # fmt: skip
    base = {"paths": {"x": "in"}, "s": {"k": 1, "j": 2}, "t": 0, "c": {"u": 1, "v": 1}, "groups": ["u"]}
    assert stages_reached(base, base, dvc_yaml) == set()
    assert stages_reached(base, {**base, "s": {"k": 1, "j": 3}}, dvc_yaml) == {"c"}  # a whole section
    assert stages_reached(base, {**base, "s": {"k": 2, "j": 2}}, dvc_yaml) == {"a", "c"}  # a dotted key
    assert stages_reached(base, {**base, "c": {"u": 1, "v": 2}}, dvc_yaml) == set()  # only c.u is b@u's
    assert stages_reached(base, {**base, "c": {"u": 2, "v": 1}}, dvc_yaml) == {"b@u"}
    assert stages_reached(base, {**base, "groups": ["u", "v"]}, dvc_yaml) == {"b@v"}  # a new foreach item
    assert stages_reached(base, {**base, "groups": []}, dvc_yaml) == set()  # a stage that went away
    assert stages_reached(base, {**base, "paths": {"x": "other"}}, dvc_yaml) == {"a"}  # a dependency's path


def test_more_shards_reach_only_the_fanned_out_stages() -> None:
    """fanout.shards=[0,1]: a shard stage more for inference, clouds and detection, their merges re-run,
    and no training stage: the merged outputs are those of one shard (tests/pipeline/test_fanout.py)."""
    two = _params("fanout.shards=[0,1]")
    assert set(resolve_stages(two)) - set(resolve_stages(_params())) == {
        "infer_stereo_shard@1", "clouds_shard@1", "detect_shard@car-1"}  # fmt: skip
    reached = stages_reached(_params(), two)
    assert reached >= {"infer_stereo_shard@0", "infer_stereo", "clouds_shard@0", "clouds", "detect_shard@car-0",
                       "detect@car"}  # fmt: skip
    assert not {s for s in reached if s.startswith(("train_", "synthesize", "ingest", "depth_gt", "mask_gt"))}


def test_a_second_class_group_leaves_the_first_groups_detector_stages_alone() -> None:
    """profile.stereo_groups=[car,ped_cyc] adds the ped_cyc stages; the car detector's stages read only the
    car cloud store (``<clouds_dir>/car.zarr``), so the new ped_cyc store in the same folder does not re-run
    them."""
    both = _params("profile.stereo_groups=[car,ped_cyc]")
    stages = resolve_stages(both)
    clouds_dir = both["paths"]["clouds_dir"]
    for group in ("car", "ped_cyc"):
        for name in (f"train_detector@{group}", f"detect_shard@{group}-0", f"detect@{group}"):
            deps = stages[name]["deps"]
            assert f"{clouds_dir}/{group}.zarr" in deps, (name, deps)
            assert clouds_dir not in deps, (name, deps)  # not the whole folder of every group's store
    reached = stages_reached(_params(), both)
    assert not reached & {"train_stereo@car", "train_detector@car", "detect_shard@car-0", "detect@car"}
    assert {"train_stereo@ped_cyc", "train_detector@ped_cyc", "detect@ped_cyc"} <= reached
