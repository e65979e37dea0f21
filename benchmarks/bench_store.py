"""How many files a KITTI-sized frames store has, and how fast it streams.

    python benchmarks/bench_store.py [--frames 7481] [--shard-mb 256]

Writes a frames store of KITTI's size (1242 x 375 stereo pairs, 120,000 LiDAR points per frame) with
constant content (so compression is instant and the run measures the store mechanics, not zstd on
noise), then prints the file count, the write rate and the peak memory of the writer.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.store import FRAMES, StoreReader, StoreWriter, count_files


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=7481)
    parser.add_argument("--shard-mb", type=int, default=256)
    args = parser.parse_args()
    h, w, n_points = 375, 1242, 120_000
    left = np.full((h, w, 3), 7, np.uint8)
    lidar = np.ones((n_points, 4), np.float32)
    calib = np.ones(81)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "frames.zarr"
        start = time.perf_counter()
        with StoreWriter(path, FRAMES, producer="bench", shard_bytes=args.shard_mb * 2**20) as store:
            split = store.split("train", [f"{i:06d}" for i in range(args.frames)], map_shape=(h, w))
            for i in range(args.frames):
                split.write(i, left=left, right=left, calib=calib, lidar=lidar)
        elapsed = time.perf_counter() - start
        files = count_files(path)
        reader = StoreReader(path, FRAMES).split("train")
        t0 = time.perf_counter()
        for i in range(0, args.frames, max(args.frames // 50, 1)):
            reader.map("left", i)
        read_ms = (time.perf_counter() - t0) / len(range(0, args.frames, max(args.frames // 50, 1))) * 1e3
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"frames: {args.frames}  shard: {args.shard_mb} MiB")
    print(f"files in store: {files}")
    print(f"write: {args.frames / elapsed:.1f} frames/s ({elapsed:.1f} s)")
    print(f"random read of one left image: {read_ms:.1f} ms")
    print(f"peak RSS: {peak_mb:.0f} MiB")


if __name__ == "__main__":
    main()
