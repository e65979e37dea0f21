"""Experiments as the report sees them: a name, the params they ran with and their metrics files.

They come from ``dvc exp show --json`` (:func:`from_exp_show`: the workspace, every commit shown and its
experiments) or from a params file and a metrics folder (:func:`from_files`). Runs that differ only in
``seed`` are the same row of a table, several seeds of it (:func:`row_params`). The split vs single
depth comparison (Fig. 1) pairs a run with the experiment of the other decoder kind that differs from it
least (:func:`comparison_partner`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

SEED_KEYS = ("seed",)  # params that tell seeds of one row apart, not rows


@dataclass(frozen=True)
class Experiment:
    """``name`` (experiment name, branch or ``workspace``), ``rev`` (commit or ``workspace``), ``params``
    (the params.yaml mapping) and ``metrics`` ({metrics file path: its JSON data})."""

    name: str
    rev: str
    params: dict[str, Any]
    metrics: dict[str, Any]

    def metric_file(self, filename: str) -> dict[str, Any] | None:
        """The data of the metrics file whose name is ``filename`` (e.g. ``detection.json``), or None."""
        for path, data in self.metrics.items():
            if Path(path).name == filename and isinstance(data, dict):
                return data
        return None

    def param(self, dotted: str, default: Any = None) -> Any:
        node: Any = self.params
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                return default
            node = node[part]
        return node

    @property
    def seed(self) -> Any:
        return self.param("seed")


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{"a.b.c": leaf} of a nested mapping (lists are leaves, as JSON text)."""
    if not isinstance(tree, dict):
        return {prefix: json.dumps(tree) if isinstance(tree, list) else tree}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def row_params(exp: Experiment) -> tuple[tuple[str, Any], ...]:
    """The params that identify ``exp``'s row: every param but the seeds, sorted (hashable)."""
    return tuple(sorted((k, v) for k, v in flatten(exp.params).items() if k not in SEED_KEYS))


SPLIT_KEY = "stereo.model.split"  # the param that tells split-decoder runs from single-decoder ones


def comparison_partner(own: Experiment, candidates: list[Experiment]) -> Experiment | None:
    """The experiment whose depth completes the split vs single comparison beside ``own``: among the
    ``candidates`` that are commits (not the workspace) with the other value of ``stereo.model.split``, the
    same ``data`` params and the same seeds, the one whose params differ from ``own``'s in the fewest keys
    (the first listed on a tie); None without one."""
    mine = flatten(own.params)
    split = bool(mine.get(SPLIT_KEY))
    best: tuple[int, int, Experiment] | None = None
    for order, exp in enumerate(candidates):
        theirs = flatten(exp.params)
        if exp.rev == "workspace" or SPLIT_KEY not in theirs or bool(theirs[SPLIT_KEY]) == split:
            continue
        same = [k for k in set(mine) | set(theirs) if k.startswith("data.") or k in SEED_KEYS]
        if any(mine.get(k) != theirs.get(k) for k in same):
            continue
        differ = sum(mine.get(k) != theirs.get(k) for k in set(mine) | set(theirs))
        if best is None or (differ, order) < best[:2]:
            best = (differ, order, exp)
    return best[2] if best else None


def _entry(item: dict[str, Any], name: str | None) -> Experiment | None:
    data = item.get("data") or {}
    if item.get("error") or not data:
        return None
    params = (data.get("params") or {}).get("params.yaml", {}).get("data") or {}
    metrics = {path: (m or {}).get("data") for path, m in (data.get("metrics") or {}).items()}
    rev = str(item.get("rev") or data.get("rev"))
    return Experiment(name=str(name or item.get("name") or rev[:7]), rev=rev, params=params,
                      metrics={p: d for p, d in metrics.items() if d is not None})  # fmt: skip


def select_entries(entries: list[dict[str, Any]], names: list[str]) -> list[dict[str, Any]]:
    """``dvc exp show --json`` output cut down to the experiments named ``names`` (a commit row by its
    branch or tag name, e.g. ``main``, an experiment by its name), every commit row that holds one of them
    kept as their parent; the workspace row goes. Raises ValueError naming a name that matches nothing."""
    out: list[dict[str, Any]] = []
    found: set[str] = set()
    for commit in entries:
        if commit.get("rev") == "workspace":
            continue
        groups = []
        for group in commit.get("experiments") or []:
            revs = [r for r in group.get("revs") or [] if (r.get("name") or group.get("name")) in names]
            found.update(str(r.get("name") or group.get("name")) for r in revs)
            if revs:
                groups.append({**group, "revs": revs})
        keep = commit.get("name") in names
        if keep:
            found.add(str(commit["name"]))
        if keep or groups:
            out.append({**commit, "data": commit.get("data") if keep else None, "experiments": groups or None})
    missing = [n for n in names if n not in found]
    if missing:
        raise ValueError(f"no experiment or commit named {', '.join(missing)} in the dvc exp show output")
    return out


def from_exp_show(entries: list[dict[str, Any]]) -> list[Experiment]:
    """Experiments of ``dvc exp show --json`` output (DVC 3): the workspace, each commit and its
    experiments. The workspace is left out when it equals a commit shown (nothing changed since)."""
    out: list[Experiment] = []
    for commit in entries:
        exp = _entry(commit, None)
        if exp is not None:
            out.append(exp)
        for group in commit.get("experiments") or []:
            for rev in group.get("revs") or []:
                child = _entry(rev, rev.get("name") or group.get("name"))
                if child is not None:
                    out.append(child)
    workspace = [e for e in out if e.rev == "workspace"]
    if workspace and any(e.params == workspace[0].params and e.metrics == workspace[0].metrics
                         for e in out if e.rev != "workspace"):  # fmt: skip
        out = [e for e in out if e.rev != "workspace"]
    return out


def from_files(name: str, params_file: str | Path, metrics_dir: str | Path) -> Experiment:
    """One experiment from a params file and the ``*.json`` metrics files of a folder (absent: none)."""
    params = yaml.safe_load(Path(params_file).read_text()) or {}
    metrics: dict[str, Any] = {}
    folder = Path(metrics_dir)
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        metrics[path.as_posix()] = json.loads(path.read_text())
    return Experiment(name=name, rev="workspace", params=params, metrics=metrics)
