"""Stage clouds: the confidence-augmented pseudo-LiDAR cloud of every train and val frame, per class group.
Fanned out by shard (:mod:`pipeline.shards`, ``fanout.shards``):

    python -m stages.clouds --shard K   # stage clouds_shard@K: shard K's frames -> <paths.clouds_dir>_shards/K
    python -m stages.clouds --merge     # stage clouds: the shards -> paths.clouds_dir, measured
    python -m stages.clouds             # both in one process (every shard, then the merge)

Reads params.yaml: fanout, clouds, masks.name, profile.stereo_groups, class_groups, seed.

For each group of ``profile.stereo_groups``: ``paths.disparity_dir``/<group>.zarr (or, by ``clouds.source``:
``lidar`` the frames store's LiDAR, ``depth`` the completed GT depth of ``paths.depth_gt``, ``sgbm`` the
SGBM store ``<paths.disparity_dir>_sgbm.zarr`` of stage sgbm) and the test-time masks (``masks.store``) ->
``paths.clouds_dir``/<group>.zarr: foreground points of the group's classes and ground-plane points
(pipeline/clouds/build.py), planes, counts. Measurements of the val split go to
``paths.metrics_dir``/clouds.json (top level: the first group; every group under ``groups``); a run with
``masks=labels`` is marked ``"oracle": true`` there. A shard keeps its per-frame records beside its
stores (``<group>.records.json``); the merge sums them, so the numbers do not depend on the shards.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.clouds.build import CloudsConfig, build_cloud_records, merge_records, source_schema, summarize_records
from pipeline.eval.sgbm_store import sgbm_store_path
from pipeline.jsonio import write_json
from pipeline.progress import summary_line
from pipeline.shards import FanoutConfig, merge_stores, shard_dir, shard_frames
from pipeline.store import CLOUDS, FRAMES, MASKS, StoreReader, staged_dir
from stages.config import (
    MasksConfig,
    PathsConfig,
    ProfileConfig,
    load_section,
    read_class_group,
    read_params,
    read_seed,
    stage_parser,
)
from stages.fanout import add_fanout_arguments, run_fanout

KITTI_IMAGE_WIDTH = 1242  # px; the moderate-box height rule scales with the image width (0.5 synthetic)


def _setup(params: dict[str, Any]) -> tuple[PathsConfig, ProfileConfig, MasksConfig, CloudsConfig, FanoutConfig,
                                           dict[str, list[str]]]:  # fmt: skip
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    masks = load_section(params, "masks", MasksConfig)
    cfg = load_section(params, "clouds", CloudsConfig)
    fanout = load_section(params, "fanout", FanoutConfig)
    if not Path(masks.store).exists():
        raise FileNotFoundError(f"masks={masks.name}: test-time mask store {masks.store} does not exist")
    groups = {group: read_class_group(params, group) for group in profile.stereo_groups}
    return paths, profile, masks, cfg, fanout, groups


def source_store(paths: PathsConfig, cfg: CloudsConfig, group: str) -> Path | None:
    """The store group ``group``'s points come from (``clouds.source``); None for the LiDAR scans."""
    return {"stereo": Path(paths.disparity_dir) / f"{group}.zarr", "sgbm": sgbm_store_path(paths.disparity_dir),
            "depth": Path(paths.depth_gt)}.get(cfg.source)  # fmt: skip


def group_splits(paths: PathsConfig, masks: MasksConfig, cfg: CloudsConfig, group: str) -> list[str]:
    """The splits of group ``group``'s clouds: those of the frames store that every input store holds."""
    frames = StoreReader(paths.frames, FRAMES)
    have = set(StoreReader(masks.store, MASKS).splits)
    store = source_store(paths, cfg, group)
    if store is not None:
        have &= set(StoreReader(store, source_schema(cfg.source)).splits)
    return [s for s in ("train", "val", "test") if s in frames.splits and s in have]


def run_shard(params: dict[str, Any], shard: int) -> None:
    """Stage clouds_shard@``shard``: every group's clouds of the shard's frames, with their records."""
    paths, profile, masks, cfg, fanout, groups = _setup(params)
    fanout.check(shard)
    frames = StoreReader(paths.frames, FRAMES)
    width = frames.split([s for s in ("train", "val", "test") if s in frames.splits][0]).map_shape[1]
    # every group's store, built beside the shard folder and swapped in whole: a failed or killed run
    # leaves the previous shard (or none)
    with staged_dir(shard_dir(paths.clouds_dir, shard)) as staging:
        for group, classes in groups.items():
            splits = group_splits(paths, masks, cfg, group)
            records = build_cloud_records(paths.frames, masks.store, staging / f"{group}.zarr", classes, cfg,
                                          disparity=source_store(paths, cfg, group), splits=splits,
                                          seed=read_seed(params),
                                          height_scale=width / KITTI_IMAGE_WIDTH, workers=profile.workers,
                                          shard_bytes=profile.shard_mb * 2**20,
                                          attrs={"group": group, "masks_name": masks.name, "oracle": masks.oracle},
                                          frame_ranges=shard_frames({s: frames.split_ids[s] for s in splits}, shard,
                                                                    fanout.count))  # fmt: skip
            write_json(staging / f"{group}.records.json", {"shard": shard, "of": fanout.count, "splits": records})


def merge(params: dict[str, Any]) -> None:
    """Stage clouds: merge the shards into ``paths.clouds_dir``; the val measurements -> clouds.json."""
    paths, profile, masks, cfg, fanout, groups = _setup(params)
    frames = StoreReader(paths.frames, FRAMES)
    results: dict[str, Any] = {}
    with staged_dir(paths.clouds_dir) as staging:  # a failed or killed run leaves the previous clouds (or none)
        for group, classes in groups.items():
            splits = group_splits(paths, masks, cfg, group)
            parts = [shard_dir(paths.clouds_dir, k) for k in fanout.shards]
            merge_stores([p / f"{group}.zarr" for p in parts], staging / f"{group}.zarr", CLOUDS, producer="clouds",
                         expected={s: frames.split_ids[s] for s in splits},
                         shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
            records = []
            for p in parts:
                rec = json.loads((p / f"{group}.records.json").read_text())
                if rec.get("of") != fanout.count:
                    raise ValueError(f"{p / (group + '.records.json')}: written for {rec.get('of')} shards, fanout.shards "
                                     f"has {fanout.count}; re-run the clouds_shard stages")  # fmt: skip
                records.append(rec["splits"])
            summary = summarize_records(merge_records(records))
            val = summary.get("val", {})
            results[group] = {"classes": classes, **val.get("measurements", {}),
                              "val": {k: v for k, v in val.items() if k != "measurements"},
                              "splits": {s: {k: v for k, v in r.items() if k != "measurements"} for s, r in summary.items()}}  # fmt: skip
    first = profile.stereo_groups[0]
    write_json(Path(paths.metrics_dir) / "clouds.json",
               {**results[first], "group": first, "groups": results, "source": cfg.source,
                "masks": masks.name + (" (oracle: masks from the GT labels)" if masks.oracle else ""),
                "oracle": masks.oracle})  # fmt: skip
    for g, r in results.items():  # one line per group and split; the full figures are in clouds.json
        for s, st in r["splits"].items():
            val = {"fg in box": r.get("fg_in_box_fraction"), "moderate boxes with 10 points": r.get("moderate_boxes_with_10_points"),
                   "plane angle error (median)": ((r.get("plane_angle_error_deg") or {}).get("median"), "deg"),
                   "plane height error (median)": ((r.get("plane_height_error_m") or {}).get("median"), "m")} if s == "val" else {}  # fmt: skip
            print(summary_line(f"clouds@{g}", s, frames=st["frames"], **{"points per frame": st["mean_points"]["total"]},
                               **{"plane fallback frames": st["plane_fallback_frames"]}, **val), flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__ or "")
    add_fanout_arguments(parser, "build the clouds of this shard's frames only", "merge the shards, measure val")
    args = parser.parse_args(argv)
    params = read_params(args.params)
    run_fanout(args, params, lambda k: run_shard(params, k), lambda: merge(params))


if __name__ == "__main__":
    main()
