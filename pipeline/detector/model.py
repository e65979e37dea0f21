"""PointRCNN end to end: the RPN loss, the RCNN stage on a fixed RPN, inference, model files.

Batches (:func:`collate`): ``points`` (B, N, 3 [+ 1]) float32 network input (rect frame; the 4th
channel is confidence - 0.5), ``raw`` (B, N, 4) the sampled points with the unshifted channel,
``boxes`` / ``box_class``: per-frame lists of (G, 7) float64 camera boxes and (G,) class indices.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.detector.coder import BinLayout, decode, encode
from pipeline.detector.config import DetectConfig, DetectorNetConfig, ProposalConfig, TargetConfig
from pipeline.detector.losses import bin_regression_loss, sigmoid_focal_loss
from pipeline.detector.network import RPN, RCNNNet
from pipeline.detector.proposals import nms_rotated, select_proposals
from pipeline.detector.roi import from_canonical_boxes, roi_pool, sample_rois, to_canonical_boxes, to_canonical_points
from pipeline.detector.targets import rpn_point_labels
from pipeline.train.checkpoint import load_model, read_model_meta, save_model
from pipeline.train.errors import CheckpointError

MODEL_KIND = "pointrcnn"


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "points": torch.from_numpy(np.stack([s["input"] for s in samples])),
        "raw": torch.from_numpy(np.stack([s["raw"] for s in samples])),
        "boxes": [np.asarray(s["boxes"], np.float64).reshape(-1, 7) for s in samples],
        "box_class": [np.asarray(s["box_class"], np.int64) for s in samples],
    }


def rpn_layout(cfg: DetectorNetConfig) -> BinLayout:
    return BinLayout(cfg.loc_scope, cfg.loc_bin_size, cfg.num_head_bin)


def rcnn_layout(cfg: DetectorNetConfig) -> BinLayout:
    return BinLayout(cfg.rcnn_loc_scope, cfg.rcnn_loc_bin_size, cfg.rcnn_num_head_bin, fine_heading=True)


def _mean_sizes(cfg: DetectorNetConfig) -> torch.Tensor:
    return torch.tensor(cfg.mean_sizes, dtype=torch.float32)


# ---------------------------------------------------------------------------------------------------
# RPN
# ---------------------------------------------------------------------------------------------------


def rpn_loss(rpn: nn.Module, batch: dict[str, Any], cfg: DetectorNetConfig, targets: TargetConfig,
             alpha: float = 0.25, gamma: float = 2.0) -> dict[str, torch.Tensor]:  # fmt: skip
    """Focal segmentation loss (sum over points / number of foreground points, per frame then mean)
    plus the bin-based regression loss of foreground points (mean over them)."""
    out = rpn(batch["points"])
    lay = rpn_layout(cfg)
    means = _mean_sizes(cfg).to(out["reg"].device)
    cls_losses, reg_rows, reg_targets = [], [], []
    xyz_all = batch["points"][..., :3]
    for b in range(len(batch["boxes"])):
        xyz = xyz_all[b].cpu().numpy()
        cls_t, weight, index = rpn_point_labels(xyz, batch["boxes"][b], batch["box_class"][b], len(cfg.classes),
                                                targets.gt_extra_width)  # fmt: skip
        ct = torch.from_numpy(cls_t).to(out["cls"].device)
        wt = torch.from_numpy(weight).to(out["cls"].device)[:, None].expand_as(ct)
        n_pos = max(1.0, float((index >= 0).sum()))
        cls_losses.append(sigmoid_focal_loss(out["cls"][b], ct, wt, alpha, gamma).sum() / n_pos)
        fg = np.flatnonzero(index >= 0)
        if len(fg):
            gt = torch.from_numpy(batch["boxes"][b][index[fg]]).float().to(out["reg"].device)
            gcls = torch.from_numpy(batch["box_class"][b][index[fg]]).to(out["reg"].device)
            reg_rows.append(out["reg"][b, torch.from_numpy(fg).to(out["reg"].device)])
            reg_targets.append(encode(gt, xyz_all[b, torch.from_numpy(fg)].float(), means[gcls], lay))
    cls = torch.stack(cls_losses).mean()
    if reg_rows:
        rows = torch.cat(reg_rows)
        tgt = {k: torch.cat([t[k] for t in reg_targets]) for k in reg_targets[0]}
        reg = bin_regression_loss(rows, tgt, lay)
    else:
        reg = bin_regression_loss(out["reg"][0, :0], {}, lay)
    return {"total": cls + reg["total"], "rpn_cls": cls, "rpn_loc": reg["loc"], "rpn_angle": reg["angle"],
            "rpn_size": reg["size"]}  # fmt: skip


@torch.no_grad()
def rpn_proposals(
    rpn: RPN, points: torch.Tensor, cfg: ProposalConfig
) -> tuple[dict[str, torch.Tensor], list[dict[str, torch.Tensor]]]:
    """Run the (eval-mode) RPN on (B, N, C) inputs; per frame the selected proposals: ``boxes`` (P, 7),
    ``scores`` (P,) sigmoid foreground score, ``cls`` (P,) class index."""
    out = rpn(points)
    means = _mean_sizes(rpn.cfg).to(points.device)
    props = []
    for b in range(points.shape[0]):
        prob = torch.sigmoid(out["cls"][b])
        score, cls = prob.max(dim=1)
        boxes = decode(out["reg"][b], points[b, :, :3], means[cls], rpn.layout)
        keep = torch.from_numpy(select_proposals(boxes, score, cfg)).to(points.device)
        props.append({"boxes": boxes[keep], "scores": score[keep], "cls": cls[keep]})
    return out, props


# ---------------------------------------------------------------------------------------------------
# RCNN
# ---------------------------------------------------------------------------------------------------


def point_extras(raw: torch.Tensor, seg_prob: torch.Tensor, cfg: DetectorNetConfig) -> torch.Tensor:
    """(N, 4) sampled points and (N,) RPN scores -> (N, E) RCNN extras: [confidence], seg mask, depth."""
    depth = raw[:, :3].norm(dim=1) / cfg.depth_normalizer - 0.5
    mask = (seg_prob > cfg.seg_threshold).to(raw.dtype)
    cols = ([raw[:, 3]] if cfg.use_confidence else []) + [mask, depth]
    return torch.stack(cols, dim=1)


def pool_rois(raw: torch.Tensor, extras: torch.Tensor, feats: torch.Tensor, rois: torch.Tensor,
              cfg: DetectorNetConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:  # fmt: skip
    """One frame: (N, 4) points, (N, E) extras, (N, C) RPN features -> pooled canonical RCNN inputs
    (R, S, 3 + E), RPN features (R, S, C), empty flags (R,)."""
    c_e = extras.shape[1]
    xyz, f, empty = roi_pool(raw[:, :3], torch.cat([extras, feats], dim=1), rois, cfg.roi_points,
                             cfg.pool_extra_width)  # fmt: skip
    canon = to_canonical_points(xyz, rois)
    pts = torch.cat([canon, f[..., :c_e]], dim=2)
    return pts, f[..., c_e:].contiguous(), empty


class RCNNPhase(nn.Module):
    """The second training phase: the RPN (fixed: eval mode, no gradients) feeding the RCNN."""

    def __init__(self, rpn: RPN, rcnn: RCNNNet, proposals: ProposalConfig, targets: TargetConfig) -> None:
        super().__init__()
        self.rpn = rpn.requires_grad_(False)
        self.rcnn = rcnn
        self.proposals = proposals
        self.targets = targets

    def train(self, mode: bool = True) -> RCNNPhase:
        super().train(mode)
        self.rpn.eval()
        return self

    def forward(self, batch: dict[str, Any]) -> dict[str, Any]:
        cfg = self.rpn.cfg
        out, props = rpn_proposals(self.rpn, batch["points"], self.proposals)
        rng = np.random.default_rng(int(np.random.randint(0, 2**31 - 1)))  # seeded per step by the loop
        pts_l, feats_l, empty_l, info = [], [], [], []
        for b, p in enumerate(props):
            s = sample_rois(p["boxes"].cpu().numpy().astype(np.float64), p["cls"].cpu().numpy(), batch["boxes"][b],
                            batch["box_class"][b], self.targets, rng)  # fmt: skip
            rois = torch.from_numpy(s["rois"]).float().to(batch["raw"].device)
            seg = torch.sigmoid(out["cls"][b]).max(dim=1).values
            extras = point_extras(batch["raw"][b], seg, cfg)
            pts, f, empty = pool_rois(batch["raw"][b], extras, out["features"][b], rois, cfg)
            pts_l.append(pts)
            feats_l.append(f)
            empty_l.append(empty)
            info.append({**s, "rois_t": rois})
        if sum(len(p) for p in pts_l) == 0:  # no proposal and no GT box in the whole batch
            return {"pred": None, "empty": torch.zeros(0, dtype=torch.bool, device=batch["raw"].device), "info": info}
        pred = self.rcnn(torch.cat(pts_l), torch.cat(feats_l))
        return {"pred": pred, "empty": torch.cat(empty_l), "info": info}


def rcnn_loss(phase: nn.Module, batch: dict[str, Any]) -> dict[str, torch.Tensor | float]:
    """BCE on the RoI class scores (labels 1 / 0, ignored -1 and empty RoIs) plus the bin-based
    refinement loss of RoIs with IoU above the regression threshold (canonical targets)."""
    bare = phase.module if isinstance(phase, nn.parallel.DistributedDataParallel) else phase
    assert isinstance(bare, RCNNPhase)
    res = phase(batch)
    pred, empty, info = res["pred"], res["empty"], res["info"]
    cfg = bare.rpn.cfg
    lay = rcnn_layout(cfg)
    if pred is None:  # nothing to learn from in this batch: a zero loss that keeps the graph whole
        zero = sum((p.sum() * 0 for p in bare.rcnn.parameters()), torch.zeros(()))
        return {"total": zero, "rcnn_cls": zero, "rcnn_loc": zero, "rcnn_angle": zero, "rcnn_size": zero,
                "rcnn_fg": 0.0}  # fmt: skip
    dev = pred["cls"].device  # the RoI targets are NumPy (CPU) arrays: on the network's device from here
    label = torch.from_numpy(np.concatenate([i["cls_label"] for i in info])).float().to(dev)
    gt_cls = torch.from_numpy(np.concatenate([i["gt_class"] for i in info])).long().to(dev)
    target = torch.zeros_like(pred["cls"])
    target[torch.arange(len(label), device=dev), gt_cls] = label.clamp(min=0)
    valid = ((label >= 0) & ~empty).float()
    bce = nn.functional.binary_cross_entropy_with_logits(pred["cls"], target, reduction="none").sum(dim=1)
    cls = (bce * valid).sum() / valid.sum().clamp(min=1)
    reg_mask = torch.from_numpy(np.concatenate([i["reg_mask"] for i in info])).to(dev) & ~empty
    rois = torch.cat([i["rois_t"] for i in info])
    gt = torch.from_numpy(np.concatenate([i["gt"] for i in info])).float().to(dev)
    idx = reg_mask.nonzero().squeeze(1)
    means = _mean_sizes(cfg).to(dev)
    if len(idx):
        can = to_canonical_boxes(gt[idx], rois[idx])
        tgt = encode(can, torch.zeros(len(idx), 3, device=dev), means[gt_cls[idx]], lay)
        reg = bin_regression_loss(pred["reg"][idx], tgt, lay)
    else:
        reg = bin_regression_loss(pred["reg"][:0], {}, lay)
    return {"total": cls + reg["total"], "rcnn_cls": cls, "rcnn_loc": reg["loc"], "rcnn_angle": reg["angle"],
            "rcnn_size": reg["size"], "rcnn_fg": float(reg_mask.float().mean())}  # fmt: skip


# ---------------------------------------------------------------------------------------------------
# Inference
# ---------------------------------------------------------------------------------------------------


@torch.no_grad()
def detect_batch(rpn: RPN, rcnn: RCNNNet, points: torch.Tensor, raw: torch.Tensor, cfg: DetectConfig,
                 proposals: bool = False) -> list[dict[str, np.ndarray]]:  # fmt: skip
    """Eval-mode detection of (B, N, C) inputs: per frame ``boxes`` (D, 7), ``score`` (D,) probability,
    ``cls`` (D,) class index, best first, after the score threshold and per-class rotated BEV NMS.
    With ``proposals``, also ``proposals`` (P, 7): the RPN's boxes after its NMS (the RCNN's RoIs)."""
    net = rpn.cfg
    out, props = rpn_proposals(rpn, points, cfg.proposals)
    means = _mean_sizes(net).to(points.device)
    results = []
    for b, p in enumerate(props):
        rois = p["boxes"].float()
        extra = {"proposals": rois.cpu().numpy().astype(np.float64)} if proposals else {}
        if len(rois) == 0:
            results.append({"boxes": np.zeros((0, 7)), "score": np.zeros(0), "cls": np.zeros(0, np.int64), **extra})
            continue
        seg = torch.sigmoid(out["cls"][b]).max(dim=1).values
        pts, f, empty = pool_rois(raw[b], point_extras(raw[b], seg, net), out["features"][b], rois, net)
        pred = rcnn(pts, f)
        cls = p["cls"]
        score = torch.sigmoid(pred["cls"].gather(1, cls[:, None]).squeeze(1))
        score = torch.where(empty, torch.zeros_like(score), score)
        can = decode(pred["reg"], torch.zeros(len(rois), 3, device=rois.device), means[cls], rcnn.layout)
        boxes = from_canonical_boxes(can, rois).cpu().numpy().astype(np.float64)
        s, c = score.cpu().numpy().astype(np.float64), cls.cpu().numpy()
        keep_all = []
        for k in np.unique(c):
            idx = np.flatnonzero((c == k) & (s > cfg.score_threshold))
            if len(idx):
                keep_all.append(idx[nms_rotated(boxes[idx], s[idx], cfg.final_nms)])
        keep = np.concatenate(keep_all) if keep_all else np.zeros(0, np.int64)
        keep = keep[np.argsort(-s[keep], kind="stable")]
        results.append({"boxes": boxes[keep], "score": s[keep], "cls": c[keep], **extra})
    return results


# ---------------------------------------------------------------------------------------------------
# Model files
# ---------------------------------------------------------------------------------------------------


class PointRCNN(nn.Module):
    """The two networks together (the model file's layout)."""

    def __init__(self, cfg: DetectorNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.rpn = RPN(cfg)
        self.rcnn = RCNNNet(cfg, self.rpn.backbone.out_channels)


def save_detector(path: str | Path, model: PointRCNN, extra: dict[str, Any]) -> None:
    save_model(Path(path), model, {"kind": MODEL_KIND, "config": model.cfg.as_dict(), **extra})


def load_detector(path: str | Path) -> tuple[PointRCNN, dict[str, Any]]:
    """Rebuild and load a detector model file; a file of another kind of model is a CheckpointError."""
    meta = read_model_meta(Path(path))
    if meta.get("kind") != MODEL_KIND:
        raise CheckpointError(path, f"not a PointRCNN detector model (kind {meta.get('kind')!r})")
    model = PointRCNN(DetectorNetConfig.from_dict(meta["config"]))
    load_model(Path(path), model)
    return model.eval(), meta
