"""Ingest a KITTI object root (real or synthetic) into a ``frames`` zarr store (schema ``FRAMES``).

Frames are read by parallel worker processes and written in order by this process, so memory holds a
few frames plus one shard per array, whatever the size of the dataset. Every split's file list is
checked before any frame is read, so a wrong ImageSets list fails at once, naming the split file.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from pipeline.kitti.frame import KittiFrame, read_frame, stereo_pair_size
from pipeline.kitti.labels import CLASSES, labels_to_columns
from pipeline.kitti.layout import KittiRoot, check_split_files, split_frames
from pipeline.parallel import ordered_map
from pipeline.progress import track
from pipeline.store import DEFAULT_SHARD_BYTES, FRAMES, StoreWriter, count_files


@dataclass(frozen=True)
class _Job:
    root: str
    split: str
    with_plane: bool
    with_semantic: bool


def _load(job: _Job, frame: str) -> KittiFrame:
    return read_frame(KittiRoot(job.root), job.split, frame, job.with_plane, job.with_semantic)


def _extra_present(root: KittiRoot, split: str, kind: str) -> bool:
    return (root.subset_dir(split) / kind).is_dir()


def ingest(root: str | Path, splits: list[str], out: str | Path, workers: int = 1,
           shard_bytes: int = DEFAULT_SHARD_BYTES, progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Read ``splits`` of the KITTI root into the store ``out``; returns a summary (counts, timings).

    The test split without ``ImageSets/test.txt`` is every image of ``testing/image_2``.
    A split's ``planes/`` and ``semantic/`` extras are ingested when their directory exists (then every
    frame must have its file). Labels are read for splits under ``training/``.
    """
    kroot = KittiRoot(root)
    if not kroot.root.is_dir():
        raise FileNotFoundError(f"KITTI root {kroot.root} does not exist (set data.root)")
    frame_lists = {split: split_frames(kroot, split) for split in splits}
    for split, frames in frame_lists.items():
        check_split_files(kroot, split, frames, need_labels=kroot.has_labels(split))
    summary: dict[str, Any] = {"splits": {}}
    start = time.perf_counter()
    with StoreWriter(out, FRAMES, producer="ingest", attrs={"classes": list(CLASSES)},
                     shard_bytes=shard_bytes) as store:  # fmt: skip
        for split, frames in frame_lists.items():
            sizes = [stereo_pair_size(kroot, split, f) for f in frames]
            map_shape = (max((s[0] for s in sizes), default=1), max((s[1] for s in sizes), default=1))
            job = _Job(str(kroot.root), split, _extra_present(kroot, split, "planes"),
                       _extra_present(kroot, split, "semantic"))  # fmt: skip
            writer = store.split(split, frames, map_shape=map_shape)
            n_points = 0
            n_objects = 0
            items = ordered_map(partial(_load, job), frames, workers)
            for i, fr in enumerate(track(items, f"ingest {split}", total=len(frames), enabled=progress)):
                arrays: dict[str, Any] = {"left": fr.left, "right": fr.right, "calib": fr.calib.as_array(),
                                          "lidar": fr.lidar_rect}  # fmt: skip
                if fr.labels is not None:
                    arrays["labels"] = labels_to_columns(fr.labels)
                    n_objects += len(fr.labels)
                if fr.plane is not None:
                    arrays["plane"] = fr.plane
                if fr.semantic is not None:
                    arrays["semantic"] = fr.semantic
                writer.write(i, **arrays)
                n_points += len(fr.lidar_rect)
            summary["splits"][split] = {"frames": len(frames), "points": n_points, "objects": n_objects,
                                        "map_shape": list(map_shape)}  # fmt: skip
    elapsed = time.perf_counter() - start
    total = sum(s["frames"] for s in summary["splits"].values())
    summary.update(seconds=elapsed, frames_per_second=total / elapsed if elapsed else 0.0,
                   store_files=count_files(out))  # fmt: skip
    return summary
