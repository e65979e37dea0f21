"""Stage ingest: a KITTI object root (synthetic or real, per ``data``) -> ``paths.frames`` (zarr).

    python -m stages.ingest            # reads params.yaml: data.root, data.splits, profile.workers/shard_mb
"""

from __future__ import annotations

from pipeline.kitti.ingest import ingest
from stages.config import DataConfig, PathsConfig, ProfileConfig, load_section, read_params, stage_parser


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    data = load_section(params, "data", DataConfig)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    summary = ingest(data.root, data.splits, paths.frames, workers=profile.workers,
                     shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
    for split, st in summary["splits"].items():
        print(f"ingest {split}: {st['frames']} frames, {st['objects']} objects, {st['points']} LiDAR points, "
              f"maps {st['map_shape'][0]}x{st['map_shape'][1]} -> {paths.frames}")


if __name__ == "__main__":
    main()
