"""Benchmark: one KITTI-size frame (1242 x 375) from disparity to the filtered cloud, on one CPU core.

Run: ``python benchmarks/bench_clouds.py [--runs 50]``

The frame: KITTI's calibration of training frame 000000, a road plane tilted 1 degree at 1.65 m,
two cars (foreground masks), a building and trees (background), exact disparity with noise, random
confidence. Timed per run: the group's instance lookup and :func:`stereo_cloud` -- Eq. 1, foreground and
road-region (below the nominal horizon) classes, area scope, RANSAC ground plane (100 iterations on
up to 4000 candidates, least-squares refit), ground selection. Median and minimum in ms per frame, wall clock
and the thread's CPU time (the latter is what an unshared core takes on a loaded machine); the budget
is 10 ms.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import yaml

from pipeline.clouds.build import CloudsConfig, instance_lookup, stereo_cloud
from pipeline.geometry.frames import image_to_rect, stereo_baseline
from pipeline.geometry.planes import normalize_plane, plane_angle_deg
from pipeline.kitti.calib import parse_calib

CALIB = """\
P0: 7.070493e+02 0 6.040814e+02 0 0 7.070493e+02 1.805066e+02 0 0 0 1 0
P1: 7.070493e+02 0 6.040814e+02 -3.797842e+02 0 7.070493e+02 1.805066e+02 0 0 0 1 0
P2: 7.070493e+02 0 6.040814e+02 4.575831e+01 0 7.070493e+02 1.805066e+02 -3.454157e-01 0 0 1 4.981016e-03
P3: 7.070493e+02 0 6.040814e+02 -3.341081e+02 0 7.070493e+02 1.805066e+02 2.330660e+00 0 0 1 3.201153e-03
R0_rect: 1 0 0 0 1 0 0 0 1
Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0
"""
H, W = 375, 1242


def frame(seed: int = 0) -> dict[str, object]:
    rng = np.random.default_rng(seed)
    calib = parse_calib(CALIB, "bench")
    P2 = calib.P2
    plane = normalize_plane(np.array([0.0, -np.cos(np.radians(1)), np.sin(np.radians(1)), 1.65]))
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    a = np.stack(image_to_rect(u, v, np.zeros_like(u), P2), -1)
    b = np.stack(image_to_rect(u, v, np.ones_like(u), P2), -1) - a
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = -(a @ plane[:3] + plane[3]) / (b @ plane[:3])
    depth = np.where(np.isfinite(depth) & (depth > 0) & (depth < 80), depth, 60.0)  # sky/far: a facade at 60 m
    depth[60:200, 0:300] = 18.0  # building
    depth[80:190, 1000:1242] = 9.0  # trees
    instance = np.zeros((H, W), np.uint16)
    for k, (v0, v1, u0, u1, z) in enumerate([(170, 230, 500, 640, 14.0), (175, 205, 760, 830, 32.0)], start=1):
        depth[v0:v1, u0:u1] = z
        instance[v0:v1, u0:u1] = k
    base = stereo_baseline(calib)
    disparity = (P2[0, 0] * base / depth * (1 + rng.normal(0, 0.01, depth.shape))).astype(np.float32)
    disparity[rng.random(depth.shape) < 0.02] = 0  # invalid pixels
    return {"calib": calib, "plane": plane, "disparity": disparity, "instance": instance,
            "types": np.array([0, 0], np.uint8), "confidence": rng.random((H, W)).astype(np.float32)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=50)
    args = parser.parse_args()
    f = frame()
    calib = f["calib"]
    conf = Path(__file__).resolve().parents[1] / "conf" / "clouds" / "stereo.yaml"
    params = CloudsConfig(**yaml.safe_load(conf.read_text()))  # the default clouds section
    base = stereo_baseline(calib)  # type: ignore[arg-type]

    def run() -> object:
        lookup = instance_lookup(f["types"], ["Car"], ["Car"])  # type: ignore[arg-type]
        return stereo_cloud(f["disparity"], f["confidence"], f["instance"], lookup, None, calib.P2, base, params)  # type: ignore[arg-type, attr-defined]

    cloud = run()  # compile / load the numba cache
    times, cpu = [], []
    for _ in range(args.runs):
        t, c = time.perf_counter(), time.thread_time()
        cloud = run()
        times.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
    ms, cpu_ms = np.array(times) * 1e3, np.array(cpu) * 1e3
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print(f"disparity -> filtered cloud, {W}x{H}, one core: median {np.median(ms):.2f} ms, min {ms.min():.2f} ms "
          f"({args.runs} runs); CPU time of this thread: median {np.median(cpu_ms):.2f} ms, min {cpu_ms.min():.2f} ms "
          "(what one unshared core would take; wall times grow with the machine's load)")  # fmt: skip
    c = cloud
    print(f"points: {c.counts().tolist()} (fg, ground, total); RANSAC candidates {c.fit_points}, inliers {c.inliers}; "  # type: ignore[attr-defined]
          f"plane error {plane_angle_deg(c.plane, f['plane']):.3f} deg; fallback {c.fallback}")  # type: ignore[attr-defined, arg-type]


if __name__ == "__main__":
    main()
