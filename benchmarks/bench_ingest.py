"""Ingest throughput (frames/s) and store file counts on a synthetic KITTI-format dataset.

    python benchmarks/bench_ingest.py [--root data/raw/synthetic] [--frames 60] [--scale 1.0]

Without an existing root it first synthesizes ``--frames`` frames at ``--scale`` into a temporary
directory (1.0 = KITTI size, so the figure compares with real KITTI ingestion).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from pipeline.kitti.ingest import ingest
from pipeline.store import count_files
from pipeline.synth.config import SynthConfig
from pipeline.synth.writer import synthesize


def _du(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 2**20


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--root", default=None)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--scale", type=float, default=1.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.root) if args.root else Path(tmp) / "kitti"
        if not args.root:
            cfg = SynthConfig(n_train=args.frames, n_val=0, scale=args.scale)
            t0 = time.perf_counter()
            synthesize(root, cfg, workers=2)
            print(f"synthesized {args.frames} frames at scale {args.scale} in {time.perf_counter() - t0:.1f} s")
        print(f"KITTI root: {_du(root):.0f} MiB")
        splits = [s for s in ("train", "val") if (root / "ImageSets" / f"{s}.txt").is_file()
                  and (root / "ImageSets" / f"{s}.txt").read_text().split()]  # fmt: skip
        for workers in (1, 2):
            out = Path(tmp) / f"frames_{workers}.zarr"
            summary = ingest(root, splits, out, workers=workers, progress=False)
            n = sum(s["frames"] for s in summary["splits"].values())
            print(f"ingest, {workers} worker(s): {summary['frames_per_second']:.1f} frames/s ({n} frames, "
                  f"{summary['seconds']:.1f} s); store: {count_files(out)} files, {_du(out):.0f} MiB")


if __name__ == "__main__":
    main()
