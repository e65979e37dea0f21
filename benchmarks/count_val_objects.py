"""Count the moderate objects per class that the synthetic val split holds, for the default data and for a
study's data (``conf/study/<name>.yaml``'s ``data.synth`` over ``params.yaml``'s): does the split hold enough
of a class for its AP to mean something (Table III: at least 400 moderate pedestrians, 250 cyclists)?

Run: ``python benchmarks/count_val_objects.py [--study ped_cyc] [--frames N]``

Renders the val frames (scene indices ``n_train ..``, as stage ``synthesize`` does, no I/O) and counts the
labels of KITTI moderate difficulty or easier (:func:`pipeline.synth.labels.difficulty` at the data's scale:
what the evaluation counts as valid moderate GT). With ``--frames`` below ``n_val`` the counts are scaled up
to the whole split (an estimate). About 0.25 s per frame on one core.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pipeline.synth.config import SynthConfig
from pipeline.synth.frame import render_frame
from pipeline.synth.labels import difficulty

ROOT = Path(__file__).resolve().parents[1]
CLASSES = ("Car", "Pedestrian", "Cyclist")


def count(config: SynthConfig, frames: int) -> dict[str, int]:
    """Moderate (or easier) labels per class over the first ``frames`` val frames."""
    out = dict.fromkeys(CLASSES, 0)
    for index in range(config.n_train, config.n_train + frames):
        frame = render_frame(config, index)
        level = difficulty(frame.labels, config.scale)
        for cls in CLASSES:
            out[cls] += int(np.sum((frame.labels.type == cls) & (level >= 0) & (level <= 1)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", default="ped_cyc", help="conf/study/<name>.yaml (its data.synth keys)")
    parser.add_argument("--frames", type=int, default=None, help="val frames to render (default: all)")
    args = parser.parse_args()
    base: dict[str, Any] = yaml.safe_load((ROOT / "params.yaml").read_text())["data"]["synth"]
    study = yaml.safe_load((ROOT / "conf" / "study" / f"{args.study}.yaml").read_text()) or {}
    overrides = (study.get("data") or {}).get("synth") or {}
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    for name, synth in (("default", base), (f"study={args.study}", {**base, **overrides})):
        config = SynthConfig(**synth)
        frames = min(args.frames or config.n_val, config.n_val)
        start = time.perf_counter()
        counts = count(config, frames)
        scaled = {c: round(n * config.n_val / frames) for c, n in counts.items()}
        print(f"{name}: {frames} of {config.n_val} val frames, moderate GT {scaled}"
              f"{'' if frames == config.n_val else ' (scaled from ' + str(counts) + ')'}, "
              f"{time.perf_counter() - start:.0f} s")  # fmt: skip


if __name__ == "__main__":
    main()
