"""What the detector stages share: the params -> library configs, the training-set wrapper, the clouds'
channel check."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.detector.config import AugmentConfig, DetectConfig, DetectorNetConfig, ProposalConfig, TargetConfig
from pipeline.detector.data import DetectorInputError, GTDatabase, global_augment, gt_sample, prepare_input
from pipeline.store import CLOUDS, StoreReader
from stages.config import DetectorConfig, DetectorProposalConfig, DetectorTrainConfig, ParamsError


def clouds_path(clouds_dir: str, group: str) -> Path:
    return Path(clouds_dir) / f"{group}.zarr"


def channel_kind(path: str | Path) -> str:
    """What the clouds' 4th channel holds: ``confidence`` (stereo clouds) or ``lidar:<channel>``."""
    attrs = StoreReader(path, CLOUDS).attrs
    source = attrs.get("source", "stereo")
    return "confidence" if source == "stereo" else f"{source}:{attrs.get('lidar_channel')}"


def check_channel(model_kind: str, use_confidence: bool, path: str | Path) -> None:
    """A model that reads the confidence channel must get clouds with the channel it was trained on."""
    kind = channel_kind(path)
    if use_confidence and kind != model_kind:
        raise DetectorInputError(
            f"{path}: the detector was trained with the 4th point channel as {model_kind!r} "
            f"(detector.use_confidence=true) but these clouds carry {kind!r}; retrain the detector on these "
            "clouds or use a model with detector.use_confidence=false"
        )


def group_classes(params: dict[str, Any], group: str) -> tuple[str, ...]:
    if group not in params["class_groups"]:
        raise ParamsError(f"class group {group!r} is not in params class_groups {sorted(params['class_groups'])}")
    return tuple(params["class_groups"][group])


def net_config(det: DetectorConfig, prof: DetectorTrainConfig, classes: tuple[str, ...]) -> DetectorNetConfig:
    return DetectorNetConfig(
        classes=classes, use_confidence=det.use_confidence, num_points=prof.num_points, width=prof.width,
        sa_npoints=tuple(prof.sa_npoints), sa_radii=tuple(tuple(r) for r in det.sa_radii),  # type: ignore[arg-type]
        sa_nsamples=tuple(prof.sa_nsamples),  # type: ignore[arg-type]
        loc_scope=det.loc_scope, loc_bin_size=det.loc_bin_size, num_head_bin=det.num_head_bin,
        roi_points=prof.roi_points, pool_extra_width=det.pool_extra_width,
        rcnn_npoints=tuple(prof.rcnn_npoints), rcnn_radii=tuple(det.rcnn_radii),  # type: ignore[arg-type]
        rcnn_nsample=prof.rcnn_nsample, rcnn_loc_scope=det.rcnn_loc_scope, rcnn_loc_bin_size=det.rcnn_loc_bin_size,
        rcnn_num_head_bin=det.rcnn_num_head_bin, depth_normalizer=det.depth_normalizer,
        seg_threshold=det.seg_threshold,
    )  # fmt: skip


def proposal_config(p: DetectorProposalConfig) -> ProposalConfig:
    return ProposalConfig(p.pre_nms, p.post_nms, p.nms_threshold, p.split_depth, p.max_depth, p.near_fraction)


def target_config(det: DetectorConfig, prof: DetectorTrainConfig) -> TargetConfig:
    t = det.targets
    return TargetConfig(t.gt_extra_width, prof.rois_per_frame, t.fg_ratio, t.reg_fg_thresh, t.cls_fg_thresh,
                        t.cls_bg_thresh, t.cls_bg_thresh_lo, t.hard_bg_ratio, t.roi_jitter)  # fmt: skip


def augment_config(det: DetectorConfig, prof: DetectorTrainConfig) -> AugmentConfig:
    a = det.augment
    return AugmentConfig(a.rotation, tuple(a.scale), a.flip, a.gt_sampling, tuple(prof.gt_sample_range),  # type: ignore[arg-type]
                         a.gt_sample_min_points, a.gt_sample_tries, a.hard_fraction, a.hard_max_points)  # fmt: skip


def detect_config(det: DetectorConfig) -> DetectConfig:
    return DetectConfig(proposal_config(det.test_proposals), det.score_threshold, det.final_nms)


def set_threads(prof: DetectorTrainConfig) -> None:
    if prof.threads > 0:
        torch.set_num_threads(prof.threads)


class TrainingAugment:
    """The ``augment`` hook of the training loop: GT sampling, global augmentation, input sampling."""

    def __init__(self, net: DetectorNetConfig, aug: AugmentConfig, db: GTDatabase | None, far_depth: float) -> None:
        self.net, self.aug, self.db, self.far_depth = net, aug, db, far_depth

    def __call__(self, sample: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        s = sample
        if self.db is not None and self.aug.gt_sampling:
            s = gt_sample(s, self.db, self.aug, rng)
        s = global_augment(s, self.aug, rng)
        raw, inp = prepare_input(s["points"], self.net.num_points, self.net.use_confidence, rng, self.far_depth)
        return {"input": inp, "raw": raw, "boxes": s["boxes"], "box_class": s["box_class"]}
