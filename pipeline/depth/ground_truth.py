"""The depth ground truth of a frames store: projected sparse LiDAR depth, IP-Basic dense depth and
GT disparity, written as a ``depth_gt`` store (schema :data:`pipeline.store.DEPTH_GT`)."""

from __future__ import annotations

import dataclasses
from functools import partial
from pathlib import Path
from typing import Any

from pipeline.depth.completion import complete
from pipeline.depth.disparity import disparity_from_depth
from pipeline.depth.ip_basic import FastOptions, MultiscaleOptions
from pipeline.depth.projection import project_points
from pipeline.framewise import map_frames
from pipeline.geometry.calibration import Calibration
from pipeline.store import DEFAULT_SHARD_BYTES, DEPTH_GT, FRAMES, StoreReader


def _frame_depth(frames: str, method: str, options: dict[str, Any], min_depth: float,
                 split: str, index: int) -> dict[str, Any]:  # fmt: skip
    reader = StoreReader(frames, FRAMES).split(split)
    calib = Calibration.from_array(reader.frame("calib", index))
    shape = reader.image_shape(index)
    points = reader.ragged("lidar", index)
    sparse, counts = project_points(points[:, :3], calib.P2, shape, min_depth)
    dense = complete(sparse, method, **options)
    disparity = disparity_from_depth(dense, calib)
    # The right view's GT (LiDAR projected with P3) serves the swap-and-flip augmentation of training.
    sparse_right, _ = project_points(points[:, :3], calib.P3, shape, min_depth)
    dense_right = complete(sparse_right, method, **options)
    return {"sparse": sparse, "dense": dense, "disparity": disparity, "valid": dense > 0,
            "dense_right": dense_right, "disparity_right": disparity_from_depth(dense_right, calib),
            "_counts": dataclasses.asdict(counts)}  # fmt: skip


def build_depth_gt(frames: str | Path, out: str | Path, method: str, options: FastOptions | MultiscaleOptions,
                   min_depth: float, splits: list[str] | None = None, workers: int = 1,
                   shard_bytes: int = DEFAULT_SHARD_BYTES, progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Write the depth GT of ``splits`` (default: every split of the frames store); returns statistics.

    Statistics per split: frames, sparse density (fraction of pixels with a LiDAR point), dense
    coverage (fraction of pixels filled), and the projection's point counts (kept / too near /
    outside the image / hidden behind a nearer point).
    """
    store = StoreReader(frames, FRAMES)
    chosen = splits or store.splits
    ids = {s: store.split_ids[s] for s in chosen}
    shapes = {s: store.split(s).map_shape for s in chosen}
    stats: dict[str, dict[str, float]] = {s: {"frames": 0, "sparse_density": 0.0, "dense_coverage": 0.0,
                                              "kept": 0, "not_in_front": 0, "outside": 0, "occluded": 0}
                                          for s in chosen}  # fmt: skip

    def collect(split: str, _i: int, result: dict[str, Any]) -> None:
        st = stats[split]
        st["frames"] += 1
        st["sparse_density"] += float((result["sparse"] > 0).mean())
        st["dense_coverage"] += float(result["valid"].mean())
        for key in ("kept", "not_in_front", "outside", "occluded"):
            st[key] += result["_counts"][key]

    fn = partial(_frame_depth, str(frames), method, dataclasses.asdict(options), min_depth)
    map_frames(fn, out, DEPTH_GT, "depth_gt", ids, map_shapes=shapes,
               attrs={"method": method, "options": dataclasses.asdict(options), "min_depth": min_depth},
               workers=workers, shard_bytes=shard_bytes, progress=progress, on_result=collect)  # fmt: skip
    for st in stats.values():
        n = max(st["frames"], 1)
        st["sparse_density"] /= n
        st["dense_coverage"] /= n
    return stats
