"""Benchmark of the detector's point ops (one thread): FPS, grid ball query vs chunked cdist, three-NN.

    python benchmarks/bench_detector.py          # prints seconds per call and the speed-ups

Targets (issue 10): FPS 16384 -> 4096 at most 0.1 s on one core; the grid ball query at least 5x faster
than the chunked cdist over the same points.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from pipeline.detector import ops


def _best(fn, repeat: int = 3) -> float:  # type: ignore[no-untyped-def]
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    # a LiDAR-like layout: 16384 points over 80 x 4 x 70 m, denser near the sensor
    z = (rng.random(16384) ** 2 * 70).astype(np.float32)
    p = np.column_stack([(rng.random(16384) - 0.5) * (10 + z), rng.random(16384) * 3 - 1, z]).astype(np.float32)
    t_fps = _best(lambda: ops.farthest_point_sample(p, 4096))
    idx = ops.farthest_point_sample(p, 4096).numpy()
    c = p[idx]
    print(f"FPS 16384 -> 4096: {t_fps:.4f} s (target <= 0.1 s)")
    pt, ct = torch.from_numpy(p), torch.from_numpy(c)
    for radius, ns in ((0.1, 16), (0.5, 32)):
        t_grid = _best(lambda: ops.ball_query(p, c, radius, ns))
        t_cdist = _best(lambda: ops.ball_query_cdist(pt, ct, radius, ns), repeat=1)
        same = np.array_equal(
            ops.ball_query(p, c, radius, ns).numpy(), ops.ball_query_cdist(pt, ct, radius, ns).numpy()
        )
        print(
            f"ball query 4096 x 16384 r={radius} ns={ns}: grid {t_grid:.4f} s, cdist {t_cdist:.4f} s, "
            f"speed-up {t_cdist / t_grid:.1f}x (target >= 5x), identical {same}"
        )
    t_nn = _best(lambda: ops.three_nn(pt[None], ct[None]))
    t_nn_ref = _best(lambda: ops.three_nn_reference(pt[:4096], ct), repeat=1) * 4
    print(f"three-NN 16384 <- 4096: KD-tree {t_nn:.4f} s, brute force (extrapolated) {t_nn_ref:.4f} s")


if __name__ == "__main__":
    main()
