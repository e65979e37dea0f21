"""Which DVC stages a params composition reaches: the stages whose declared inputs differ from another's.

``dvc status`` names a stage when a param it declares (a dotted key or a whole section) has another
value than the one it last ran with, or when its resolved command, dependency or output paths differ.
:func:`stages_reached` predicts that set from two compositions of ``conf/`` (no DVC run): it resolves
``dvc.yaml`` under each (``${...}`` interpolation, ``foreach`` stages expanded to ``name@item``, ``matrix``
stages to ``name@<value>-<value>``) and
compares each stage's signature. A stage only the second composition has (a ``foreach`` list that grew)
is reached -- unless ``dvc.lock`` still holds that stage from an earlier run with the same inputs, which
``dvc status`` compares against instead (so compare against the composition the lock was written by, as
the smoke test does); one only the first has no longer exists and is not. Downstream stages follow on ``dvc repro``
once the outputs of the reached ones change; ``dvc status`` does not name them beforehand.

    python -m tests.stage_params ablation=hd3_baseline    # the stages that row reaches, vs the defaults
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
_INTERP = re.compile(r"\$\{([^}]+)\}")
_MISSING = "<missing>"


def lookup(params: dict[str, Any], key: str, item: Any = None) -> Any:
    """The value at dotted ``key`` of ``params`` (``item``: the foreach item); ``_MISSING`` if absent."""
    if key == "item":
        return item
    if key.startswith("item.") and isinstance(item, dict):  # a matrix item: ${item.<axis>}
        return item.get(key[5:], _MISSING)
    node: Any = params
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return node


def interpolate(text: str, params: dict[str, Any], item: Any = None) -> Any:
    """``text`` with every ``${key}`` replaced; a string that is one whole ``${key}`` gives the value itself."""
    whole = _INTERP.fullmatch(text)
    if whole:
        return lookup(params, whole.group(1).strip(), item)
    return _INTERP.sub(lambda m: str(lookup(params, m.group(1).strip(), item)), text)


def _entries(entries: list[Any] | None) -> list[str]:
    """Path or key names of a deps/outs/params list (entries may be ``{path: {options}}`` mappings)."""
    out: list[str] = []
    for entry in entries or []:
        out.extend(entry if isinstance(entry, dict) else [entry])
    return [str(e) for e in out]


def resolve_stages(params: dict[str, Any], dvc_yaml: Path = ROOT / "dvc.yaml") -> dict[str, dict[str, Any]]:
    """``{stage name: signature}`` of ``dvc.yaml`` under ``params``; ``foreach`` stages become ``name@item``.

    A signature holds the resolved ``cmd``, ``deps`` and ``outs`` paths (metrics and plots too) and
    ``params``: each declared key (with ``${item}`` resolved) mapped to its value in ``params``.
    """
    stages = yaml.safe_load(dvc_yaml.read_text())["stages"]
    out: dict[str, dict[str, Any]] = {}
    for name, stage in stages.items():
        if "foreach" in stage:
            items = interpolate(stage["foreach"], params) if isinstance(stage["foreach"], str) else stage["foreach"]
            if items is _MISSING or items is None:
                items = []
            bodies = [(f"{name}@{item}", stage["do"], item) for item in items]
        elif "matrix" in stage:  # DVC names each combination name@<value>-<value> (axes in their order)
            axes = {k: interpolate(v, params) if isinstance(v, str) else v for k, v in stage["matrix"].items()}
            combos: list[dict[str, Any]] = [{}]
            for axis, values in axes.items():
                values = [] if values is _MISSING or values is None else values
                combos = [{**c, axis: v} for c in combos for v in values]
            bodies = [(f"{name}@{'-'.join(str(v) for v in c.values())}", stage, c) for c in combos]
        else:
            bodies = [(name, stage, None)]
        for full, body, item in bodies:
            keys = [str(interpolate(k, params, item)) for k in _entries(body.get("params"))]
            out[full] = {
                "cmd": interpolate(str(body["cmd"]), params, item),
                "deps": [interpolate(d, params, item) for d in _entries(body.get("deps"))],
                "outs": [
                    interpolate(o, params, item)
                    for key in ("outs", "metrics", "plots")
                    for o in _entries(body.get(key))
                ],  # fmt: skip
                "params": {k: lookup(params, k) for k in keys},
            }
    return out


def stages_reached(base: dict[str, Any], other: dict[str, Any], dvc_yaml: Path = ROOT / "dvc.yaml") -> set[str]:
    """The stages of ``dvc.yaml`` under ``other`` whose declared params, cmd, deps or outs differ from
    their resolution under ``base`` (or that ``base`` does not have): what ``dvc status`` names after a
    run with ``base`` once params.yaml holds ``other``."""
    before = resolve_stages(base, dvc_yaml)
    after = resolve_stages(other, dvc_yaml)
    return {name for name, sig in after.items() if before.get(name) != sig}


def main(argv: list[str] | None = None) -> None:
    from stages.compose_params import compose

    overrides = list(sys.argv[1:] if argv is None else argv)
    base = yaml.safe_load(compose([]))
    print("\n".join(sorted(stages_reached(base, yaml.safe_load(compose(overrides))))))


if __name__ == "__main__":
    main()
