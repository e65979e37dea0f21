"""Stereo inference over stores: disparity + confidence for every frame of some splits (or one shard
of them), the evaluation of a written store's split against the LiDAR ground truth
(:class:`pipeline.eval.stereo.StereoEvaluator`), and the baselines scored on the same pixels."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.eval.stereo import StereoEvaluator, trivial_disparity_priors
from pipeline.eval.stereo_baselines import SgbmSettings, sgbm_disparity
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import focal_length, stereo_baseline
from pipeline.masks.gt import foreground_mask
from pipeline.progress import track
from pipeline.stereo.inference import predict_disparity
from pipeline.stereo.model import HD3Stereo
from pipeline.store import DEFAULT_SHARD_BYTES, DEPTH_GT, DISPARITY, FRAMES, MASKS, StoreError, StoreReader, StoreWriter


def infer_store(model: HD3Stereo, classes: list[str], frames: str | Path, masks: str | Path, out: str | Path,
                splits: list[str], producer: str, device: str | torch.device = "cpu",
                shard_bytes: int = DEFAULT_SHARD_BYTES, progress: bool = True,
                frame_ranges: dict[str, range] | None = None) -> None:  # fmt: skip
    """Write the ``disparity`` store ``out`` (disparity, confidence and forward seconds per frame) for
    ``splits``; score it with :func:`evaluate_store`.

    Test-time masks (input of split models) come from ``masks``. ``frame_ranges``: per split, the frame
    indices to write (one shard, :mod:`pipeline.shards`; default every frame); maps stay padded to the
    split's size in ``frames``, so shard stores merge into the store of the whole split.
    """
    fr_store = StoreReader(frames, FRAMES)
    mk_store = StoreReader(masks, MASKS)
    with StoreWriter(out, DISPARITY, producer=producer, attrs={"classes": classes}, shard_bytes=shard_bytes) as st:
        for split in splits:
            fr, mk = fr_store.split(split), mk_store.split(split)
            if mk.frame_ids != fr.frame_ids:
                raise ValueError(f"{masks}: split {split!r} frames differ from {frames}")
            indices = frame_ranges[split] if frame_ranges is not None else range(len(fr))
            writer = st.split(split, [fr.frame_ids[i] for i in indices], map_shape=fr.map_shape)
            for j, i in enumerate(track(indices, f"{producer} {split}", enabled=progress)):
                fg = foreground_mask(mk.map("instance", i), mk.ragged("instances", i, "type"), classes)
                disp, conf, seconds = predict_disparity(model, fr.map("left", i), fr.map("right", i), fg, device)
                writer.write(j, disparity=disp, confidence=conf, seconds=np.float64(seconds))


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
