"""Time a full KITTI object evaluation on a val-sized synthetic set (3,769 frames), on one core.

The set is generated in memory: about 8 ground-truth objects per frame (Car, Pedestrian, Cyclist,
Van, Truck, DontCare; 2D boxes projected from the 3D boxes with a KITTI-like P2) and about 20
detections (noisy copies of most objects, some duplicates, false positives). A full evaluation is
all 3 classes x 3 difficulties, both overlap settings, bbox / bev / 3d / aos, R11 and R40.

    python benchmarks/bench_kitti_eval.py            # numba cache as it is (first call = cache load)
    python benchmarks/bench_kitti_eval.py --cold     # empty numba cache: first call = JIT compile
    python benchmarks/bench_kitti_eval.py --files    # also time the CLI path (write + read files)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

# One core, before numpy / numba load their thread pools.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"
if "--cold" in sys.argv:
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="numba-cold-")

import numpy as np

from pipeline.eval.kitti import evaluate, evaluate_dirs
from pipeline.geometry.boxes import alpha_from_ry, corners_3d
from pipeline.kitti.labels import Labels, write_labels

N_FRAMES = 3769
IMAGE_W, IMAGE_H = 1242.0, 375.0
FOCAL, CU, CV = 721.5, 609.6, 172.9
# type: (probability, mean h, w, l in metres)
GT_TYPES = {
    "Car": (0.50, (1.53, 1.63, 3.88)),
    "Pedestrian": (0.14, (1.76, 0.66, 0.84)),
    "Cyclist": (0.07, (1.74, 0.60, 1.76)),
    "Van": (0.07, (2.21, 1.90, 5.08)),
    "Truck": (0.04, (3.25, 2.59, 10.1)),
    "DontCare": (0.18, (1.0, 1.0, 1.0)),
}
EVAL_TYPES = ("Car", "Pedestrian", "Cyclist")


def _project_bbox(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) camera boxes -> (N, 4) image boxes of their projected corners, clipped to the image."""
    c = corners_3d(boxes)
    u = FOCAL * c[..., 0] / c[..., 2] + CU
    v = FOCAL * c[..., 1] / c[..., 2] + CV
    bbox = np.stack([u.min(1), v.min(1), u.max(1), v.max(1)], axis=1)
    return np.clip(bbox, [0, 0, 0, 0], [IMAGE_W, IMAGE_H, IMAGE_W, IMAGE_H])


def _random_boxes(rng: np.random.Generator, types: np.ndarray) -> np.ndarray:
    dims = np.array([GT_TYPES[t][1] for t in types]).reshape(-1, 3) * rng.normal(1.0, 0.08, (len(types), 3))
    z = rng.uniform(5.0, 60.0, len(types))
    x = rng.uniform(-0.6, 0.6, len(types)) * z
    y = rng.normal(1.65, 0.1, len(types))
    ry = rng.uniform(-np.pi, np.pi, len(types))
    return np.column_stack([dims, x, y, z, ry])


def _table(
    types: np.ndarray, boxes: np.ndarray, rng: np.random.Generator, score: np.ndarray | None
) -> Labels:
    bbox = _project_bbox(boxes)
    n = len(types)
    return Labels(
        type=types, truncated=rng.choice([0.0, 0.0, 0.0, 0.1, 0.3, 0.6], n),
        occluded=rng.choice(4, n, p=[0.55, 0.3, 0.12, 0.03]),
        alpha=alpha_from_ry(boxes[:, 6], boxes[:, 3], boxes[:, 5]), bbox=bbox, dimensions=boxes[:, :3],
        location=boxes[:, 3:6], rotation_y=boxes[:, 6], score=score,
    )  # fmt: skip


def make_frame(rng: np.random.Generator) -> tuple[Labels, Labels]:
    """One frame: ~8 GT objects and ~20 detections."""
    names = list(GT_TYPES)
    probs = np.array([GT_TYPES[t][0] for t in names])
    gt_types = rng.choice(names, size=max(1, rng.poisson(8)), p=probs / probs.sum())
    gt_boxes = _random_boxes(rng, gt_types)
    gt = _table(gt_types, gt_boxes, rng, None)
    # Detections: noisy copies (~85 % of evaluated objects, a few duplicates) plus false positives.
    src = np.flatnonzero(np.isin(gt_types, EVAL_TYPES + ("Van",)) & (rng.random(len(gt_types)) < 0.85))
    src = np.concatenate([src, rng.choice(src, size=min(len(src), rng.poisson(1)))]) if len(src) else src
    det_types = np.where(gt_types[src] == "Van", "Car", gt_types[src])
    noise = gt_boxes[src, 5:6] / 30.0  # errors grow with depth
    det_boxes = gt_boxes[src].copy()
    det_boxes[:, :3] *= rng.normal(1.0, 0.05, (len(src), 3))
    det_boxes[:, 3:6] += rng.normal(0.0, 0.15, (len(src), 3)) * noise
    det_boxes[:, 6] += rng.normal(0.0, 0.15, len(src))
    n_fp = max(0, 20 - len(src) + rng.integers(-3, 4))
    fp_types = rng.choice(EVAL_TYPES, size=n_fp, p=[0.6, 0.25, 0.15])
    det_types = np.concatenate([det_types, fp_types])
    det_boxes = np.concatenate([det_boxes, _random_boxes(rng, fp_types)])
    score = np.concatenate([rng.beta(5, 2, len(src)), rng.beta(2, 5, n_fp)])
    return gt, _table(det_types, det_boxes, rng, score)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=N_FRAMES)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cold", action="store_true", help="empty numba cache (JIT compile on first call)")
    parser.add_argument("--files", action="store_true", help="also time evaluate_dirs on written files")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    frames = [make_frame(rng) for _ in range(args.frames)]
    gt, det = [f[0] for f in frames], [f[1] for f in frames]
    n_gt, n_det = sum(map(len, gt)), sum(map(len, det))
    print(f"generated {args.frames} frames, {n_gt / args.frames:.1f} GT and {n_det / args.frames:.1f} "
          f"detections per frame in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    t0 = time.perf_counter()
    result = evaluate(gt, det)
    print(f"first call ({'JIT compile' if args.cold else 'numba cache load'} + evaluation): "
          f"{time.perf_counter() - t0:.2f} s")  # fmt: skip
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        evaluate(gt, det)
        times.append(time.perf_counter() - t0)
    print(f"full evaluation (3 classes, strict + loose, bbox/bev/3d/aos, R11 + R40), one core: "
          f"best {min(times):.2f} s, median {np.median(times):.2f} s of {args.repeat}")  # fmt: skip
    ap = result["ap"]["Car"]["strict"]
    print(f"(Car strict 3d R40 moderate = {ap['3d']['R40']['moderate']:.2f}, "
          f"bbox R11 moderate = {ap['bbox']['R11']['moderate']:.2f})")  # fmt: skip
    if args.files:
        with tempfile.TemporaryDirectory() as tmp:
            os.makedirs(f"{tmp}/gt"), os.makedirs(f"{tmp}/det")
            for i, (g, d) in enumerate(frames):
                write_labels(f"{tmp}/gt/{i:06d}.txt", g)
                write_labels(f"{tmp}/det/{i:06d}.txt", d)
            t0 = time.perf_counter()
            evaluate_dirs(f"{tmp}/gt", f"{tmp}/det")
            print(
                f"evaluate_dirs (read {2 * args.frames} files + evaluate): {time.perf_counter() - t0:.2f} s"
            )


if __name__ == "__main__":
    main()
