"""Stage depth_gt: ``paths.frames`` -> ``paths.depth_gt`` (sparse LiDAR depth, IP-Basic dense depth,
GT disparity) and ``paths.metrics_dir``/depth_gt.json (density and point statistics).

    python -m stages.depth_gt          # reads params.yaml: depth_gt, profile.workers/shard_mb
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pipeline.depth.ground_truth import build_depth_gt
from pipeline.depth.ip_basic import FastOptions, MultiscaleOptions
from pipeline.jsonio import write_json
from stages.config import ParamsError, PathsConfig, ProfileConfig, load_section, read_params, stage_parser


@dataclass(frozen=True)
class DepthGtConfig:
    method: str
    min_depth: float
    fast: FastOptions = field(default_factory=FastOptions)
    multiscale: MultiscaleOptions = field(default_factory=MultiscaleOptions)

    def options(self) -> FastOptions | MultiscaleOptions:
        """The options of the chosen method."""
        if self.method not in ("fast", "multiscale"):
            raise ParamsError(f"depth_gt.method must be 'fast' or 'multiscale', got {self.method!r}")
        return self.fast if self.method == "fast" else self.multiscale


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    cfg = load_section(params, "depth_gt", DepthGtConfig)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    stats = build_depth_gt(paths.frames, paths.depth_gt, cfg.method, cfg.options(), cfg.min_depth,
                           workers=profile.workers, shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
    metrics = Path(paths.metrics_dir) / "depth_gt.json"
    write_json(metrics, stats)
    for split, st in stats.items():
        print(f"depth_gt {split}: {int(st['frames'])} frames, sparse density {st['sparse_density']:.3f}, "
              f"dense coverage {st['dense_coverage']:.3f} ({metrics})")


if __name__ == "__main__":
    main()
