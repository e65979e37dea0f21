"""Benchmark: IP-Basic completion (fast and multiscale) and LiDAR projection on one CPU core.

Run: ``python benchmarks/bench_depth.py [--runs 50] [--seed 0]``

The input is a synthetic 1242 x 375 sparse depth map of a 64-beam scan of a street (about 4 % of the
pixels, like a projected KITTI HDL-64E sweep; :mod:`pipeline.depth.synthetic_scan`). Each variant is
timed ``--runs`` times after a warm-up; the median and the minimum are printed in ms per frame. The published
IP-Basic figures (desktop CPU, Python + OpenCV): fast ~11 ms (gaussian, extrapolate), multiscale ~33 ms.
"""

from __future__ import annotations

import os

# One core for every library that threads; these must be set before numpy/OpenCV load.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import platform
import time
from collections.abc import Callable

import cv2
import numpy as np

from pipeline.depth import complete, project_to_depth_map
from pipeline.depth.synthetic_scan import (
    KITTI_IMAGE_SHAPE,
    KITTI_LIKE_P2,
    synthetic_scan,
)

VARIANTS: list[tuple[str, str, dict[str, object]]] = [
    ("fast (defaults: bilateral, no extrapolation)", "fast", {}),
    ("fast (paper: gaussian, extrapolate)", "fast", {"blur_type": "gaussian", "extrapolate": True}),
    ("multiscale (defaults: bilateral, no extrapolation)", "multiscale", {}),
    ("multiscale (gaussian, extrapolate)", "multiscale", {"blur_type": "gaussian", "extrapolate": True}),
]


def time_ms(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    """(median, min) wall time of ``fn`` in ms over ``runs`` calls after a warm-up.

    The minimum is the least disturbed run, the better figure on a machine shared with other work.
    """
    fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times)), 1e3 * float(np.min(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    cv2.setNumThreads(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass

    points = synthetic_scan(args.seed)
    sparse = project_to_depth_map(points, KITTI_LIKE_P2, KITTI_IMAGE_SHAPE)
    density = np.count_nonzero(sparse) / sparse.size
    print(f"machine: {platform.processor() or platform.machine()}, OpenCV {cv2.__version__}, 1 thread")
    print(f"input: {sparse.shape[1]} x {sparse.shape[0]}, {points.shape[0]} points, {100 * density:.1f} % px")
    print(f"load average (1 min): {os.getloadavg()[0]:.2f}")
    print(f"{'ms/frame over ' + str(args.runs) + ' runs':55s}  median      min")
    med, best = time_ms(lambda: project_to_depth_map(points, KITTI_LIKE_P2, KITTI_IMAGE_SHAPE), args.runs)
    print(f"{'projection (z-buffer)':55s} {med:7.2f}  {best:7.2f}")
    for label, method, options in VARIANTS:
        med, best = time_ms(lambda m=method, o=options: complete(sparse, m, **o), args.runs)  # type: ignore[misc]
        print(f"{label:55s} {med:7.2f}  {best:7.2f}")


if __name__ == "__main__":
    main()
