"""Benchmark: train_detector's seconds per step under DDP (2 processes, 1 torch thread each) against one
process on the same cores (torch's default threads), on the committed default run's clouds.

    python benchmarks/bench_detector_ddp.py              # 1 RPN + 1 RCNN epoch each way (about 3 minutes)
    python benchmarks/bench_detector_ddp.py --epochs 2

Runs the real stage (``python -m stages.train_detector --group <group>``) in a subprocess on a copy of
params.yaml with the detector's schedules cut to ``--epochs`` and every output redirected to a temporary
folder, so nothing of the pipeline's is touched. Needs the default run's clouds and frames (``dvc repro``
or ``dvc pull`` first). Run it on idle cores: the figures are wall-clock.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

from pipeline.detector.model import load_detector

ROOT = Path(__file__).resolve().parents[1]


def _run(params: dict[str, Any], group: str, folder: Path, nproc: int) -> dict[str, Any]:
    """Train on ``params`` with ``nproc`` processes; the model file's meta (steps, seconds per phase)."""
    p = {**params, "profile": {**params["profile"], "detector": {**params["profile"]["detector"], "nproc": nproc}}}
    p["paths"] = {**params["paths"], "detector_models": str(folder / "models"),
                  "checkpoints_dir": str(folder / "ckpt"), "logs_dir": str(folder / "logs")}  # fmt: skip
    file = folder / "params.yaml"
    folder.mkdir(parents=True)
    file.write_text(yaml.safe_dump(p, sort_keys=False))
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    cmd = [sys.executable, "-m", "stages.train_detector", "--group", group, "--params", str(file)]
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    return load_detector(folder / "models" / f"{group}.pt")[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", default=str(ROOT / "params.yaml"))
    parser.add_argument("--group", default="car")
    parser.add_argument("--epochs", type=int, default=1, help="epochs of each phase")
    args = parser.parse_args()
    params = yaml.safe_load(Path(args.params).read_text())
    det = params["profile"]["detector"]
    det["rpn"]["epochs"] = det["rcnn"]["epochs"] = args.epochs
    det["threads"] = 0  # torch's default threads in one process; the DDP launcher gives each worker one
    print(f"train_detector@{args.group}, {args.epochs} epoch(s) per phase, global batch "
          f"{det['rpn']['batch_size']} / {det['rcnn']['batch_size']}, {os.cpu_count()} cores")  # fmt: skip
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for nproc in (1, 2):
            meta = _run(params, args.group, Path(tmp) / f"nproc{nproc}", nproc)
            rows[nproc] = (meta["rpn_s"] / meta["rpn_steps"], meta["rcnn_s"] / meta["rcnn_steps"])
            print(f"nproc {nproc}: RPN {meta['rpn_steps']} steps {meta['rpn_s']:.1f} s ({rows[nproc][0]:.3f} s/step), "
                  f"RCNN {meta['rcnn_steps']} steps {meta['rcnn_s']:.1f} s ({rows[nproc][1]:.3f} s/step)")  # fmt: skip
    print(f"DDP speed-up: RPN {rows[1][0] / rows[2][0]:.2f}x, RCNN {rows[1][1] / rows[2][1]:.2f}x")


if __name__ == "__main__":
    main()
