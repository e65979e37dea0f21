"""Stage infer_stereo: disparity and confidence for every train and val frame, per class group, and
the stereo measurements on the val split.

    python -m stages.infer_stereo      # reads params.yaml: profile.stereo_groups/shard_mb, masks, stereo_eval

Writes ``paths.disparity_dir``/<group>.zarr, ``paths.metrics_dir``/stereo.json (top level: the first
group of ``profile.stereo_groups``; every group under ``groups``) and the confidence analysis
``paths.plots_dir``/stereo/confidence_<group>.csv (disparity error per confidence bin).
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

from pipeline.jsonio import to_jsonable, write_json
from pipeline.stereo.persist import load_stereo_model
from pipeline.stereo.run import evaluate_trivial_baselines, infer_store
from pipeline.store import FRAMES, StoreReader
from stages.config import (
    MasksConfig,
    PathsConfig,
    ProfileConfig,
    StereoEvalConfig,
    load_section,
    read_params,
    stage_parser,
)


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    masks = load_section(params, "masks", MasksConfig)
    ev = load_section(params, "stereo_eval", StereoEvalConfig)
    if not Path(masks.store).exists():
        raise FileNotFoundError(f"masks={masks.name}: test-time mask store {masks.store} does not exist")
    splits = [s for s in ("train", "val") if s in StoreReader(paths.frames, FRAMES).splits]
    out_dir = Path(paths.disparity_dir)
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.mkdir(parents=True)
    results: dict[str, Any] = {}
    for group in profile.stereo_groups:
        classes = list(params["class_groups"][group])
        model, _ = load_stereo_model(Path(paths.stereo_models) / f"{group}.pt", profile.stereo.device)
        evaluator = infer_store(model, classes, paths.frames, masks.store, out_dir / f"{group}.zarr", splits,
                                producer="infer_stereo", eval_split="val", depth_gt=paths.depth_gt,
                                gt_masks=paths.masks_gt, gt_kind=ev.gt, far_depth=ev.far_depth,
                                bin_width=ev.confidence_bin, device=profile.stereo.device,
                                shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
        assert evaluator is not None
        results[group] = {"classes": classes, **evaluator.result()}
        plot = Path(paths.plots_dir) / "stereo" / f"confidence_{group}.csv"
        plot.parent.mkdir(parents=True, exist_ok=True)
        rows = evaluator.confidence_bins()
        with plot.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(to_jsonable(rows))
        results[group]["confidence"]["bins"] = rows
        # what a network must beat: the median disparity, and the median disparity of each image row
        results[group]["trivial_baselines"] = evaluate_trivial_baselines(
            paths.frames, paths.depth_gt, paths.masks_gt, classes, gt_kind=ev.gt, far_depth=ev.far_depth
        )
    first = profile.stereo_groups[0]
    write_json(Path(paths.metrics_dir) / "stereo.json", {**results[first], "group": first, "groups": results})
    print(json.dumps(to_jsonable({g: {k: r[k] for k in ("epe", "d1", "absrel", "silog", "seconds_per_frame")}
                                  for g, r in results.items()}), indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
