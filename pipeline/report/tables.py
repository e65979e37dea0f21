"""The paper's tables (II-V) from experiments' metrics, with pandas: one row per set of params, mean and
spread over the seeds of that row, and the experiments and params behind every row.

AP columns (percent) read ``detection.json`` of stage evaluate (:func:`pipeline.eval.kitti.evaluate`'s
``ap[class][strict|loose][bbox|bev|3d|aos][R11|R40][easy|moderate|hard]``): for cars 0.7 IoU is the
``strict`` setting and 0.5 the ``loose`` one; for pedestrians and cyclists the paper's 0.5 is ``strict``.
Depth columns read ``stereo.json`` of stage infer_stereo (``absrel.fg_far``, ``silog.fg_far``: the
paper's measure, foreground pixels with ground truth beyond ``stereo_eval.far_depth``, 20 m; ``absrel.fg``,
``silog.fg``: every foreground pixel with ground truth). A missing metrics file or key leaves the cell empty; a table with no value at
all is skipped, saying why.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from pipeline.report import paper
from pipeline.report.experiments import Experiment, flatten, row_params

DIFFS = ("easy", "moderate", "hard")
Extract = Callable[[Experiment], dict[str, float | None]]
Select = Callable[[Sequence[Experiment]], tuple[list[Experiment], str]]


def _get(tree: Any, *keys: str) -> float | None:
    for key in keys:
        if not isinstance(tree, Mapping) or key not in tree:
            return None
        tree = tree[key]
    return float(tree) if isinstance(tree, (int, float)) and not isinstance(tree, bool) else None


def ap(exp: Experiment, cls: str, setting: str, metric: str, recall: str, diff: str) -> float | None:
    """One AP (percent) of the experiment's detection.json, or None when absent."""
    return _get(exp.metric_file("detection.json"), "ap", cls, setting, metric, recall, diff)


def n_valid_gt(exp: Experiment, cls: str, diff: str = "moderate") -> float | None:
    return _get(exp.metric_file("detection.json"), "n_valid_gt", cls, diff)


def _table_ii(exp: Experiment) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for iou, setting in (("0.7", "strict"), ("0.5", "loose")):
        for metric, name in (("3d", "AP3D"), ("bev", "APBEV")):
            for d in DIFFS:
                out[f"{name}@{iou} {d}"] = ap(exp, "Car", setting, metric, "R11", d)
    out["Car GT moderate"] = n_valid_gt(exp, "Car")
    return out


def _table_iii(exp: Experiment) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for cls in ("Pedestrian", "Cyclist"):
        for metric, name in (("3d", "AP3D"), ("bev", "APBEV")):
            for d in DIFFS:
                out[f"{cls} {name} {d}"] = ap(exp, cls, "strict", metric, "R40", d)
        out[f"{cls} AP3D@0.25 moderate"] = ap(exp, cls, "loose", "3d", "R40", "moderate")  # a diagnostic
        out[f"{cls} mask IoU"] = mask_iou(exp, cls)
        out[f"{cls} GT moderate"] = n_valid_gt(exp, cls)
    out["clouds fg EPE px"] = clouds_fg_epe(exp)
    if all(v is None for k, v in out.items() if "AP" in k):  # a run that detected no pedestrian or cyclist
        return dict.fromkeys(out)
    return out


def clouds_fg_epe(exp: Experiment) -> float | None:
    """The val foreground EPE (px) of the disparity a run's clouds are made of, for its first stereo group
    (``stereo.json``): the network's (``clouds.source=stereo``) or SGBM's (``sgbm``); None for LiDAR and the
    completed GT depth (their clouds are not made of an estimated disparity)."""
    stereo = exp.metric_file("stereo.json")
    source = source_of(exp)
    if source == "stereo":
        return _get(stereo, "epe_subsets", "fg")
    if source == "sgbm":
        return _get(stereo, "baselines", "sgbm", "epe_subsets", "fg")
    return None


def mask_iou(exp: Experiment, cls: str) -> float | None:
    """The val IoU of the test-time masks of class ``cls`` against the GT masks (``masks_gt``): the learned
    segmenter's from ``segmentation.json``; 1 for the oracle ``masks=labels`` (they are the GT masks)."""
    name = exp.param("masks.name")
    if name == "labels":
        return 1.0
    return _get(exp.metric_file("segmentation.json"), "iou", cls) if name in (None, "learned") else None


def car_stereo(exp: Experiment) -> Any:
    """The car group's metrics of the experiment's stereo.json (``groups.car``; a file without ``groups``
    describes its one ``group``), or None when the run trained no car group: Table IV's depth columns are
    car depth, never the first group's of a run such as ``profile.stereo_groups=[ped_cyc]``."""
    stereo = exp.metric_file("stereo.json")
    if not isinstance(stereo, Mapping):
        return None
    groups = stereo.get("groups")
    if isinstance(groups, Mapping):
        return groups.get("car")
    return stereo if stereo.get("group", "car") == "car" else None


def _depth_and_car_moderate(exp: Experiment) -> dict[str, float | None]:
    stereo = car_stereo(exp)
    return {"fg>20m absRel": _get(stereo, "absrel", "fg_far"), "fg>20m SILog": _get(stereo, "silog", "fg_far"),
            "fg absRel": _get(stereo, "absrel", "fg"), "fg SILog": _get(stereo, "silog", "fg"),
            **_car_moderate(exp)}  # fmt: skip


def _car_moderate(exp: Experiment) -> dict[str, float | None]:
    return {"AP3D@0.7 moderate": ap(exp, "Car", "strict", "3d", "R11", "moderate"),
            "APBEV@0.7 moderate": ap(exp, "Car", "strict", "bev", "R11", "moderate")}  # fmt: skip


def _gap(exp: Experiment) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for iou, setting in (("0.5", "loose"), ("0.7", "strict")):
        for metric, name in (("3d", "AP3D"), ("bev", "APBEV")):
            out[f"{name}@{iou} moderate R40"] = ap(exp, "Car", setting, metric, "R40", "moderate")
    out["AP3D@0.5 moderate R11"] = ap(exp, "Car", "loose", "3d", "R11", "moderate")
    out["Car GT moderate"] = n_valid_gt(exp, "Car")
    return out


#: the clouds the detector trains and runs on (``clouds.source``), as the decomposition table names them
SOURCE_ROWS = {"lidar": "LiDAR (upper bound)", "depth": "completed GT depth (a perfect stereo network)",
               "stereo": "our stereo network", "sgbm": "OpenCV SGBM (no training)"}  # fmt: skip


def source_of(exp: Experiment) -> str:
    """The experiment's ``clouds.source`` (``stereo`` when the params do not say)."""
    return str(exp.param("clouds.source") or "stereo")


def depth_noise(exp: Experiment) -> str:
    """The noise model a GT-depth run adds to its disparity (``clouds.depth_noise``; ``none`` when unset)."""
    return str(exp.param("clouds.depth_noise") or "none")


def refinement(exp: Experiment) -> str:
    """The options beyond the paper that change what the detector sees, in words: the clouds' refinement
    (``clouds.min_confidence`` > 0, ``clouds.instance_fit``) and the input sampling's
    ``detector.foreground_share`` > 0; empty when off (or unset, as in runs older than the options)."""
    parts = []
    threshold = float(exp.param("clouds.min_confidence") or 0.0)
    if threshold > 0:
        parts.append(f"foreground points of confidence >= {threshold:g}")
    fit = str(exp.param("clouds.instance_fit") or "none")
    if fit != "none":
        parts.append(f"a {fit} fit per object")
    share = float(exp.param("detector.foreground_share") or 0.0)
    if share > 0:
        parts.append(f"up to {share:g} of the input points from the foreground")
    return ", ".join(parts)


def source_label(exp: Experiment) -> str:
    """The clouds' row name (:data:`SOURCE_ROWS`), with the noise a GT-depth run adds (``clouds.depth_noise``)
    and the refinement options (:func:`refinement`)."""
    label = SOURCE_ROWS.get(source_of(exp), f"clouds {source_of(exp)}")
    noise = depth_noise(exp)
    label = label if noise == "none" else f"{label} + {noise} noise of {exp.param('clouds.depth_noise_px')} px"
    extra = refinement(exp)
    return f"{label} + {extra}" if extra else label


def _stereo_clouds(exps: Sequence[Experiment]) -> list[Experiment]:
    """The runs on the network's own clouds: ``clouds.source`` stereo and no refinement option (an option's
    row is the decomposition table's, never the method's)."""
    return [e for e in exps if source_of(e) == "stereo" and not refinement(e)]


ABLATION_ROWS = {(False, False, False): "HD3 baseline", (True, False, False): "+ split depth",
                 (True, True, False): "+ L_pc", (True, True, True): "+ confidence (CG-Stereo)"}  # fmt: skip


def ablation_label(exp: Experiment) -> str:
    """Table IV's row of ``exp`` from its params: split decoders, L_pc weight > 0, confidence channel."""
    flags = (bool(exp.param("stereo.model.split")), float(exp.param("stereo.loss.alpha") or 0) > 0,
             bool(exp.param("detector.use_confidence")))  # fmt: skip
    return ABLATION_ROWS.get(flags, "split {} / L_pc {} / confidence {}".format(*("yes" if f else "no" for f in flags)))


FULL_METHOD = ABLATION_ROWS[(True, True, True)]


def ablation_experiments(exps: Sequence[Experiment]) -> tuple[list[Experiment], str]:
    """Table IV's experiments: those with the test-time masks of the method (not the oracle ``labels``,
    which are Table V's row), or every experiment when none has other masks; and a note that says so."""
    stereo = _stereo_clouds(exps) or list(exps)
    kept = [e for e in stereo if e.param("masks.name") != "labels"]
    notes = ["rows on other clouds (clouds.source) left out: they are the decomposition table's"] if len(stereo) < len(exps) else []
    if kept and len(kept) < len(stereo):
        return kept, "; ".join([*notes, "rows with labelled (oracle) masks left out: they are Table V's"])
    return stereo, "; ".join(notes)


def masks_experiments(exps: Sequence[Experiment]) -> tuple[list[Experiment], str]:
    """Table V's experiments: the full method's (split decoders, L_pc, confidence) with either masks, or
    every experiment when none is the full method; and a note that says so."""
    stereo = _stereo_clouds(exps) or list(exps)
    kept = [e for e in stereo if ablation_label(e) == FULL_METHOD]
    if kept and len(kept) < len(exps):
        return kept, f"only the full method's rows ({FULL_METHOD}) on the network's clouds: the masks are the one difference"
    return stereo, ""


def gap_experiments(exps: Sequence[Experiment]) -> tuple[list[Experiment], str]:
    """The decomposition table's experiments: the full method's with the method's (learned) masks, one row
    per ``clouds.source``, or every experiment when none is, never a noisy GT depth (``clouds.depth_noise``:
    :mod:`pipeline.report.budget`'s); and a note that says so."""
    clean = [e for e in exps if depth_noise(e) == "none"]
    noisy = ["rows of GT depth with added noise left out: they are the depth-error budget's"] if len(clean) < len(exps) else []
    kept = [e for e in clean if ablation_label(e) == FULL_METHOD and e.param("masks.name") in (None, "learned")]
    if kept and len(kept) < len(clean):
        return kept, "; ".join([f"only the full method's rows ({FULL_METHOD}) with learned masks: the clouds are the "
                                "one difference", *noisy])  # fmt: skip
    return clean, "; ".join(noisy)


MASK_ROWS = {"learned": "estimated masks (learned)", "labels": "labelled masks (oracle)", "external": "external masks"}


def masks_label(exp: Experiment) -> str:
    name = exp.param("masks.name")
    return MASK_ROWS.get(str(name), f"masks {name}")


def source_and_masks_label(exp: Experiment) -> str:
    """Table III's row: the clouds (``clouds.source``), then the test-time masks."""
    return f"{source_label(exp)}, {masks_label(exp)}"


def pedcyc_experiments(exps: Sequence[Experiment]) -> tuple[list[Experiment], str]:
    """Table III's experiments: every one but noisy GT depth (the budget's), one row per cloud source and masks."""
    kept = [e for e in exps if depth_noise(e) == "none"]
    return kept, ("rows of GT depth with added noise left out: they are the depth-error budget's"
                  if len(kept) < len(exps) else "")  # fmt: skip


def method_label(exp: Experiment) -> str:
    """Table II's row: the ablation row, and the masks where they are not the method's own (learned)."""
    name = exp.param("masks.name")
    source = "" if source_of(exp) == "stereo" and not refinement(exp) else f", clouds: {source_label(exp)}"
    return ablation_label(exp) + ("" if name in (None, "learned") else f", {masks_label(exp)}") + source


@dataclass(frozen=True)
class TableSpec:
    """A table: its columns, how to read them from one experiment, the row label and the paper's rows."""

    key: str
    title: str
    columns: tuple[str, ...]
    extract: Extract
    label: Callable[[Experiment], str] | None = None
    paper: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    note: str = ""
    select: Select | None = None  # which experiments the table holds (and a note saying so); None: all
    order: tuple[str, ...] = ()  # row labels in the paper's order (rows labelled otherwise follow)


def _cols(extract: Extract) -> tuple[str, ...]:
    return tuple(extract(Experiment("", "", {}, {})))


TABLES = (
    TableSpec("table_ii", "Table II: car AP3D / APBEV (R11), val", _cols(_table_ii), _table_ii, method_label,
              paper.TABLE_II, order=tuple(ABLATION_ROWS.values()),
              note="0.7 IoU = strict, 0.5 IoU = loose (bev, 3d); GT moderate = valid moderate cars evaluated"),
    TableSpec("table_iii", "Table III layout: pedestrian and cyclist AP3D / APBEV (R40, 0.5 IoU), val",
              _cols(_table_iii), _table_iii, source_and_masks_label, paper.TABLE_III,
              note="the paper's numbers are KITTI test-server results; ours are on val; rows from params: "
                   "clouds.source (LiDAR the detector's upper bound, completed GT depth a perfect stereo network's, "
                   "then the network and SGBM: the same detector recipe), masks.name; AP3D@0.25: IoU 0.25, a "
                   "diagnostic beside the paper's 0.5; mask IoU: the test-time masks' val IoU against the GT "
                   "masks (1 for the oracle masks=labels); clouds fg EPE: the val foreground EPE of the disparity "
                   "the clouds are made of (the network's or SGBM's, stereo.json)",
              select=pedcyc_experiments, order=tuple(SOURCE_ROWS.values())),
    TableSpec("table_iv", "Table IV: ablation, foreground depth and car moderate AP at 0.7 IoU (R11), val",
              _cols(_depth_and_car_moderate), _depth_and_car_moderate, ablation_label, paper.TABLE_IV,
              note="rows from params: stereo.model.split, stereo.loss.alpha > 0 (L_pc), detector.use_confidence; "
                   "fg>20m absRel / SILog: the paper's measure, foreground pixels with LiDAR ground truth beyond "
                   "20 m (stereo_eval.far_depth); fg absRel / SILog: every foreground pixel with LiDAR ground truth",
              select=ablation_experiments, order=tuple(ABLATION_ROWS.values())),
    TableSpec("table_v", "Table V: estimated vs labelled masks, car moderate AP at 0.7 IoU (R11), val",
              _cols(_car_moderate), _car_moderate, masks_label, paper.TABLE_V, note="rows from params: masks.name",
              select=masks_experiments, order=tuple(MASK_ROWS.values())),
    TableSpec("table_gap", "The detection gap: one detector recipe on each cloud source, car moderate (R40), val",
              _cols(_gap), _gap, source_label,
              note="rows from params: clouds.source (the same masks, ground points and detector recipe); "
                   "LiDAR is the detector's upper bound, completed GT depth the bound of a perfect stereo network",
              select=gap_experiments, order=tuple(SOURCE_ROWS.values())),
)  # fmt: skip


@dataclass
class BuiltTable:
    """``frame``: one row per table row (ours, then the paper's), per column its mean and ``<col> sd``,
    ``n seeds``, ``seeds``, ``experiments`` and ``params`` (the params in which the rows differ)."""

    spec: TableSpec
    frame: pd.DataFrame
    markdown: str
    skipped: str | None = None


def paper_setting(exps: Sequence[Experiment]) -> bool:
    """True when every experiment ran on KITTI with the paper profile (then the paper's numbers compare)."""
    return bool(exps) and all(e.param("data.name") == "kitti" and e.param("profile.name") == "paper" for e in exps)


def _fmt(mean: float, sd: float, n: int, column: str) -> str:
    if np.isnan(mean):
        return "-"
    digits = 0 if "GT" in column else (3 if abs(mean) < 1 else 2)
    text = f"{mean:.{digits}f}"
    if n > 1 and not np.isnan(sd):
        text += f" ± {sd:.{digits}f}"
    return text


def build_table(spec: TableSpec, exps: Sequence[Experiment]) -> BuiltTable:
    """Aggregate ``exps`` (those ``spec.select`` keeps) into ``spec``'s rows: seeds of the same params
    pooled (mean, sample sd)."""
    values = [(e, spec.extract(e)) for e in exps]
    values = [(e, v) for e, v in values if any(x is not None for x in v.values())]
    selected = ""
    if spec.select is not None and values:
        kept, selected = spec.select([e for e, _ in values])
        kept_ids = {id(k) for k in kept}
        values = [(e, v) for e, v in values if id(e) in kept_ids]
    if not values:
        return BuiltTable(spec, pd.DataFrame(), "", skipped=f"no experiment has the metrics of {spec.key}")
    groups: dict[tuple[tuple[str, Any], ...], list[tuple[Experiment, dict[str, float | None]]]] = {}
    for e, v in values:
        groups.setdefault(row_params(e), []).append((e, v))
    keys = list(groups)
    # the params in which the rows differ: two rows that hold a key with other values (a row that lacks the key,
    # a knob added after it ran, does not make it a difference)
    seen: dict[str, set[str]] = {}
    for key in keys:
        for k, v in key:
            seen.setdefault(k, set()).add(repr(v))
    differing = sorted(k for k, values in seen.items() if len(values) > 1)
    rows = []
    for key in keys:
        members = groups[key]
        flat = dict(key)
        params = ", ".join(f"{k}={flat.get(k)}" for k in differing) or "-"
        label = spec.label(members[0][0]) if spec.label else (params if differing else "default")
        row: dict[str, Any] = {"row": label, "source": "ours"}
        for c in spec.columns:
            xs = np.array([v[c] for _, v in members if v[c] is not None], dtype=float)
            row[c] = float(xs.mean()) if len(xs) else np.nan
            row[f"{c} sd"] = float(xs.std(ddof=1)) if len(xs) > 1 else np.nan
        row.update({"n seeds": len(members), "seeds": " ".join(str(e.seed) for e, _ in members),
                    "experiments": " ".join(e.name for e, _ in members), "params": params})  # fmt: skip
        rows.append(row)
    rank = {label: i for i, label in enumerate(spec.order)}
    rows.sort(key=lambda r: min((i for label, i in rank.items() if r["row"].startswith(label)), default=len(rank)))
    labels = [r["row"] for r in rows]
    for r in rows:
        if labels.count(r["row"]) > 1:
            r["row"] = f"{r['row']} ({r['params']})"
    if paper_setting([e for e, _ in values]):
        for label, cells in spec.paper.items():
            rows.append({"row": label, "source": "paper", **{c: cells.get(c, np.nan) for c in spec.columns},
                         "n seeds": 0, "seeds": "", "experiments": "", "params": "the paper"})  # fmt: skip
    frame = pd.DataFrame(rows).set_index("row")
    markdown = _markdown(spec, frame, paper_setting([e for e, _ in values]), selected)
    return BuiltTable(spec, frame, markdown)


def _markdown(spec: TableSpec, frame: pd.DataFrame, with_paper: bool, selected: str = "") -> str:
    head = ["row", *spec.columns, "seeds", "experiments"]
    lines = [f"### {spec.title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, r in frame.iterrows():
        cells = [_fmt(float(r[c]), float(r.get(f"{c} sd", np.nan)), int(r["n seeds"]), c) for c in spec.columns]
        lines.append("| " + " | ".join([str(label), *cells, str(r["seeds"]) or "-", str(r["experiments"]) or "-"]) + " |")
    notes = [n for n in (spec.note, selected) if n]
    notes.append("the paper's rows are shown: KITTI with the paper profile" if with_paper else
                 "the paper's numbers are left out: the setting is not the paper's (KITTI, profile paper)")  # fmt: skip
    if (frame["n seeds"] > 1).any():
        notes.append("cells with several seeds: mean ± sample standard deviation")
    return "\n".join([*lines, "", *(f"- {n}" for n in notes)]) + "\n"


def build_tables(exps: Sequence[Experiment]) -> list[BuiltTable]:
    """Every table of :data:`TABLES` for ``exps``."""
    return [build_table(spec, exps) for spec in TABLES]


def params_frame(exps: Sequence[Experiment]) -> pd.DataFrame:
    """One row per experiment: its name, rev, seed and every param in which the experiments differ."""
    flats = [flatten(e.params) for e in exps]
    keys = sorted({k for f in flats for k in f})
    differing = [k for k in keys if len({repr(f.get(k)) for f in flats}) > 1]
    return pd.DataFrame([{"experiment": e.name, "rev": e.rev, "seed": e.seed, **{k: f.get(k) for k in differing}}
                         for e, f in zip(exps, flats, strict=True)])  # fmt: skip
