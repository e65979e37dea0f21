"""Stage mask_gt: ``paths.frames`` + ``paths.depth_gt`` -> ``paths.masks_gt`` (instance masks projected
from the 3D labels) and ``paths.metrics_dir``/masks_gt.json (2D-box coverage per class and distance).

    python -m stages.mask_gt           # reads params.yaml: mask_gt, profile.workers/shard_mb
"""

from __future__ import annotations

from pathlib import Path

from pipeline.jsonio import write_json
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
    metrics = Path(paths.metrics_dir) / "masks_gt.json"
    write_json(metrics, {"coverage": coverage})
    print(summary(coverage, metrics))


def summary(coverage: dict[str, dict[str, dict[str, dict[str, float]]]], metrics: Path) -> str:
    """One line per split: objects and mean 2D-box coverage per class (all distances pooled)."""
    lines = []
    for split, classes in coverage.items():
        parts = []
        for cls, bands in sorted(classes.items()):
            n = sum(int(b["objects"]) for b in bands.values())
            if n:
                mean = sum(b["mean_coverage"] * b["objects"] for b in bands.values()) / n
                parts.append(f"{cls} {n} ({mean:.2f})")
        lines.append(f"mask_gt {split}: objects (mean box coverage): {', '.join(parts) or 'none'}")
    lines.append(f"per class and distance: {metrics}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
