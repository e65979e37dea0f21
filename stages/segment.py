"""Stage segment@learned: the learned test-time masks of every train and val frame, and their measurements.

    python -m stages.segment         # reads params.yaml: segment, masks.store, class_groups, profile.seg.device

Writes ``masks.store`` (``data/derived/masks_pred.zarr``: instances = connected components per predicted
class, a foreground probability map) and ``paths.metrics_dir``/segmentation.json: IoU per class and
foreground precision/recall (all objects and per class group) of the val split against the GT masks.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.jsonio import write_json
from pipeline.masks.segment import segment_store
from pipeline.masks.segnet import load_seg_model
from pipeline.progress import summary_line
from pipeline.store import FRAMES, MASKS, StoreReader
from stages.config import (
    MasksConfig,
    ParamsError,
    PathsConfig,
    ProfileConfig,
    SegmentConfig,
    load_section,
    read_class_groups,
    read_params,
    stage_parser,
)


def main(argv: list[str] | None = None) -> None:
    args = stage_parser(__doc__ or "").parse_args(argv)
    params = read_params(args.params)
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    masks = load_section(params, "masks", MasksConfig)
    cfg = load_section(params, "segment", SegmentConfig)
    if masks.name != "learned":
        raise ParamsError(f"stage segment writes the learned masks; masks={masks.name} does not use them")
    device = profile.seg.device
    model, meta = load_seg_model(paths.seg_model, device)
    mask_classes = list(StoreReader(paths.masks_gt, MASKS).attrs["classes"])  # type: ignore[arg-type]
    splits = [s for s in ("train", "val", "test") if s in StoreReader(paths.frames, FRAMES).splits]
    groups = read_class_groups(params)
    result = segment_store(model, paths.frames, masks.store, splits, cfg.min_area, mask_classes, gt_masks=paths.masks_gt,
                           eval_split="val", groups=groups, device=device,
                           shard_bytes=profile.shard_mb * 2**20)  # fmt: skip
    result.update(masks="learned", network={"classes": list(model.config.classes), "width": model.config.width,
                                            "levels": model.config.levels, "train_steps": meta.get("steps")})  # fmt: skip
    # (the training's wall-clock seconds stay in the model file's metadata, out of the committed metrics)
    write_json(Path(paths.metrics_dir) / "segmentation.json", result)
    for split, counts in result["instances"].items():  # one line per split; the full figures are in segmentation.json
        fg = result["foreground"]["foreground"] if split == result.get("split") else None
        scores = {"mIoU objects": result["miou_objects"], "fg IoU": fg["iou"], "fg precision": fg["precision"],
                  "fg recall": fg["recall"]} if fg else {}  # fmt: skip
        print(summary_line("segment", split, instances=sum(counts.values()), **scores), flush=True)


if __name__ == "__main__":
    main()
