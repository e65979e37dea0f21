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

import dataclasses
from pathlib import Path
from typing import Any

from pipeline.eval.stereo_baselines import SgbmSettings
from pipeline.jsonio import write_json
from pipeline.progress import summary_line
from pipeline.shards import FanoutConfig
from pipeline.stereo.config import StereoTrainConfig
from pipeline.stereo.score import eval_settings, inference_splits, merge_and_score, rounded
from pipeline.store import FRAMES, StoreReader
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


def run_shard(params: dict[str, Any], shard: int) -> None:
    """Stage infer_stereo_shard@``shard``: every group's network on the shard's frames of every split."""
    from pipeline.stereo.run import infer_shard  # the network (torch): the merge stage reads stores only

    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    masks = load_section(params, "masks", MasksConfig)
    fanout = load_section(params, "fanout", FanoutConfig)
    fanout.check(shard)
    splits = inference_splits(paths.frames, masks.store, masks.name)
    groups = {g: read_class_group(params, g) for g in profile.stereo_groups}
    models = {g: Path(paths.stereo_models) / f"{g}.pt" for g in groups}
    ranges = infer_shard(models, groups, paths.frames, masks.store, paths.disparity_dir, splits, shard, fanout.count,
                         device=load_section(params, "profile.stereo", StereoTrainConfig).device, shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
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
    splits = inference_splits(paths.frames, masks.store, masks.name)
    groups = {g: read_class_group(params, g) for g in profile.stereo_groups}
    n_val = len(StoreReader(paths.frames, FRAMES).split("val"))
    results, timing = merge_and_score(
        paths.disparity_dir, fanout.shards, groups, paths.frames, paths.depth_gt, paths.masks_gt, splits,
        Path(paths.plots_dir) / "stereo", gt_kind=ev.gt, far_depth=ev.far_depth, bin_width=ev.confidence_bin,
        d1_abs_px=ev.d1_abs_px, d1_rel=ev.d1_rel, bands=ev.distance_bands,
        sgbm=SgbmSettings(**dataclasses.asdict(ev.sgbm)), device=load_section(params, "profile.stereo", StereoTrainConfig).device,
        shard_bytes=profile.shard_mb * 2**20,
    )  # fmt: skip
    first = profile.stereo_groups[0]
    oracle = masks.name == "labels" or Path(masks.store) == Path(paths.masks_gt)
    settings = eval_settings(n_val=n_val, gt=ev.gt, far_depth=ev.far_depth, d1_abs_px=ev.d1_abs_px, d1_rel=ev.d1_rel,
                             confidence_bin=ev.confidence_bin, distance_bands=ev.distance_bands,
                             masks_name=masks.name, masks_store=masks.store, oracle=oracle)  # fmt: skip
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
