"""Every pair of ablation rows differs in the params of at least one stage, and the detector reads
``detector.use_confidence`` (the row that switches the confidence channel off)."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import yaml

from stages.compose_params import compose

ROOT = Path(__file__).resolve().parents[2]
ROWS = sorted(p.stem for p in (ROOT / "conf" / "ablation").glob("*.yaml"))


def _get(params: dict[str, Any], key: str) -> Any:
    node: Any = params
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _stage_params(params: dict[str, Any]) -> dict[str, list[str]]:
    """Stage name -> the params keys it declares (foreach stages expanded over their items)."""
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    out: dict[str, list[str]] = {}
    for name, stage in stages.items():
        if "foreach" in stage:
            items = _get(params, stage["foreach"].strip("${}")) or []
            for item in items:
                keys = [str(k).replace("${item}", str(item)) for k in stage["do"].get("params", [])]
                out[f"{name}@{item}"] = keys
        else:
            out[name] = [str(k) for k in stage.get("params", [])]
    return out


def test_every_pair_of_ablation_rows_differs_in_some_stage_params() -> None:
    composed = {row: yaml.safe_load(compose([f"ablation={row}"], conf_dir=ROOT / "conf")) for row in ROWS}
    assert len(ROWS) >= 4
    for a, b in itertools.combinations(ROWS, 2):
        stages = _stage_params(composed[a])
        differing = [s for s, keys in stages.items() if any(_get(composed[a], k) != _get(composed[b], k) for k in keys)]
        assert differing, f"ablation rows {a} and {b} run identical stage params"


def test_confidence_row_changes_only_the_detector_training() -> None:
    none = yaml.safe_load(compose(["ablation=none"], conf_dir=ROOT / "conf"))
    row = yaml.safe_load(compose(["ablation=split_depth_pc"], conf_dir=ROOT / "conf"))
    assert none["detector"]["use_confidence"] is True and row["detector"]["use_confidence"] is False
    stages = _stage_params(none)
    differing = {s.split("@")[0] for s, keys in stages.items() if any(_get(none, k) != _get(row, k) for k in keys)}
    # detect follows through the model file; only stages after the detector may read the switch too
    after = {"train_detector", "detect_shard", "detect", "evaluate", "report"}
    assert "train_detector" in differing and differing <= after
