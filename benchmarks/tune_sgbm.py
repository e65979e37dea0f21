"""Choose the StereoSGBM baseline's settings on the *train* split (never on val): a small grid, scored by
D1 then EPE over all GT-valid pixels after the row fill, on evenly spaced train frames.

    python benchmarks/tune_sgbm.py                       # reads ./params.yaml's paths and stereo_eval
    python benchmarks/tune_sgbm.py --frames 30 --top 5

Prints one JSON line per setting (best last); copy the best into ``conf/config.yaml`` ``stereo_eval.sgbm``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json

import numpy as np

from pipeline.eval.stereo import StereoEvaluator
from pipeline.eval.stereo_baselines import SgbmSettings, sgbm_disparity
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import focal_length, stereo_baseline
from pipeline.store import DEPTH_GT, FRAMES, StoreReader
from stages.config import PathsConfig, StereoEvalConfig, load_section, read_params

#: The grid searched for the committed settings (a first pass over block_size 3-9, uniqueness 5-15 and
#: p2_scale 32/64 favoured large blocks, low uniqueness and p2_scale 32; this pass refines there).
#: The largest synthetic train disparity is about 60 px at scale 0.5, hence 64 disparities.
GRID = {
    "num_disparities": [64],
    "block_size": [7, 9, 11],
    "uniqueness_ratio": [2, 5],
    "p2_scale": [24, 32],
    "speckle_window_size": [0, 100],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default=None)
    parser.add_argument("--frames", type=int, default=30, help="train frames, evenly spaced")
    parser.add_argument("--top", type=int, default=8, help="settings printed")
    args = parser.parse_args()
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    ev_cfg = load_section(params, "stereo_eval", StereoEvalConfig)
    fr = StoreReader(paths.frames, FRAMES).split("train")
    gt = StoreReader(paths.depth_gt, DEPTH_GT).split("train")
    idx = np.linspace(0, len(fr) - 1, min(args.frames, len(fr))).round().astype(int)
    frames = []
    for i in idx:
        calib = Calibration.from_array(fr.frame("calib", i))
        frames.append((fr.map("left", i), fr.map("right", i), gt.map(ev_cfg.gt, i), focal_length(calib)[0],
                       stereo_baseline(calib)))  # fmt: skip
    rows = []
    base = dataclasses.asdict(ev_cfg.sgbm)
    for values in itertools.product(*GRID.values()):
        settings = SgbmSettings(**{**base, **dict(zip(GRID, values, strict=True))})
        ev = StereoEvaluator(ev_cfg.far_depth, d1_abs_px=ev_cfg.d1_abs_px, d1_rel=ev_cfg.d1_rel)
        for left, right, depth, fu, b in frames:
            disp, _ = sgbm_disparity(left, right, settings)
            ev.add(disp, np.ones_like(disp), depth, np.zeros(depth.shape, bool), fu, b)
        r = ev.result()
        rows.append({"d1": r["d1"], "epe": r["epe"], **dict(zip(GRID, values, strict=True))})
    rows.sort(key=lambda r: (r["d1"], r["epe"]), reverse=True)
    for r in rows[-args.top :]:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
