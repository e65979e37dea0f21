"""Benchmark: the cost of fan-out, merging shard stores into one (pipeline/shards.py), on one CPU core.

Run: ``python benchmarks/bench_shards.py [--frames 280] [--shards 4] [--height 187 --width 621]``

Writes a DISPARITY store of ``--frames`` frames (float32 disparity and confidence maps of the given
size, the default the synthetic world's half resolution, plus the seconds record) as ``--shards``
contiguous shard stores, then times :func:`merge_stores` of them into one store: the extra work a
fanned-out stage's merge does beyond the per-frame stages (read every frame back, write it again). Prints
wall seconds, frames per second and MB per second of map data, and the merged store's file count.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.shards import merge_stores, shard_range
from pipeline.store import DISPARITY, StoreWriter, count_files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=280)
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--height", type=int, default=187)
    ap.add_argument("--width", type=int, default=621)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    ids = [f"{i:06d}" for i in range(args.frames)]
    shape = (args.height, args.width)
    with tempfile.TemporaryDirectory() as tmp:
        parts = []
        for k in range(args.shards):
            r = shard_range(args.frames, k, args.shards)
            part = Path(tmp) / f"shard{k}" / "car.zarr"
            with StoreWriter(part, DISPARITY, producer="bench") as store:
                w = store.split("val", ids[r.start : r.stop], map_shape=shape)
                for j in range(len(r)):
                    w.write(j, disparity=rng.uniform(0, 60, shape).astype(np.float32),
                            confidence=rng.uniform(0, 1, shape).astype(np.float32), seconds=np.float64(0.1))  # fmt: skip
            parts.append(part)
        out = Path(tmp) / "merged" / "car.zarr"
        start = time.perf_counter()
        cpu = time.thread_time()
        merge_stores(parts, out, DISPARITY, producer="bench", expected={"val": ids})
        wall, cpu = time.perf_counter() - start, time.thread_time() - cpu
        mb = args.frames * 2 * args.height * args.width * 4 / 2**20
        print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; one thread")
        print(f"merge of {args.shards} shard stores, {args.frames} frames of {args.height}x{args.width} "
              f"(2 float32 maps, {mb:.0f} MB): {wall:.2f} s wall, {cpu:.2f} s CPU; "
              f"{args.frames / wall:.0f} frames/s, {mb / wall:.0f} MB/s; merged store: {count_files(out)} files")  # fmt: skip


if __name__ == "__main__":
    main()
