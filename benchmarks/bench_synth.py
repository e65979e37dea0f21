"""Benchmark of the synthetic KITTI-format world (run by hand; prints figures, asserts nothing).

    python benchmarks/bench_synth.py [--frames 8] [--dataset-frames 16]

Reports, on this machine: seconds per frame with one worker at scale 1.0 and 0.5 (render only, and
render + write of all KITTI files), the per-stage split at scale 1.0, dataset throughput with 1 and 2
worker processes, bytes on disk per frame, LiDAR points per scan and the cumulative KITTI difficulty
proportions of the generated labels.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.kitti.layout import KittiRoot
from pipeline.synth.camera import expose, render_view, sample_rig
from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import build_scene, frame_rng, render_frame
from pipeline.synth.labels import make_labels
from pipeline.synth.lidar import LidarPose, SweepGrid, scan
from pipeline.synth.raycast import PinholeCamera
from pipeline.synth.writer import synthesize, write_frame


def _timed(fn, repeats: int) -> list[float]:  # type: ignore[no-untyped-def]
    out = []
    for i in range(repeats):
        start = time.perf_counter()
        fn(i)
        out.append(time.perf_counter() - start)
    return out


def _fmt(times: list[float]) -> str:
    return f"median {np.median(times):.3f} s, min {np.min(times):.3f} s (n={len(times)})"


def stage_split(config: SynthConfig, repeats: int) -> dict[str, float]:
    """Median seconds of each stage of a frame."""
    parts: dict[str, list[float]] = {}

    def tick(name: str, start: float) -> float:
        now = time.perf_counter()
        parts.setdefault(name, []).append(now - start)
        return now

    for i in range(repeats):
        t = time.perf_counter()
        rig = sample_rig(frame_rng(config, 100 + i, 0), config.scale)
        calib, w, h = rig.calib, rig.width, rig.height
        left, right = PinholeCamera.from_projection(calib.P2, w, h), PinholeCamera.from_projection(calib.P3, w, h)
        scene = build_scene(config, frame_rng(config, 100 + i, 1), rig.half_fov)
        t = tick("scene", t)
        v2 = render_view(scene.prims, scene.street.layout, scene.light, left)
        v3 = render_view(scene.prims, scene.street.layout, scene.light, right)
        t = tick("cast+shade (2 views)", t)
        rng = np.random.default_rng(0)
        expose(v2.radiance, 1.0, config.blur_sigma, config.image_noise, rng)
        expose(v3.radiance, 1.0, config.blur_sigma, config.image_noise, rng)
        t = tick("sensor model (2 views)", t)
        make_labels(scene, left, v2.instance, config)
        t = tick("labels", t)
        grid = SweepGrid.hdl64(config.lidar_azimuth_step_deg, config.lidar_fov_deg)
        scan(scene.prims, scene.street.layout, LidarPose.from_calib(calib), grid, rng, config.lidar_max_range,
             config.lidar_range_noise, config.lidar_dropout)  # fmt: skip
        tick("lidar", t)
    return {k: float(np.median(v)) for k, v in parts.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=8, help="frames timed per setting")
    parser.add_argument("--dataset-frames", type=int, default=16, help="frames of the throughput runs")
    args = parser.parse_args()

    render_frame(SynthConfig(scale=0.25), 0)  # load the compiled kernels once
    print("== one worker, s/frame ==")
    with tempfile.TemporaryDirectory() as tmp:
        for scale in (1.0, 0.5):
            config = SynthConfig(scale=scale)
            print(f"scale {scale}: render only          {_fmt(_timed(lambda i, c=config: render_frame(c, i), args.frames))}")
            root = KittiRoot(Path(tmp) / f"s{scale}")
            root.make_dirs("training", extras=("planes", "semantic"))
            write = _timed(lambda i, r=root, c=config: write_frame(r, "training", f"{i:06d}", c, i), args.frames)
            print(f"scale {scale}: render + write files {_fmt(write)}")
        print("stage split at scale 1.0 (median s):",
              {k: round(v, 3) for k, v in stage_split(SynthConfig(scale=1.0), args.frames).items()})  # fmt: skip

        print("== dataset throughput (synthesize) ==")
        for scale in (1.0, 0.5):
            for workers in (1, 2):
                config = SynthConfig(scale=scale, n_train=args.dataset_frames, n_val=0)
                summary = synthesize(Path(tmp) / f"d{scale}-{workers}", config, workers=workers)
                print(f"scale {scale}, {workers} worker(s): {summary['seconds_per_frame']:.3f} s/frame, "
                      f"{1 / summary['seconds_per_frame']:.2f} frames/s, {summary['bytes_per_frame'] / 1e6:.2f} MB/frame, "
                      f"{summary['points_per_scan']:.0f} points/scan")  # fmt: skip

    print("== label statistics (scale 0.5, 60 frames) ==")
    with tempfile.TemporaryDirectory() as tmp:
        summary = synthesize(Path(tmp) / "stats", SynthConfig(scale=0.5, n_train=60, n_val=0), workers=2)
    n = summary["frames"]["train"]
    print("labels per frame:", {c: round(v / n, 2) for c, v in summary["objects"].items()})
    for cls, levels in summary["difficulty"].items():
        total = summary["objects"][cls]
        shares = ", ".join(f"{k} {v / total:.2f}" for k, v in levels.items())
        print(f"{cls:10s} n={total:4d}  cumulative: {shares}")


if __name__ == "__main__":
    main()
