"""PointRCNN losses: sigmoid focal loss (RPN segmentation) and the bin-based box regression loss."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from pipeline.detector.coder import BinLayout


def sigmoid_focal_loss(logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor,
                       alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:  # fmt: skip
    """Per-element focal loss ``-a_t (1 - p_t)^gamma log p_t`` (unreduced) times ``weight``.

    ``logits``, ``target`` (0/1), ``weight`` (0 = ignored) of one shape. ``a_t`` is ``alpha`` for
    positives and ``1 - alpha`` for negatives.
    """
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    a_t = alpha * target + (1 - alpha) * (1 - target)
    return a_t * (1 - p_t) ** gamma * ce * weight


def bin_regression_loss(reg: torch.Tensor, targets: dict[str, torch.Tensor], lay: BinLayout,
                        size_weight: float = 3.0) -> dict[str, torch.Tensor]:  # fmt: skip
    """Means over the P rows of ``reg`` (P, lay.size): bin cross-entropy + smooth-L1 on the target bin's residual.

    Returns ``loc`` (x/z bins and residuals + y), ``angle`` (heading bin + residual), ``size`` and
    ``total = loc + angle + size_weight * size`` (PointRCNN's weighting). P = 0 gives zeros
    (connected to ``reg`` so the graph stays whole).
    """
    if reg.shape[0] == 0:
        zero = reg.sum() * 0
        return {"loc": zero, "angle": zero, "size": zero, "total": zero}
    sl = lay.slices()

    def bin_res(name: str) -> torch.Tensor:
        b = targets[f"{name}_bin"]
        ce = F.cross_entropy(reg[:, sl[f"{name}_bin"]], b)
        res = torch.gather(reg[:, sl[f"{name}_res"]], 1, b[:, None]).squeeze(1)
        return ce + F.smooth_l1_loss(res, targets[f"{name}_res"])

    loc = bin_res("x") + bin_res("z") + F.smooth_l1_loss(reg[:, sl["y"]].squeeze(1), targets["y"])
    angle = bin_res("ry")
    size = F.smooth_l1_loss(reg[:, sl["size"]], targets["size"])
    return {"loc": loc, "angle": angle, "size": size, "total": loc + angle + size_weight * size}
