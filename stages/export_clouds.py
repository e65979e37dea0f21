"""Stage export_clouds: every group's clouds as a KITTI object folder for OpenPCDet / mmdetection3d.

    python -m stages.export_clouds   # reads params.yaml: export_clouds.files, profile.stereo_groups

Writes ``paths.export_dir``/<group>/ (layout in pipeline/kitti/export.py): velodyne .bin files with
(x, y, z, confidence) in the Velodyne frame, ground planes, and the calib/label_2/image_2 files of
``data.root`` (hard-linked by default), ImageSets. The folder is built at a staging path beside it
and swapped in whole at the end, so a failed or killed run leaves the previous export (or none).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.kitti.export import export_clouds
from pipeline.progress import summary_line
from pipeline.store import staged_dir
from stages.config import (
    DataConfig,
    ExportCloudsConfig,
    PathsConfig,
    ProfileConfig,
    load_section,
    read_params,
    stage_parser,
)


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    data = load_section(params, "data", DataConfig)
    cfg = load_section(params, "export_clouds", ExportCloudsConfig)
    summary = {}
    # every group's folder, swapped in whole at the end: a failed or killed run leaves the previous export (or none)
    with staged_dir(paths.export_dir) as staging:
        for group in profile.stereo_groups:
            summary[group] = export_clouds(Path(paths.clouds_dir) / f"{group}.zarr", paths.frames, data.root,
                                           staging / group, files=cfg.files)  # fmt: skip
    for group, splits in summary.items():
        for split, st in splits.items():
            print(summary_line(f"export_clouds@{group}", split, frames=st["frames"], points=st["points"]), flush=True)


if __name__ == "__main__":
    main()
