"""Diagnostic: how much of a disparity map's error is one offset per object -- the error that moves a whole
car along its ray, which the depth-error budget (``clouds.depth_noise=object``) shows the detector cannot
absorb -- and how much is spread inside the object?

Run: ``python benchmarks/diag_object_bias.py [--split val] [--min-pixels 20] [--min-confidence T]
[--instance-fit plane]``

For every GT instance of the car group in the GT masks (``paths.masks_gt``, left view) with at least
``--min-pixels`` pixels of projected LiDAR ground truth (``depth_gt.sparse``) and a positive predicted
disparity, the object's bias is the median of (predicted - GT) disparity over those pixels (px); its spread
the median absolute deviation around that bias. Printed per disparity source (the network's
``<paths.disparity_dir>/car.zarr``, SGBM's ``<paths.disparity_dir>_sgbm.zarr``) and per distance band of the
object's median GT depth: objects, mean |bias| (the x value the budget's object-noise points sit at:
sigma * sqrt(2/pi)), median |bias|, the pixel EPE over the same pixels and the mean within-object spread.
With ``--min-confidence`` / ``--instance-fit`` each map is first refined as the clouds stage's options
``clouds.min_confidence`` / ``clouds.instance_fit`` refine it (:func:`pipeline.clouds.build.refine_disparity`,
on the test-time masks ``masks.store``), so the options' effect on the error is read before any detector
is trained. Reads the workspace's stores (after a ``dvc repro``); writes nothing.
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path

import numpy as np
import yaml

from pipeline.classes import foreground_classes
from pipeline.clouds.build import CloudsConfig, instance_lookup, refine_disparity
from pipeline.geometry.calibration import Calibration
from pipeline.geometry.frames import depth_to_disparity, focal_length, stereo_baseline
from pipeline.store import DEPTH_GT, DISPARITY, FRAMES, MASKS, StoreReader

ROOT = Path(__file__).resolve().parents[1]
BANDS = ((0.0, 20.0), (20.0, 40.0), (40.0, np.inf))  # m, the object's median GT depth


def object_errors(disparity: str, frames: str, depth_gt: str, masks_gt: str, classes: list[str], split: str,
                  min_pixels: int, refine: CloudsConfig | None = None, masks: str | None = None) -> np.ndarray:  # fmt: skip
    """(N, 4) float64 per object: median GT depth (m), bias (px), pixel EPE (px), spread (px); ``refine``:
    the clouds options applied first with the test-time ``masks`` store."""
    fr = StoreReader(frames, FRAMES).split(split)
    ds = StoreReader(disparity, DISPARITY).split(split)
    gt = StoreReader(depth_gt, DEPTH_GT).split(split)
    mk_store = StoreReader(masks_gt, MASKS)
    names = [str(c) for c in mk_store.attrs["classes"]]  # type: ignore[union-attr]
    wanted = {names.index(c) for c in classes if c in names}
    mk = mk_store.split(split)
    test_store = StoreReader(masks, MASKS) if refine is not None and masks is not None else None
    test_masks = test_store.split(split) if test_store is not None else None
    test_classes = [str(c) for c in test_store.attrs["classes"]] if test_store is not None else []  # type: ignore[union-attr]
    rows = []
    for i in range(len(fr)):
        calib = Calibration.from_array(fr.frame("calib", i))
        depth = gt.map("sparse", i).astype(np.float64)
        gt_disp = depth_to_disparity(depth, focal_length(calib)[0], stereo_baseline(calib))
        pred = ds.map("disparity", i).astype(np.float64)
        if refine is not None and test_masks is not None:
            inst = test_masks.map("instance", i)
            lookup = instance_lookup(
                test_masks.ragged("instances", i, "type"), test_classes, foreground_classes(classes)
            )
            pred = refine_disparity(pred, ds.map("confidence", i), inst, lookup, refine).astype(np.float64)
        instance = mk.map("instance", i)
        for k, t in enumerate(mk.ragged("instances", i, "type"), start=1):
            if int(t) not in wanted:
                continue
            sel = (instance == k) & (depth > 0) & (pred > 0)
            if int(sel.sum()) < min_pixels:
                continue
            err = pred[sel] - gt_disp[sel]
            bias = float(np.median(err))
            rows.append((float(np.median(depth[sel])), bias, float(np.mean(np.abs(err))),
                         float(np.median(np.abs(err - bias)))))  # fmt: skip
    return np.array(rows, np.float64).reshape(-1, 4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--split", default="val")
    parser.add_argument("--min-pixels", type=int, default=20)
    parser.add_argument("--min-confidence", type=float, default=0.0)
    parser.add_argument("--instance-fit", default="none")
    args = parser.parse_args()
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    clouds = {**params["clouds"], "min_confidence": args.min_confidence, "instance_fit": args.instance_fit}
    refine = CloudsConfig(**clouds)
    print(f"refinement: {refine.refinement() or 'none'}")
    paths, classes = params["paths"], params["class_groups"]["car"]
    sources = {"network": f"{paths['disparity_dir']}/car.zarr", "SGBM": f"{paths['disparity_dir']}_sgbm.zarr"}
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}; "
          f"split {args.split}, classes {classes}, objects with >= {args.min_pixels} GT pixels")  # fmt: skip
    print("source   band     objects  mean|bias|  median|bias|  pixel EPE  spread (px)")
    for name, store in sources.items():
        rows = object_errors(store, paths["frames"], paths["depth_gt"], paths["masks_gt"], classes, args.split,
                             args.min_pixels, refine if refine.refines() else None, params["masks"]["store"])  # fmt: skip
        for lo, hi in ((0.0, np.inf), *BANDS):
            r = rows[(rows[:, 0] >= lo) & (rows[:, 0] < hi)]
            band = "all" if hi == np.inf and lo == 0 else f"{lo:g}-{hi:g}m" if hi < np.inf else f"{lo:g}m+"
            if len(r):
                print(f"{name:8} {band:8} {len(r):7d}  {np.mean(np.abs(r[:, 1])):10.2f}  {np.median(np.abs(r[:, 1])):12.2f}"
                      f"  {np.mean(r[:, 2]):9.2f}  {np.mean(r[:, 3]):10.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
