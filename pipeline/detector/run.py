"""Detection over stores: the trained PointRCNN on every frame of some splits of a clouds store (or one
shard of them); the merge of the shards is :mod:`pipeline.detector.merge`.

:func:`detect_store` writes, into a folder the caller stages (:func:`pipeline.store.staged_dir`),
``detections.zarr`` (DETECTIONS schema: boxes (K, 7) camera frame h, w, l, x, y, z, ry in metres and
radians, 2D boxes (K, 4) left-image pixels, alpha, score, class, and the seconds per frame) and the
KITTI result files ``txt/<split>/<id>.txt`` (16 fields with the score; an empty file for a frame
without detections), and returns per-split *records*: frame and detection counts, the seconds per
frame, and the best 3D IoU of every GT box by the RPN's proposals and by the detections. The records
of several shards, in shard order, summarise (:func:`pipeline.detector.merge.summarize_records`) to the
numbers of one run over every frame.

Input sampling is seeded per frame (``seed``, :data:`STREAM_DETECT`, the frame's index in its split),
so detection is deterministic and does not depend on the shards. A frame whose cloud has no point in
the area scope (:class:`~pipeline.detector.data.EmptyScopeError`) gets no detections and is counted. A
detection whose projected box lies wholly outside the left image (zero width or height after clipping)
is dropped and counted: KITTI result files need a 2D box inside the image.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.detector.config import DetectConfig, DetectorConfig, PointSampling
from pipeline.detector.data import CloudSet, EmptyScopeError, check_channel, check_confidence, prepare_input
from pipeline.detector.diagnostics import RecallCounter
from pipeline.detector.model import PointRCNN, detect_batch
from pipeline.geometry.boxes import alpha_from_ry, image_boxes, inside_image
from pipeline.geometry.calibration import Calibration
from pipeline.kitti.labels import Labels, write_labels
from pipeline.store import DETECTIONS, FRAMES, StoreReader, StoreWriter
from pipeline.train.seeding import derive_seed

STREAM_DETECT = 11  # the seed stream of the detector's input sampling (pipeline.train.seeding)



def check_model(model: PointRCNN, meta: dict[str, Any], path: str | Path, classes: tuple[str, ...],
                clouds: str | Path) -> None:  # fmt: skip
    """The model (file ``path``) detects ``classes`` and, if it reads the confidence channel, gets clouds
    with the channel it was trained on."""
    cfg = model.cfg
    if list(cfg.classes) != list(classes):
        raise ValueError(f"{path}: the detector model detects {list(cfg.classes)}, params say {list(classes)}")
    check_channel(str(meta.get("channel")), cfg.use_confidence, clouds)


def _no_detections() -> dict[str, np.ndarray]:
    return {"boxes": np.zeros((0, 7)), "score": np.zeros(0), "cls": np.zeros(0, np.int64), "proposals": np.zeros((0, 7))}


def detect_points(model: PointRCNN, points: np.ndarray, cfg: DetectConfig, sampling: PointSampling,
                  rng: np.random.Generator, kind: np.ndarray | None = None) -> dict[str, np.ndarray] | None:  # fmt: skip
    """One frame's detections from its (M, 4) cloud (rect frame, metres, 4th channel; ``kind`` (M,) its
    points' foreground / ground kinds): ``boxes`` (K, 7), ``score`` (K,), ``cls`` (K,) class index,
    ``proposals`` (P, 7) the RPN's boxes; None when the cloud has no point in the area scope."""
    net = model.cfg
    try:
        raw, inp = prepare_input(points, net.num_points, net.use_confidence, rng, sampling, kind)
    except EmptyScopeError:
        return None
    return detect_batch(model.rpn, model.rcnn, torch.from_numpy(inp[None]), torch.from_numpy(raw[None]), cfg,
                        proposals=True)[0]  # fmt: skip


def detect_store(model: PointRCNN, clouds: str | Path, frames: str | Path, out_dir: str | Path,
                 classes: tuple[str, ...], det: DetectorConfig, seed: int, frame_ranges: dict[str, range],
                 attrs: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """Detect on the frames ``frame_ranges`` (per split: the frame indices) of the clouds store ``clouds``;
    write ``out_dir``/detections.zarr and ``out_dir``/txt/<split>/<id>.txt; return the records per split.

    ``out_dir`` is a folder the caller swaps into place once this returns (:func:`pipeline.store.staged_dir`).
    """
    out_dir = Path(out_dir)
    cfg = det.detect_config()
    use_confidence = model.cfg.use_confidence
    frame_store = StoreReader(frames, FRAMES)
    records: dict[str, Any] = {}
    with StoreWriter(out_dir / "detections.zarr", DETECTIONS, producer="detect",
                     attrs={"classes": list(classes), **(attrs or {})}) as w:  # fmt: skip
        for split, indices in frame_ranges.items():
            data = CloudSet(clouds, frames, split, classes, train=False)
            fsplit = frame_store.split(split)
            writer = w.split(split, [data.frame_ids[i] for i in indices])
            txt = out_dir / "txt" / split
            txt.mkdir(parents=True, exist_ok=True)
            empty, seconds, n_det, outside = 0, [], 0, 0
            recall = {"proposals": RecallCounter(), "detections": RecallCounter()}
            for j, i in enumerate(indices):
                fid = data.frame_ids[i]
                sample = data[i]
                t = time.perf_counter()
                if use_confidence:
                    check_confidence(sample["points"], fid, str(clouds))
                rng = np.random.default_rng(derive_seed(seed, STREAM_DETECT, i))
                found = detect_points(model, sample["points"], cfg, det.point_sampling(), rng, sample["kind"])
                if found is None:
                    empty += 1
                r = _no_detections() if found is None else found
                dt = time.perf_counter() - t
                proposals = r.pop("proposals")
                if data.has_labels:
                    recall["proposals"].add(sample["boxes"], proposals)
                    recall["detections"].add(sample["boxes"], r["boxes"])
                seconds.append(dt)
                n_det_frame, n_outside = _write_frame(writer, j, r, fsplit, i, classes, txt / f"{fid}.txt", dt)
                n_det += n_det_frame
                outside += n_outside
            records[split] = {"frames": len(indices), "detections": n_det, "empty_cloud_frames": empty,
                              "dropped_outside_image": outside, "has_labels": bool(data.has_labels),
                              "seconds": [float(x) for x in seconds],
                              "best_iou": {k: v.values() for k, v in recall.items()}}  # fmt: skip
    return records


def _write_frame(writer: Any, j: int, r: dict[str, np.ndarray], fsplit: Any, i: int, classes: tuple[str, ...],
                 txt: Path, dt: float) -> tuple[int, int]:  # fmt: skip
    """Write frame ``i``'s detections ``r`` (boxes inside the image only) to the store and its KITTI
    result file; returns the detections written and those dropped outside the image."""
    calib = Calibration.from_array(fsplit.frame("calib", i))
    bbox = image_boxes(r["boxes"], calib, fsplit.image_shape(i))
    seen = inside_image(bbox)
    r = {k: v[seen] for k, v in r.items()}
    bbox = bbox[seen]
    boxes = r["boxes"]
    alpha = alpha_from_ry(boxes[:, 6], boxes[:, 3], boxes[:, 5]) if len(boxes) else np.zeros(0)
    writer.write(j, boxes={"box": boxes.astype(np.float32), "bbox": bbox, "alpha": alpha.astype(np.float32),
                           "score": r["score"].astype(np.float32), "type": r["cls"].astype(np.uint8)},
                 seconds=np.float64(dt))  # fmt: skip
    labels = Labels(type=np.array([classes[int(c)] for c in r["cls"]]), truncated=np.zeros(len(bbox)),
                    occluded=np.zeros(len(bbox)), alpha=alpha, bbox=bbox, dimensions=boxes[:, 0:3],
                    location=boxes[:, 3:6], rotation_y=boxes[:, 6], score=r["score"])  # fmt: skip
    write_labels(txt, labels)
    return len(bbox), int((~seen).sum())
