"""Write a synthetic dataset in the KITTI object layout: :func:`synthesize`.

::

    root/ImageSets/{train,val,trainval}.txt (+ test.txt)
    root/training/{image_2,image_3,velodyne,calib,label_2,planes,semantic}/NNNNNN.*
    root/testing/{image_2,image_3,velodyne,calib}/NNNNNN.*          (only when n_test > 0)

Training frames are numbered 000000.. (train first, then val); testing frames 000000.. in
``testing/`` and rendered from scene indices ``n_train + n_val + i``. Frames are rendered in
``workers`` processes; each frame depends only on ``(seed, index)``, so the files are byte-identical
whatever the number of workers. Everything is written to a temporary directory next to ``root`` that
replaces ``root`` only once complete, so an interrupted run never leaves a partial dataset there.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.kitti.calib import write_calib
from pipeline.kitti.images import write_image, write_label_map
from pipeline.kitti.labels import write_labels
from pipeline.kitti.layout import KittiRoot, write_split
from pipeline.kitti.planes import write_plane
from pipeline.kitti.velodyne import write_velodyne
from pipeline.progress import track
from pipeline.store import writer_dir
from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import render_frame
from pipeline.synth.labels import DIFFICULTIES, difficulty

_Job = tuple[SynthConfig, str, int, str, str]  # config, temp root, scene index, subset, frame id


def write_frame(root: KittiRoot, subset: str, frame_id: str, config: SynthConfig, index: int) -> dict[str, Any]:
    """Render scene ``index`` and write it as frame ``frame_id`` of ``subset`` (training/testing).

    Returns per-frame statistics (object counts, cumulative difficulty counts, points, bytes).
    """
    frame = render_frame(config, index)
    split = "train" if subset == "training" else "test"
    paths = [root.image_2(split, frame_id), root.image_3(split, frame_id), root.velodyne(split, frame_id),
             root.calib(split, frame_id)]  # fmt: skip
    write_image(paths[0], frame.image_2)
    write_image(paths[1], frame.image_3)
    write_velodyne(paths[2], frame.velodyne)
    write_calib(paths[3], frame.calib)
    stats: dict[str, Any] = {"points": len(frame.velodyne), "objects": Counter(), "difficulty": Counter()}
    if subset == "training":
        paths += [root.label_2(split, frame_id), root.plane(split, frame_id), root.semantic(split, frame_id)]
        write_labels(paths[4], frame.labels)
        write_plane(paths[5], frame.plane)
        write_label_map(paths[6], frame.semantic)
        levels = difficulty(frame.labels, config.scale)
        for cls, level in zip(frame.labels.type, levels):
            stats["objects"][str(cls)] += 1
            for code, name in enumerate(DIFFICULTIES):
                if 0 <= level <= code:
                    stats["difficulty"][f"{cls}/{name}"] += 1
    stats["bytes"] = sum(p.stat().st_size for p in paths)
    return stats


def _run_job(job: _Job) -> dict[str, Any]:
    config, root, index, subset, frame_id = job
    return write_frame(KittiRoot(root), subset, frame_id, config, index)


def _jobs(config: SynthConfig, tmp: Path) -> list[_Job]:
    jobs = [(config, str(tmp), i, "training", f"{i:06d}") for i in range(config.n_training)]
    jobs += [(config, str(tmp), config.n_training + i, "testing", f"{i:06d}") for i in range(config.n_test)]
    return jobs


def synthesize(root: str | Path, config: SynthConfig, workers: int = 1, progress: bool = False) -> dict[str, Any]:
    """Generate the dataset of ``config`` under ``root`` (replaced atomically); returns summary statistics.

    The summary holds frame counts per split, label counts per class (DontCare included), cumulative
    KITTI difficulty counts per class (easy <= moderate <= hard, heights measured with the ``scale``
    rule of :func:`~.labels.difficulty`), the same per split in ``difficulty_by_split``, mean LiDAR
    points per scan, bytes on disk and timings.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    start = time.perf_counter()
    with writer_dir(root) as tmp:  # temporaries of a killed run are removed, the old dataset replaced at the end
        kroot = KittiRoot(tmp)
        kroot.make_dirs("training", extras=("planes", "semantic"))
        if config.n_test:
            kroot.make_dirs("testing")
        results = _render_all(_jobs(config, tmp), workers, progress)
        frames = [f"{i:06d}" for i in range(config.n_training)]
        write_split(kroot.split_file("train"), frames[: config.n_train])
        write_split(kroot.split_file("val"), frames[config.n_train :])
        write_split(kroot.split_file("trainval"), frames)
        if config.n_test:
            write_split(kroot.split_file("test"), [f"{i:06d}" for i in range(config.n_test)])
    return _summary(config, results, time.perf_counter() - start, workers)


def _render_all(jobs: list[_Job], workers: int, progress: bool) -> list[dict[str, Any]]:
    results = []
    if workers == 1 or len(jobs) <= 1:
        for job in track(jobs, "synthesize", enabled=progress):
            results.append(_run_job(job))
    else:
        # spawn: workers never inherit the parent's threads or locks (torch, OpenMP) mid-state.
        with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
            for stats in track(pool.imap(_run_job, jobs, chunksize=1), "synthesize", total=len(jobs), enabled=progress):
                results.append(stats)
    return results


def _summary(config: SynthConfig, results: list[dict[str, Any]], seconds: float, workers: int) -> dict[str, Any]:
    objects: Counter[str] = Counter()
    by_split: dict[str, Counter[str]] = {}
    for i, r in enumerate(results):  # results follow _jobs: train, val, then test frames
        objects.update(r["objects"])
        split = "train" if i < config.n_train else "val" if i < config.n_training else "test"
        by_split.setdefault(split, Counter()).update(r["difficulty"])
    diff = sum(by_split.values(), Counter())
    classes = sorted(c for c in objects if c != "DontCare")

    def levels(counts: Counter[str]) -> dict[str, dict[str, int]]:
        return {c: {d: int(counts[f"{c}/{d}"]) for d in DIFFICULTIES} for c in classes}

    n_frames = len(results)
    total_bytes = int(sum(r["bytes"] for r in results))
    return {
        "frames": {"train": config.n_train, "val": config.n_val, "test": config.n_test},
        "objects": {c: int(objects[c]) for c in sorted(objects)},
        "difficulty": levels(diff),
        "difficulty_by_split": {split: levels(counts) for split, counts in by_split.items()},
        "points_per_scan": float(np.mean([r["points"] for r in results])) if results else 0.0,
        "bytes": total_bytes,
        "bytes_per_frame": total_bytes / max(n_frames, 1),
        "seconds": seconds,
        "seconds_per_frame": seconds / max(n_frames, 1),
        "workers": workers,
        "scale": config.scale,
    }
