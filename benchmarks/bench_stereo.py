"""Stereo network speed and memory on this CPU: forward seconds per frame at KITTI size.

    python benchmarks/bench_stereo.py                  # widths 0.25 and 1.0, split and single
    python benchmarks/bench_stereo.py --repeats 5 --threads 2 --train

A 1242 x 375 frame is padded to 1280 x 384 (multiples of 64), as inference does. Each configuration
runs in its own process so the peak resident memory (``ru_maxrss``) is its own. ``--train`` adds a
forward + backward step (batch 2, 256 x 512 crops, loss without the point-cloud term) for the small
width, the cost of one cpu_small training step. Prints one line per configuration.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import torch

from pipeline.stereo.images import normalize_images, pad_to_multiple
from pipeline.stereo.losses import stereo_loss
from pipeline.stereo.model import HD3Stereo, StereoNetConfig

FRAME_HW = (375, 1242)


def _run_one(width: float, split: bool, repeats: int, threads: int, train: bool) -> dict[str, float]:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = HD3Stereo(StereoNetConfig(width=width, split=split))
    params = sum(p.numel() for p in model.parameters())
    if train:
        b, (h, w) = 2, (256, 512)
        left, right = torch.rand(b, 3, h, w), torch.rand(b, 3, h, w)
        fg = (torch.rand(b, 1, h, w) > 0.7).float()
        gt = torch.full((b, 1, h, w), 20.0)
        model.train()
    else:
        b = 1
        raw = torch.rand(2, 3, *FRAME_HW)
        padded, _ = pad_to_multiple(normalize_images(raw), 64)
        left, right = padded[:1], padded[1:]
        fg = torch.zeros(1, 1, *padded.shape[-2:])
        fg[..., 150:300, 400:700] = 1.0
        model.eval()
    times = []
    for i in range(repeats + 1):  # the first run warms up the convolution kernels
        t0 = time.perf_counter()
        if train:
            out = model(left, right, fg)
            stereo_loss(out, gt, fg, lambda_fg=0.5, alpha=0.0)["total"].backward()
            model.zero_grad(set_to_none=True)
        else:
            with torch.no_grad():
                model(left, right, fg)
        if i > 0:
            times.append((time.perf_counter() - t0) / b)
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return {"width": width, "split": split, "train": train, "params": params, "threads": threads,
            "seconds_per_frame": min(times), "seconds_per_frame_mean": sum(times) / len(times),
            "peak_rss_mib": rss_kib / 1024}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--widths", type=float, nargs="+", default=[0.25, 1.0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--train", action="store_true", help="also time a training step at the first width")
    ap.add_argument("--one", type=str, default=None, help=argparse.SUPPRESS)  # child process mode
    args = ap.parse_args()
    if args.one is not None:
        spec = json.loads(args.one)
        print(json.dumps(_run_one(spec["width"], spec["split"], args.repeats, args.threads, spec["train"])))
        return
    specs = [{"width": w, "split": s, "train": False} for w in args.widths for s in (False, True)]
    if args.train:
        specs.append({"width": args.widths[0], "split": True, "train": True})
    print(f"CPU: {os.cpu_count()} cores, torch {torch.__version__}, threads {args.threads}, "
          f"load average {os.getloadavg()[0]:.2f}")
    for spec in specs:
        res = subprocess.run([sys.executable, __file__, "--one", json.dumps(spec), "--repeats",
                              str(args.repeats), "--threads", str(args.threads)],
                             capture_output=True, text=True, check=True)
        r = json.loads(res.stdout.strip().splitlines()[-1])
        kind = "train step (2 x 256x512)" if r["train"] else "forward 1242x375 -> 1280x384"
        print(f"width {r['width']:<5} {'split ' if r['split'] else 'single'}  {kind:<30} "
              f"{r['seconds_per_frame']:7.3f} s/frame (mean {r['seconds_per_frame_mean']:.3f})  "
              f"peak RSS {r['peak_rss_mib']:7.0f} MiB  params {r['params']:,}")


if __name__ == "__main__":
    main()
