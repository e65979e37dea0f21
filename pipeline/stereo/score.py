"""Scores of written stereo stores: a disparity store's split against the LiDAR ground truth
(:class:`pipeline.eval.stereo.StereoEvaluator`), the baselines on the same pixels (SGBM and two trivial
priors), the confidence analysis, and the merge of ``infer_stereo``'s shard stores into the scored output
(:func:`merge_and_score`, stage ``infer_stereo``).

Nothing here runs the network (that is :mod:`pipeline.stereo.run`), so the merge stage does not load torch.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.stereo import StereoEvaluator, band_names, trivial_disparity_priors
from pipeline.eval.stereo_baselines import SgbmSettings, sgbm_disparity
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import focal_length, stereo_baseline
from pipeline.jsonio import to_jsonable, write_json
from pipeline.masks.gt import foreground_mask
from pipeline.progress import track
from pipeline.shards import merge_stores, shard_dir
from pipeline.store import (
    DEFAULT_SHARD_BYTES,
    DEPTH_GT,
    DISPARITY,
    FRAMES,
    MASKS,
    StoreError,
    StoreReader,
    staged_dir,
)

#: Significant digits of the floats in stereo.json: the last bits of a float sum depend on the thread
#: count, and a committed metrics file must not change when nothing that matters did.
METRIC_DIGITS = 6
GT_KINDS = {"sparse": "projected sparse LiDAR depth (depth_gt.sparse)",
            "dense": "completed depth (depth_gt.dense, IP-Basic)"}  # fmt: skip


def evaluate_store(disparity: str | Path, frames: str | Path, depth_gt: str | Path, gt_masks: str | Path,
                   classes: list[str], split: str = "val", gt_kind: str = "sparse", far_depth: float = 20.0,
                   bin_width: float = 0.05, d1_abs_px: float = 3.0, d1_rel: float = 0.05,
                   bands: tuple[float, ...] | list[float] = (20.0, 40.0), progress: bool = True) -> StereoEvaluator:  # fmt: skip
    """Score the ``disparity`` store's ``split`` (written by :func:`infer_store`: the network's float32
    maps and forward seconds) against the LiDAR ground truth. Foreground pixels from ``gt_masks`` (GT masks of ``classes``), ground truth from
    ``depth_gt`` (``gt_kind``: ``"sparse"`` projected LiDAR or ``"dense"`` completed depth)."""
    if gt_kind not in ("sparse", "dense"):
        raise ValueError(f"gt_kind must be 'sparse' or 'dense', got {gt_kind!r}")
    fr = StoreReader(frames, FRAMES).split(split)
    ds = StoreReader(disparity, DISPARITY).split(split)
    gt = StoreReader(depth_gt, DEPTH_GT).split(split)
    gm = StoreReader(gt_masks, MASKS).split(split)
    for name, reader in (("disparity", ds), ("depth_gt", gt), ("GT masks", gm)):
        if reader.frame_ids != fr.frame_ids:
            raise StoreError(f"{reader.path}: {name} split {split!r} frames differ from {frames}")
    evaluator = StereoEvaluator(far_depth=far_depth, bin_width=bin_width, d1_abs_px=d1_abs_px, d1_rel=d1_rel,
                                bands=bands)  # fmt: skip
    for i in track(range(len(fr)), f"stereo evaluation {split}", enabled=progress):
        calib = Calibration.from_array(fr.frame("calib", i))
        disp = ds.map("disparity", i)
        gt_depth = gt.map(gt_kind, i)
        if disp.shape != gt_depth.shape:
            raise StoreError(f"{disparity}: frame {fr.frame_ids[i]} ({split}) disparity is {disp.shape} but its GT "
                             f"depth in {depth_gt} is {gt_depth.shape}")  # fmt: skip
        fg = foreground_mask(gm.map("instance", i), gm.ragged("instances", i, "type"), classes)
        evaluator.add(disp, ds.map("confidence", i), gt_depth, fg, focal_length(calib)[0], stereo_baseline(calib),
                      float(ds.frame("seconds", i)))  # fmt: skip
    return evaluator


def evaluate_baselines(frames: str | Path, depth_gt: str | Path, gt_masks: str | Path, classes: list[str],
                       gt_kind: str = "sparse", far_depth: float = 20.0, d1_abs_px: float = 3.0, d1_rel: float = 0.05,
                       sgbm: SgbmSettings | None = None, max_train_frames: int = 200,
                       progress: bool = True) -> tuple[dict[str, dict[str, Any]], dict[str, float]]:  # fmt: skip
    """Metrics of the baselines, scored on val like the network (same GT, pixels and metric tree):
    ``constant`` (median GT disparity) and ``row_median`` (per image row) of
    :func:`trivial_disparity_priors` fitted on train, and, when ``sgbm`` is given, OpenCV's StereoSGBM
    (no-match pixels filled along the row; ``no_match_rate`` the fraction of all pixels, of the
    GT-valid pixels and of the GT-valid foreground pixels that had no match).

    Returns the metrics and the wall-clock seconds per frame of each baseline that runs per frame
    (``{"sgbm": s}``), kept apart because timings are not reproducible.
    """
    fr_store = StoreReader(frames, FRAMES)
    gt_store = StoreReader(depth_gt, DEPTH_GT)
    train_gt = gt_store.split("train")
    step = max(1, len(train_gt) // max_train_frames)
    fits = []
    for i in range(0, len(train_gt), step):
        calib = Calibration.from_array(fr_store.split("train").frame("calib", i))
        depth = train_gt.map(gt_kind, i).astype(np.float64)
        fits.append(np.where(depth > 0, focal_length(calib)[0] * stereo_baseline(calib) / np.maximum(depth, 1e-9),
                             0).astype(np.float32))  # fmt: skip
    constant, rows = trivial_disparity_priors(fits)
    fr, gt, gm = fr_store.split("val"), gt_store.split("val"), StoreReader(gt_masks, MASKS).split("val")
    names = ["constant", "row_median", *(["sgbm"] if sgbm is not None else [])]
    evals = {n: StereoEvaluator(far_depth, d1_abs_px=d1_abs_px, d1_rel=d1_rel) for n in names}
    no_match = np.zeros(3, np.float64)  # no-match pixels: all, GT-valid, GT-valid fg
    totals = np.zeros(3, np.float64)
    seconds: list[float] = []
    for i in track(range(len(fr)), "stereo baselines val", enabled=progress):
        calib = Calibration.from_array(fr.frame("calib", i))
        h, w = fr.image_shape(i)
        fg = foreground_mask(gm.map("instance", i), gm.ragged("instances", i, "type"), classes)
        gt_depth = gt.map(gt_kind, i)
        preds = {"constant": np.full((h, w), constant, np.float32),
                 "row_median": np.repeat(rows[:h, None], w, axis=1).astype(np.float32)}  # fmt: skip
        if sgbm is not None:
            start = time.perf_counter()
            preds["sgbm"], missing = sgbm_disparity(fr.map("left", i), fr.map("right", i), sgbm)
            seconds.append(time.perf_counter() - start)
            ok = gt_depth > 0
            no_match += [missing.sum(), (missing & ok).sum(), (missing & ok & fg).sum()]
            totals += [missing.size, ok.sum(), (ok & fg).sum()]
        for name, pred in preds.items():
            evals[name].add(pred, np.ones_like(pred), gt_depth, fg, focal_length(calib)[0],
                            stereo_baseline(calib))  # fmt: skip
    out: dict[str, dict[str, Any]] = {}
    for name, ev in evals.items():
        r = ev.result()
        out[name] = {k: r[k] for k in ("epe", "d1", "epe_subsets", "d1_subsets", "absrel", "silog", "rmse")}
    if sgbm is not None:
        rate = no_match / np.maximum(totals, 1)
        out["sgbm"]["no_match_rate"] = {"all_pixels": float(rate[0]), "gt_valid": float(rate[1]),
                                        "gt_valid_fg": float(rate[2])}  # fmt: skip
        out["sgbm"]["settings"] = dataclasses.asdict(sgbm)
    timing = {"sgbm": float(np.mean(seconds))} if seconds else {}
    return out, timing


def rounded(obj: Any, digits: int = METRIC_DIGITS) -> Any:
    """``obj`` with every float rounded to ``digits`` significant digits (NaN/inf kept)."""
    if isinstance(obj, float):
        return obj if not math.isfinite(obj) or obj == 0 else float(f"{obj:.{digits}g}")
    if isinstance(obj, dict):
        return {k: rounded(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v, digits) for v in obj]
    return obj


def eval_settings(*, n_val: int, gt: str, far_depth: float, d1_abs_px: float, d1_rel: float, confidence_bin: float,
                  distance_bands: tuple[float, ...] | list[float], masks_name: str, masks_store: str,
                  oracle: bool) -> dict[str, Any]:  # fmt: skip
    """What the numbers of stereo.json measured (stored next to them): the val split's ``n_val`` frames
    against ``gt`` depth (``"sparse"``/``"dense"``), the far subset beyond ``far_depth`` m, KITTI D1
    (``d1_abs_px`` px and ``d1_rel``), the confidence bins and distance bands (m), and the test-time
    masks (``masks_name`` from ``masks_store``; ``oracle``: made from GT boxes and GT depth)."""
    return {
        "split": "val", "frames": n_val,
        "gt": gt, "gt_description": GT_KINDS.get(gt, gt),
        "far_depth_m": far_depth,
        "subsets": {"all": "every pixel with GT", "fg": "GT-mask pixels of the class group (mask_gt)",
                    "fg_far": f"fg pixels with GT depth > {far_depth:g} m"},
        "d1": {"abs_px": d1_abs_px, "rel": d1_rel,
               "rule": "outlier when |error| > abs_px and > rel * GT disparity (KITTI 2015)"},
        "confidence_bin": confidence_bin, "distance_bands": band_names(distance_bands),
        "test_masks": {"name": masks_name, "store": masks_store, "oracle": oracle,
                       "note": ("ORACLE: test-time masks from GT boxes and GT depth (an upper bound)" if oracle
                                else "test-time masks predicted without GT")},
    }  # fmt: skip


def write_confidence_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """The confidence analysis ``rows`` (one per confidence bin, :meth:`StereoEvaluator.confidence_bins`)
    as CSV at ``path``, floats rounded to :data:`METRIC_DIGITS`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(to_jsonable(rounded(rows)))


def inference_splits(frames: str | Path, masks: str | Path, masks_name: str) -> list[str]:
    """The splits to run the network on: every split of the ``frames`` store that the test-time masks
    store ``masks`` (source ``masks_name``) holds (a val split is required: the merge scores it)."""
    if not Path(masks).exists():
        raise FileNotFoundError(f"masks={masks_name}: test-time mask store {masks} does not exist")
    fr = StoreReader(frames, FRAMES)
    mask_splits = set(StoreReader(masks, MASKS).splits)
    splits: list[str] = [s for s in ("train", "val", "test") if s in fr.splits and s in mask_splits]
    for s in sorted(set(fr.splits) - mask_splits):  # e.g. masks=labels: unlabelled test frames have no GT masks
        print(f"infer_stereo: split {s!r} left out: the masks={masks_name} store {masks} has no masks for it")
    if "val" in fr.splits and "val" not in mask_splits:
        raise ValueError(f"masks={masks_name}: the test-time mask store {masks} has no val split; "
                         f"infer_stereo scores the stereo networks on val (re-run the stage that writes it)")  # fmt: skip
    if "val" not in splits or len(fr.split("val")) == 0:
        raise ValueError(f"{frames}: the val split is missing or has no frames; infer_stereo scores the "
                         f"stereo networks on val (data.splits must include val with at least one frame)")  # fmt: skip
    return splits


def merge_and_score(out: str | Path, shards: Sequence[int], groups: Mapping[str, list[str]], frames: str | Path,
                    depth_gt: str | Path, gt_masks: str | Path, splits: list[str], confidence_dir: Path, *,
                    gt_kind: str, far_depth: float, bin_width: float, d1_abs_px: float, d1_rel: float,
                    bands: tuple[float, ...] | list[float], sgbm: SgbmSettings, device: str,
                    shard_bytes: int = DEFAULT_SHARD_BYTES) -> tuple[dict[str, Any], dict[str, Any]]:  # fmt: skip
    """Merge the shard stores of every class group (``shard_dir(out, k)``/<group>.zarr of ``shards``,
    each written as one of ``len(shards)``) into ``out``/<group>.zarr and score the val split of each
    (:func:`evaluate_store`, :func:`evaluate_baselines` with ``sgbm``; GT ``gt_kind`` from
    ``depth_gt``, foreground from ``gt_masks``). Writes ``confidence_dir``/confidence_<group>.csv and
    ``out``/timing.json (seconds per frame of the network, run on ``device``, and of SGBM); ``out`` is
    built beside the old one and swapped in whole. Returns the metrics per group (timings left out, they
    change from run to run) and the timings."""
    for k in shards:
        written = json.loads((shard_dir(out, k) / "shard.json").read_text())
        if written.get("of") != len(shards):
            raise ValueError(f"{shard_dir(out, k) / 'shard.json'}: written as shard {k} of "
                             f"{written.get('of')}, fanout.shards has {len(shards)}; re-run infer_stereo_shard")  # fmt: skip
    fr = StoreReader(frames, FRAMES)
    results: dict[str, Any] = {}
    timing: dict[str, Any] = {"device": device, "shards": len(shards), "groups": {}}
    with staged_dir(out) as tmp:
        for group, classes in groups.items():
            merged = tmp / f"{group}.zarr"
            merge_stores([shard_dir(out, k) / f"{group}.zarr" for k in shards], merged, DISPARITY,
                         producer="infer_stereo", expected={s: fr.split_ids[s] for s in splits},
                         map_shapes={s: fr.split(s).map_shape for s in splits}, shard_bytes=shard_bytes)  # fmt: skip
            evaluator = evaluate_store(merged, frames, depth_gt, gt_masks, classes, split="val", gt_kind=gt_kind,
                                       far_depth=far_depth, bin_width=bin_width, d1_abs_px=d1_abs_px, d1_rel=d1_rel,
                                       bands=bands)  # fmt: skip
            result = evaluator.result()
            timing["groups"][group] = {"network_seconds_per_frame": result.pop("seconds_per_frame")}
            results[group] = {"classes": classes, **result}
            rows = evaluator.confidence_bins()
            write_confidence_csv(Path(confidence_dir) / f"confidence_{group}.csv", rows)
            results[group]["confidence"]["bins"] = rows
            # what a network must beat: SGBM, the median disparity, and the median disparity of each image row
            baselines, seconds = evaluate_baselines(frames, depth_gt, gt_masks, classes, gt_kind=gt_kind,
                                                    far_depth=far_depth, d1_abs_px=d1_abs_px, d1_rel=d1_rel,
                                                    sgbm=sgbm)  # fmt: skip
            results[group]["baselines"] = baselines
            timing["groups"][group].update({f"{k}_seconds_per_frame": v for k, v in seconds.items()})
        write_json(tmp / "timing.json", timing)
    return results, timing
