"""Stage infer_stereo: disparity and confidence for every train, val and test frame (of the splits the
test-time masks store has: masks=labels has none for unlabelled test frames), per class group, and the
stereo measurements on the val split. Fanned out by shard (:mod:`pipeline.shards`, ``fanout.shards``):

    python -m stages.infer_stereo --shard K   # stage infer_stereo_shard@K: the network on shard K's frames
                                              # -> <paths.disparity_dir>_shards/K/<group>.zarr
    python -m stages.infer_stereo --merge     # stage infer_stereo: the shards -> paths.disparity_dir, scored
    python -m stages.infer_stereo             # both in one process (every shard, then the merge)

Reads params.yaml: fanout, profile.stereo_groups/shard_mb/stereo.device, masks, class_groups, stereo_eval.

The merge writes ``paths.disparity_dir``/<group>.zarr, ``paths.metrics_dir``/stereo.json (top level: the
first group of ``profile.stereo_groups``; every group under ``groups``; the evaluation's settings under
``settings``; the baselines under ``baselines``) and the confidence analysis
``paths.plots_dir``/stereo/confidence_<group>.csv (disparity error per confidence bin). The scores are
computed from the merged store, so they do not depend on the number of shards.

Wall-clock timings (network and SGBM seconds per frame) go to ``paths.disparity_dir``/timing.json,
not to stereo.json: they change from run to run, and stereo.json is committed, so a run with nothing
changed leaves git clean. Every output directory is built beside the old one and swapped in at the
end, so a failed or killed run leaves the previous output intact.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import shutil
from pathlib import Path
from typing import Any

from pipeline.eval.stereo import band_names
from pipeline.eval.stereo_baselines import SgbmSettings
from pipeline.jsonio import to_jsonable, write_json
from pipeline.progress import summary_line
from pipeline.shards import FanoutConfig, merge_stores, shard_dir, shard_frames
from pipeline.stereo.persist import load_stereo_model
from pipeline.stereo.run import evaluate_baselines, evaluate_store, infer_store
from pipeline.store import DISPARITY, FRAMES, MASKS, StoreReader
from stages.config import (
    MasksConfig,
    PathsConfig,
    ProfileConfig,
    StereoEvalConfig,
    load_section,
    read_class_group,
    read_params,
    stage_parser,
)
from stages.fanout import add_fanout_arguments, run_fanout

#: Significant digits of the floats in stereo.json: the last bits of a float sum depend on the thread
#: count, and a committed metrics file must not change when nothing that matters did.
METRIC_DIGITS = 6
GT_KINDS = {"sparse": "projected sparse LiDAR depth (depth_gt.sparse)",
            "dense": "completed depth (depth_gt.dense, IP-Basic)"}  # fmt: skip


def rounded(obj: Any, digits: int = METRIC_DIGITS) -> Any:
    """``obj`` with every float rounded to ``digits`` significant digits (NaN/inf kept)."""
    if isinstance(obj, float):
        return obj if not math.isfinite(obj) or obj == 0 else float(f"{obj:.{digits}g}")
    if isinstance(obj, dict):
        return {k: rounded(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v, digits) for v in obj]
    return obj


def eval_settings(ev: StereoEvalConfig, masks: MasksConfig, paths: PathsConfig, n_val: int) -> dict[str, Any]:
    """What the numbers of stereo.json measured (stored next to them)."""
    oracle = masks.name == "labels" or Path(masks.store) == Path(paths.masks_gt)
    return {
        "split": "val", "frames": n_val,
        "gt": ev.gt, "gt_description": GT_KINDS.get(ev.gt, ev.gt),
        "far_depth_m": ev.far_depth,
        "subsets": {"all": "every pixel with GT", "fg": "GT-mask pixels of the class group (mask_gt)",
                    "fg_far": f"fg pixels with GT depth > {ev.far_depth:g} m"},
        "d1": {"abs_px": ev.d1_abs_px, "rel": ev.d1_rel,
               "rule": "outlier when |error| > abs_px and > rel * GT disparity (KITTI 2015)"},
        "confidence_bin": ev.confidence_bin, "distance_bands": band_names(ev.distance_bands),
        "test_masks": {"name": masks.name, "store": masks.store, "oracle": oracle,
                       "note": ("ORACLE: test-time masks from GT boxes and GT depth (an upper bound)" if oracle
                                else "test-time masks predicted without GT")},
    }  # fmt: skip


def write_confidence_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(to_jsonable(rounded(rows)))


def swap_in(tmp: Path, out: Path) -> None:
    """Replace directory ``out`` by ``tmp`` (the old one is removed only once the new one is in place)."""
    old = out.with_name(f".{out.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if out.exists():
        out.rename(old)
    tmp.rename(out)
    shutil.rmtree(old, ignore_errors=True)


def inference_splits(paths: PathsConfig, masks: MasksConfig) -> list[str]:
    """The splits to run the network on: every split of the frames store that the test-time masks
    store holds (a val split is required: the merge scores it)."""
    if not Path(masks.store).exists():
        raise FileNotFoundError(f"masks={masks.name}: test-time mask store {masks.store} does not exist")
    frames = StoreReader(paths.frames, FRAMES)
    mask_splits = set(StoreReader(masks.store, MASKS).splits)
    splits: list[str] = [s for s in ("train", "val", "test") if s in frames.splits and s in mask_splits]
    for s in sorted(set(frames.splits) - mask_splits):  # e.g. masks=labels: unlabelled test frames have no GT masks
        print(f"infer_stereo: split {s!r} left out: the masks={masks.name} store {masks.store} has no masks for it")
    if "val" in frames.splits and "val" not in mask_splits:
        raise ValueError(f"masks={masks.name}: the test-time mask store {masks.store} has no val split; "
                         f"infer_stereo scores the stereo networks on val (re-run the stage that writes it)")  # fmt: skip
    if "val" not in splits or len(frames.split("val")) == 0:
        raise ValueError(f"{paths.frames}: the val split is missing or has no frames; infer_stereo scores the "
                         f"stereo networks on val (data.splits must include val with at least one frame)")  # fmt: skip
    return splits


def run_shard(params: dict[str, Any], shard: int) -> None:
    """Stage infer_stereo_shard@``shard``: every group's network on the shard's frames of every split."""
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    masks = load_section(params, "masks", MasksConfig)
    fanout = load_section(params, "fanout", FanoutConfig)
    fanout.check(shard)
    splits = inference_splits(paths, masks)
    frames = StoreReader(paths.frames, FRAMES)
    ranges = shard_frames({s: frames.split_ids[s] for s in splits}, shard, fanout.count)
    groups = {g: read_class_group(params, g) for g in profile.stereo_groups}
    out_dir = shard_dir(paths.disparity_dir, shard)
    tmp_dir = out_dir.with_name(f".{out_dir.name}.tmp")
    shutil.rmtree(tmp_dir, ignore_errors=True)
    tmp_dir.mkdir(parents=True)
    for group, classes in groups.items():
        model, _ = load_stereo_model(Path(paths.stereo_models) / f"{group}.pt", profile.stereo.device)
        infer_store(model, classes, paths.frames, masks.store, tmp_dir / f"{group}.zarr", splits,
                    producer="infer_stereo", device=profile.stereo.device, shard_bytes=profile.shard_mb * 2**20,
                    frame_ranges=ranges)  # fmt: skip
    write_json(tmp_dir / "shard.json", {"shard": shard, "of": fanout.count,
                                        "frames": {s: [r.start, r.stop] for s, r in ranges.items()}})  # fmt: skip
    swap_in(tmp_dir, out_dir)
    print(
        f"infer_stereo shard {shard} of {fanout.count}: "
        + ", ".join(f"{s} frames {r.start}..{r.stop - 1}" if len(r) else f"{s} none" for s, r in ranges.items())
    )


def merge(params: dict[str, Any]) -> None:
    """Stage infer_stereo: merge the shards into ``paths.disparity_dir`` and score the val split."""
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    masks = load_section(params, "masks", MasksConfig)
    ev = load_section(params, "stereo_eval", StereoEvalConfig)
    fanout = load_section(params, "fanout", FanoutConfig)
    splits = inference_splits(paths, masks)
    groups = {g: read_class_group(params, g) for g in profile.stereo_groups}
    frames = StoreReader(paths.frames, FRAMES)
    n_val = len(frames.split("val"))
    out_dir = Path(paths.disparity_dir)
    tmp_dir = out_dir.with_name(f".{out_dir.name}.tmp")
    shutil.rmtree(tmp_dir, ignore_errors=True)
    tmp_dir.mkdir(parents=True)
    results: dict[str, Any] = {}
    timing: dict[str, Any] = {"device": profile.stereo.device, "shards": fanout.count, "groups": {}}
    sgbm = SgbmSettings(**dataclasses.asdict(ev.sgbm))
    for k in fanout.shards:
        written = json.loads((shard_dir(paths.disparity_dir, k) / "shard.json").read_text())
        if written.get("of") != fanout.count:
            raise ValueError(f"{shard_dir(paths.disparity_dir, k) / 'shard.json'}: written as shard {k} of "
                             f"{written.get('of')}, fanout.shards has {fanout.count}; re-run infer_stereo_shard")  # fmt: skip
    for group, classes in groups.items():
        merged = tmp_dir / f"{group}.zarr"
        merge_stores([shard_dir(paths.disparity_dir, k) / f"{group}.zarr" for k in fanout.shards], merged, DISPARITY,
                     producer="infer_stereo", expected={s: frames.split_ids[s] for s in splits},
                     map_shapes={s: frames.split(s).map_shape for s in splits},
                     shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
        evaluator = evaluate_store(merged, paths.frames, paths.depth_gt, paths.masks_gt, classes, split="val",
                                   gt_kind=ev.gt, far_depth=ev.far_depth, bin_width=ev.confidence_bin,
                                   d1_abs_px=ev.d1_abs_px, d1_rel=ev.d1_rel, bands=ev.distance_bands)  # fmt: skip
        result = evaluator.result()
        timing["groups"][group] = {"network_seconds_per_frame": result.pop("seconds_per_frame")}
        results[group] = {"classes": classes, **result}
        rows = evaluator.confidence_bins()
        write_confidence_csv(Path(paths.plots_dir) / "stereo" / f"confidence_{group}.csv", rows)
        results[group]["confidence"]["bins"] = rows
        # what a network must beat: SGBM, the median disparity, and the median disparity of each image row
        baselines, seconds = evaluate_baselines(paths.frames, paths.depth_gt, paths.masks_gt, classes, gt_kind=ev.gt,
                                                far_depth=ev.far_depth, d1_abs_px=ev.d1_abs_px, d1_rel=ev.d1_rel,
                                                sgbm=sgbm)  # fmt: skip
        results[group]["baselines"] = baselines
        timing["groups"][group].update({f"{k}_seconds_per_frame": v for k, v in seconds.items()})
    first = profile.stereo_groups[0]
    settings = eval_settings(ev, masks, paths, n_val)
    write_json(tmp_dir / "timing.json", timing)
    swap_in(tmp_dir, out_dir)
    write_json(Path(paths.metrics_dir) / "stereo.json",
               rounded({"settings": settings, **results[first], "group": first, "groups": results}))  # fmt: skip
    summary = {g: {"epe": r["epe"], "d1": r["d1"], "epe_fg": r["epe_subsets"]["fg"],
                   "absrel_fg": r["absrel"]["fg"], "spearman_fg": r["confidence"]["spearman"],
                   "sgbm_epe": r["baselines"]["sgbm"]["epe"], "sgbm_epe_fg": r["baselines"]["sgbm"]["epe_subsets"]["fg"],
                   **timing["groups"][g]} for g, r in results.items()}  # fmt: skip
    for g, r in summary.items():  # one line per group; the full metrics are in stereo.json
        print(summary_line(f"infer_stereo@{g}", f"val ({ev.gt} GT, masks={masks.name}{' ORACLE' if settings['test_masks']['oracle'] else ''})",
                           epe=(r["epe"], "px"), d1=r["d1"], epe_fg=(r["epe_fg"], "px"), absrel_fg=r["absrel_fg"],
                           spearman_fg=r["spearman_fg"], sgbm_epe=(r["sgbm_epe"], "px"), sgbm_epe_fg=(r["sgbm_epe_fg"], "px"),
                           network=(r["network_seconds_per_frame"], "s/frame")), flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__ or "")
    add_fanout_arguments(parser, "run the network on this shard's frames only", "merge the shards, score val")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    run_fanout(args, params, lambda k: run_shard(params, k), lambda: merge(params))


if __name__ == "__main__":
    main()
