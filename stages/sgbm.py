"""Stage sgbm: OpenCV's StereoSGBM disparity of every frame, the classical baseline's input to the clouds.

    python -m stages.sgbm   # reads params.yaml: stereo_eval.sgbm, profile.workers, profile.shard_mb

Writes ``<paths.disparity_dir>_sgbm.zarr`` (a ``disparity`` store: SGBM's disparity, filled along the
rows as ``stereo.json`` scores it, confidence 1 where SGBM matched and 0 where the fill put a value), which
``clouds.source=sgbm`` turns into pseudo-LiDAR clouds for the detector (pipeline/eval/sgbm_store.py).
"""

from __future__ import annotations

import dataclasses

from pipeline.eval.sgbm_store import sgbm_store_path, write_sgbm_store
from pipeline.eval.stereo_baselines import SgbmSettings
from pipeline.progress import summary_line
from stages.config import PathsConfig, ProfileConfig, StereoEvalConfig, load_section, read_params, stage_parser


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    ev = load_section(params, "stereo_eval", StereoEvalConfig)
    out = sgbm_store_path(paths.disparity_dir)
    counts = write_sgbm_store(paths.frames, out, SgbmSettings(**dataclasses.asdict(ev.sgbm)),
                              workers=profile.workers, shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
    print(summary_line("sgbm", str(out), **{f"{s} frames": n for s, n in counts.items()}), flush=True)


if __name__ == "__main__":
    main()
