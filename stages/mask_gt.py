"""Stage mask_gt: ``paths.frames`` + ``paths.depth_gt`` -> ``paths.masks_gt`` (instance masks projected
from the 3D labels) and ``paths.metrics_dir``/masks_gt.json (2D-box coverage per class and distance).

    python -m stages.mask_gt           # reads params.yaml: mask_gt, profile.workers/shard_mb
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.jsonio import to_jsonable, write_json
from pipeline.masks.gt import build_masks_gt
from stages.config import MaskGtConfig, PathsConfig, ProfileConfig, load_section, read_params, stage_parser


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    cfg = load_section(params, "mask_gt", MaskGtConfig)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    coverage = build_masks_gt(paths.frames, paths.depth_gt, paths.masks_gt, lift=cfg.lift,
                              workers=profile.workers, shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
    write_json(Path(paths.metrics_dir) / "masks_gt.json", {"coverage": coverage})
    print(json.dumps(to_jsonable(coverage), indent=2))


if __name__ == "__main__":
    main()
