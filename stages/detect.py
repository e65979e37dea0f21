"""Stage detect@<group>: the trained PointRCNN on the group's clouds of every split but train.

    python -m stages.detect --group car     # reads params.yaml: detector, profile.detector.threads, class_groups, seed

Writes ``paths.detections_dir``/<group>.zarr (DETECTIONS schema: boxes, 2D boxes, alpha, score, class, and
the seconds per frame) and KITTI result files ``paths.detections_dir``/<group>_txt/<split>/<id>.txt
(16 fields with the score; an empty file for a frame without detections), both built at temporary
paths and moved into place once complete, so a killed run leaves the previous outputs or none. Input
sampling is seeded per frame (``seed``, frame index), so detection is deterministic. A frame whose cloud has no point in the
area scope gets no detections (counted, printed, in the store's attributes). A model trained with the
confidence channel refuses clouds whose 4th channel holds something else. A detection whose projected
box lies wholly outside the left image (zero width or height after clipping) is dropped and counted: KITTI
result files need a 2D box inside the image. On labelled splits the store's ``summary`` attribute also
holds the recall of the GT boxes (3D IoU 0.5 / 0.7, all difficulties) by the RPN's proposals and by the
final detections: where the detector loses its objects (:mod:`pipeline.detector.diagnostics`).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.detector.data import CloudSet, check_confidence, prepare_input
from pipeline.detector.diagnostics import RecallCounter
from pipeline.detector.model import detect_batch, load_detector
from pipeline.geometry.boxes import alpha_from_ry, image_boxes, inside_image
from pipeline.geometry.calibration import Calibration
from pipeline.kitti.labels import Labels, write_labels
from pipeline.store import CLOUDS, DETECTIONS, FRAMES, StoreReader, StoreWriter, replace_dir
from pipeline.train.seeding import derive_seed
from stages.config import DetectorConfig, PathsConfig, ProfileConfig, load_section, read_params, stage_parser
from stages.detector_common import check_channel, clouds_path, detect_config, group_classes, set_threads

STREAM_DETECT = 11


def _rate(x: float | int | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def detect(group: str, params: dict[str, Any]) -> dict[str, Any]:
    paths = load_section(params, "paths", PathsConfig)
    profile = load_section(params, "profile", ProfileConfig)
    det = load_section(params, "detector", DetectorConfig)
    if profile.detector is not None:
        set_threads(profile.detector)
    classes = group_classes(params, group)
    seed = int(params["seed"])
    model, meta = load_detector(Path(paths.detector_models) / f"{group}.pt")
    cfg = model.cfg
    if list(cfg.classes) != list(classes):
        raise ValueError(f"detector model of group {group!r} detects {list(cfg.classes)}, params say {list(classes)}")
    source = clouds_path(paths.clouds_dir, group)
    check_channel(str(meta.get("channel")), cfg.use_confidence, source)
    dcfg = detect_config(det)
    frames = StoreReader(paths.frames, FRAMES)
    clouds = StoreReader(source, CLOUDS)
    splits = [s for s in clouds.splits if s != "train"]
    final_txt = Path(paths.detections_dir) / f"{group}_txt"
    out_txt = final_txt.with_name(f".{final_txt.name}.tmp")  # built here, moved into place once complete
    shutil.rmtree(out_txt, ignore_errors=True)
    summary: dict[str, Any] = {}
    store_path = Path(paths.detections_dir) / f"{group}.zarr"
    with StoreWriter(store_path, DETECTIONS, producer="detect", attrs={"classes": list(classes), "group": group}) as w:
        for split in splits:
            data = CloudSet(source, paths.frames, split, classes, train=False)
            fsplit = frames.split(split)
            writer = w.split(split, data.frame_ids)
            (out_txt / split).mkdir(parents=True, exist_ok=True)
            empty, seconds, n_det, outside = 0, [], 0, 0
            recall = {"proposals": RecallCounter(), "detections": RecallCounter()}
            for i, fid in enumerate(data.frame_ids):
                sample = data[i]
                pts = sample["points"]
                t = time.perf_counter()
                if cfg.use_confidence:
                    check_confidence(pts, fid, str(source))
                rng = np.random.default_rng(derive_seed(seed, STREAM_DETECT, i))
                try:
                    raw, inp = prepare_input(pts, cfg.num_points, cfg.use_confidence, rng, det.far_depth)
                    r = detect_batch(model.rpn, model.rcnn, torch.from_numpy(inp[None]), torch.from_numpy(raw[None]),
                                     dcfg, proposals=True)[0]  # fmt: skip
                except ValueError as err:
                    if "no point inside" not in str(err):
                        raise
                    empty += 1
                    r = {"boxes": np.zeros((0, 7)), "score": np.zeros(0), "cls": np.zeros(0, np.int64),
                         "proposals": np.zeros((0, 7))}  # fmt: skip
                dt = time.perf_counter() - t
                proposals = r.pop("proposals")
                if data.has_labels:
                    recall["proposals"].add(sample["boxes"], proposals)
                    recall["detections"].add(sample["boxes"], r["boxes"])
                seconds.append(dt)
                calib = Calibration.from_array(fsplit.frame("calib", i))
                bbox = image_boxes(r["boxes"], calib, fsplit.image_shape(i))
                seen = inside_image(bbox)
                outside += int((~seen).sum())
                r = {k: v[seen] for k, v in r.items()}
                bbox = bbox[seen]
                alpha = alpha_from_ry(r["boxes"][:, 6], r["boxes"][:, 3], r["boxes"][:, 5]) if len(r["boxes"]) else \
                    np.zeros(0)  # fmt: skip
                writer.write(i, boxes={"box": r["boxes"].astype(np.float32), "bbox": bbox,
                                       "alpha": alpha.astype(np.float32), "score": r["score"].astype(np.float32),
                                       "type": r["cls"].astype(np.uint8)},
                             seconds=np.float64(dt))  # fmt: skip
                labels = Labels(type=np.array([classes[int(c)] for c in r["cls"]]), truncated=np.zeros(len(bbox)),
                                occluded=np.zeros(len(bbox)), alpha=alpha, bbox=bbox,
                                dimensions=r["boxes"][:, 0:3], location=r["boxes"][:, 3:6],
                                rotation_y=r["boxes"][:, 6], score=r["score"])  # fmt: skip
                write_labels(out_txt / split / f"{fid}.txt", labels)
                n_det += len(bbox)
            summary[split] = {"frames": len(data), "detections": n_det, "empty_cloud_frames": empty,
                              "dropped_outside_image": outside,
                              **({"recall": {k: v.result() for k, v in recall.items()}} if data.has_labels else {}),
                              "seconds_per_frame": float(np.mean(seconds)) if seconds else 0.0}  # fmt: skip
            print(f"detect@{group} {split}: {len(data)} frames, {n_det} detections, {empty} frames without points "
                  f"in scope, {outside} detections outside the image dropped, "
                  f"{summary[split]['seconds_per_frame']:.3f} s per frame")  # fmt: skip
            if data.has_labels:
                rp, rd = (summary[split]["recall"][k] for k in ("proposals", "detections"))
                print(f"detect@{group} {split}: recall of {rp['gt']} GT boxes at 3D IoU 0.5 / 0.7 by the RPN's "
                      f"{dcfg.proposals.post_nms} proposals {_rate(rp['recall_0.5'])} / {_rate(rp['recall_0.7'])}, "
                      f"by the detections {_rate(rd['recall_0.5'])} / {_rate(rd['recall_0.7'])}")  # fmt: skip
        w.attrs["summary"] = summary
    replace_dir(out_txt, final_txt)
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = stage_parser(__doc__ or "")
    parser.add_argument("--group", required=True, help="class group (a key of params class_groups)")
    args = parser.parse_args(argv)
    detect(args.group, read_params(args.params))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
