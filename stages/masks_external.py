"""Stage masks_external@external: test-time masks from external label maps (PNG, Cityscapes train ids).

    python -m stages.masks_external  # reads params.yaml: masks (external_dir, rider_dilation, min_area, class_map)

Reads ``masks.external_dir``/<frame id>.png for every train and val frame, applies the paper's cyclist
rule (pipeline/masks/external.py) and writes ``masks.store`` (``data/derived/masks_external.zarr``) with
a ``road`` map for the ground-plane fit. Classes are those of the GT masks (pipeline.kitti.labels.CLASSES).
"""

from __future__ import annotations

from pipeline.kitti.labels import CLASSES
from pipeline.masks.external import ExternalMaskOptions, build_external_masks
from pipeline.progress import summary_line
from pipeline.store import FRAMES, StoreReader
from stages.config import MasksConfig, ParamsError, PathsConfig, ProfileConfig, load_section, read_params, stage_parser


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    masks = load_section(params, "masks", MasksConfig)
    if masks.name != "external" or not masks.external_dir:
        raise ParamsError(f"stage masks_external needs masks=external with masks.external_dir (masks={masks.name})")
    options = ExternalMaskOptions(dilation=masks.rider_dilation, min_area=masks.min_area, class_map=dict(masks.class_map))
    splits = [s for s in ("train", "val") if s in StoreReader(paths.frames, FRAMES).splits]
    summary = build_external_masks(masks.external_dir, paths.frames, masks.store, list(CLASSES), options, splits,
                                   workers=profile.workers, shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
    for split, counts in summary["instances"].items():
        print(summary_line("masks_external", split, **{f"{c} instances": n for c, n in counts.items()}), flush=True)


if __name__ == "__main__":
    main()
