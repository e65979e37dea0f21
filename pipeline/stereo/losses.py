"""GT match densities per level and the CG-Stereo loss ``lambda_f L_fg + (1 - lambda_f) L_bg + alpha L_pc``.

GT disparity at level l (stride s): the masked mean of the valid full-resolution GT in each s x s
cell (HD3 averages sparse KITTI GT this way; our GT is dense from depth completion but has holes),
divided by s to get level pixels. The GT residual at level l is that minus a prior, split linearly
into its two neighbouring bins (:func:`~pipeline.stereo.density.residual_to_density`). The prior:

* ``"predicted"`` (HD3's ``LossCalculator``): the network's own upsampled level l-1 estimate, taken
  from ``outputs["prior_levels"]`` and detached, so each level learns to correct what it is given;
* ``"gt"``: the upsampled composition of the decoded GT densities of the coarser levels, a fixed
  hierarchy whose decoding gives the GT back (the round trip the tests check).

L_fg / L_bg: per level, the KL divergence KL(target || predicted) summed over bins, averaged over
valid pixels weighted by the foreground fraction m_l (resp. 1 - m_l) of the pixel, then combined
with per-level weights. L_pc: smooth L1 between foreground points back-projected from the predicted
full-resolution disparity and the GT points, rect camera frame, metres.

Shape glossary: B batch, H x W full resolution, h x w a level, K bins.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.geometry.frames import disparity_to_depth, image_to_rect
from pipeline.stereo.correlation import upsample_disparity
from pipeline.stereo.density import density_to_residual, residual_to_density
from pipeline.stereo.model import as_foreground_weight, mask_to_level

Decomposition = Literal["predicted", "gt"]


def downsample_disparity(gt_disp: torch.Tensor, stride: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 1, H, W) GT disparity (px, 0 = invalid) -> masked s x s mean (B, 1, H/s, W/s) and validity.

    Values stay in full-resolution pixels; a cell is valid when any of its pixels is.
    """
    valid = (gt_disp > 0).to(gt_disp.dtype)
    if stride == 1:
        return gt_disp * valid, valid > 0
    total = F.avg_pool2d(gt_disp * valid, stride)
    count = F.avg_pool2d(valid, stride)
    return torch.where(count > 0, total / count.clamp_min(1e-12), torch.zeros_like(total)), count > 0


def density_targets(gt_disp: torch.Tensor, strides: Sequence[int], num_bins: Sequence[int],
                    priors: Sequence[torch.Tensor] | None = None
                    ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Per-level GT densities (B, K_l, h_l, w_l) and validity masks (B, 1, h_l, w_l), coarse to fine.

    ``priors``: per-level (B, 1, h_l, w_l) priors in level pixels (the network's ``prior_levels``,
    detached here); None composes the decoded GT of the coarser levels instead.
    """
    targets, valids = [], []
    composed: torch.Tensor | None = None
    for lvl, (s, k) in enumerate(zip(strides, num_bins, strict=True)):
        g, valid = downsample_disparity(gt_disp, s)
        if priors is not None:
            prior = priors[lvl].detach()
        elif composed is not None:
            prior = upsample_disparity(composed)
        else:
            prior = torch.zeros_like(g)
        dens = residual_to_density(g / s - prior, k) * valid.to(g.dtype)
        if priors is None:  # what the targets decode to, the next level's prior (prior kept where invalid)
            composed = torch.where(valid, (density_to_residual(dens) + prior).clamp(min=0.0), prior)
        targets.append(dens)
        valids.append(valid)
    return targets, valids


def kl_per_pixel(target: torch.Tensor, log_pred: torch.Tensor) -> torch.Tensor:
    """(B, K, h, w) target probabilities and predicted log-probabilities -> (B, 1, h, w) KL(t || p)."""
    terms = torch.where(target > 0, target * (torch.log(target.clamp_min(1e-30)) - log_pred),
                        torch.zeros_like(target))
    return terms.sum(1, keepdim=True)


def depth_weights(gt_level: torch.Tensor, valid: torch.Tensor, power: float) -> torch.Tensor:
    """Per-pixel weights that grow with GT depth: (B, 1, h, w) GT disparity (px) and validity -> weights.

    The weight is ``d ** -power`` on valid pixels (``d`` clamped to 1e-3 px) and 0 elsewhere; since depth
    is ``f * b / d``, it is proportional to ``depth ** power``. ``power`` 0 gives the validity mask
    itself. A mean weighted by it lets far pixels, whose count falls as 1 / depth^2, count more.
    """
    if power < 0:
        raise ValueError(f"the depth-weight power must be >= 0, got {power}")
    ok = valid.to(gt_level.dtype)
    if power == 0:
        return ok
    return ok * gt_level.clamp_min(1e-3) ** -power


def _weighted_mean(values: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    return (values * weights).sum() / weights.sum().clamp_min(1e-6)


def point_cloud_loss(disparity: torch.Tensor, gt_disp: torch.Tensor, fg: torch.Tensor, valid: torch.Tensor,
                     focal_u: torch.Tensor, baseline: torch.Tensor, P2: np.ndarray,
                     gt_depth: torch.Tensor | None = None, beta: float = 1.0, min_disparity: float = 1.0
                     ) -> torch.Tensor:
    """Smooth L1 (``beta`` m) between predicted and GT foreground points, rect frame, metres.

    ``disparity``, ``gt_disp``: (B, 1, H, W) px; ``fg``: (B, 1, H, W) in [0, 1] (>= 0.5 counts);
    ``valid``: (B, 1, H, W) bool; ``focal_u``, ``baseline``: (B,) px and m; ``P2``: (B, 3, 4).
    Predicted disparity is clamped to ``min_disparity`` px first (bounds depth and its gradient).
    GT depth is ``gt_depth`` (B, 1, H, W) m when given, else from ``gt_disp``. The mean runs over all
    coordinates of all selected points of the batch; 0 (with a graph) when there are none.
    """
    h, w = disparity.shape[-2:]
    v, u = torch.meshgrid(torch.arange(h, dtype=disparity.dtype, device=disparity.device),
                          torch.arange(w, dtype=disparity.dtype, device=disparity.device), indexing="ij")
    total = disparity.sum() * 0.0
    count = 0
    for b in range(disparity.shape[0]):
        sel = (fg[b, 0] >= 0.5) & valid[b, 0]
        n = int(sel.sum())
        if n == 0:
            continue
        fu, base = float(focal_u[b]), float(baseline[b])
        z_pred = disparity_to_depth(disparity[b, 0][sel].clamp_min(min_disparity), fu, base)
        if gt_depth is not None:
            z_gt = gt_depth[b, 0][sel]
        else:
            z_gt = disparity_to_depth(gt_disp[b, 0][sel], fu, base)
        pred = torch.stack(image_to_rect(u[sel], v[sel], z_pred, P2[b]), -1)
        gt = torch.stack(image_to_rect(u[sel], v[sel], z_gt.to(pred.dtype), P2[b]), -1)
        total = total + F.smooth_l1_loss(pred, gt, beta=beta, reduction="sum")
        count += 3 * n
    return total / max(count, 1)


def _batch_vector(x: Any, batch: int, name: str, device: torch.device) -> torch.Tensor:
    t = torch.as_tensor(np.asarray(x.detach().cpu() if torch.is_tensor(x) else x, dtype=np.float64))
    t = t.reshape(-1)
    if t.numel() == 1:
        t = t.expand(batch)
    if t.numel() != batch:
        raise ValueError(f"{name} needs one value per sample ({batch}), got shape {tuple(t.shape)}")
    return t.to(device)


def _batch_projections(P2: Any, batch: int) -> np.ndarray:
    p = np.asarray(P2.detach().cpu() if torch.is_tensor(P2) else P2, dtype=np.float64)
    if p.shape == (3, 4):
        p = np.broadcast_to(p, (batch, 3, 4))
    if p.shape != (batch, 3, 4):
        raise ValueError(f"P2 must be (B, 3, 4) or (3, 4) with B = {batch}, got {p.shape}")
    return p


def stereo_loss(outputs: dict[str, Any], gt_disp: torch.Tensor, fg_mask: torch.Tensor, *,
                lambda_fg: float, alpha: float, focal_u: Any = None, baseline: Any = None, P2: Any = None,
                level_weights: Sequence[float] | None = None, valid: torch.Tensor | None = None,
                gt_depth: torch.Tensor | None = None, decomposition: Decomposition = "predicted",
                pc_beta: float = 1.0, min_disparity: float = 1.0, fg_depth_weight: float = 0.0
                ) -> dict[str, torch.Tensor]:
    """The CG-Stereo training loss for one batch of :class:`HD3Stereo` outputs.

    ``gt_disp`` (B, 1, H, W) px, 0 = invalid (the padded size of the images); ``fg_mask``
    (B, 1, H, W) foreground (bool/ids/[0, 1]); ``valid`` optional extra (B, 1, H, W) bool mask;
    ``focal_u`` (B,) px, ``baseline`` (B,) m, ``P2`` (B, 3, 4) -- tensors, arrays or scalars, needed
    only when ``alpha > 0``;
    ``gt_depth`` optional (B, 1, H, W) completed depth, m. ``lambda_fg`` in [0, 1]; ``alpha`` >= 0
    (0 removes L_pc); ``level_weights`` per level, coarse to fine (default all 1).
    ``fg_depth_weight`` p >= 0: L_fg averages each level's KL with weights ``depth ** p``
    (:func:`depth_weights`, from the level's GT disparity); 0 weights every foreground pixel alike.
    L_bg always weights its pixels alike.

    Returns scalar tensors ``total``, ``fg``, ``bg``, ``pc`` and ``fg_level{l}``, ``bg_level{l}``.
    """
    if not 0.0 <= lambda_fg <= 1.0 or alpha < 0 or fg_depth_weight < 0:
        raise ValueError(f"need 0 <= lambda_fg <= 1, alpha >= 0 and fg_depth_weight >= 0, "
                         f"got {lambda_fg}, {alpha}, {fg_depth_weight}")
    disparity = outputs["disparity"]
    if gt_disp.shape != disparity.shape:
        raise ValueError(f"gt_disp {tuple(gt_disp.shape)} must match the prediction {tuple(disparity.shape)}")
    log_dens: list[torch.Tensor] = outputs["log_density"]
    weights = [1.0] * len(log_dens) if level_weights is None else list(level_weights)
    if len(weights) != len(log_dens):
        raise ValueError(f"level_weights needs {len(log_dens)} entries, got {len(weights)}")
    gt = gt_disp * valid.to(gt_disp.dtype) if valid is not None else gt_disp
    fg = as_foreground_weight(fg_mask, disparity)
    if decomposition not in ("predicted", "gt"):
        raise ValueError(f"decomposition must be 'predicted' or 'gt', got {decomposition!r}")
    priors = outputs["prior_levels"] if decomposition == "predicted" else None
    targets, valids = density_targets(gt, outputs["strides"], [t.shape[1] for t in log_dens], priors)
    out: dict[str, torch.Tensor] = {}
    loss_fg = loss_bg = disparity.sum() * 0.0
    for lvl, (t, ok, lq, wl) in enumerate(zip(targets, valids, log_dens, weights, strict=True)):
        kl = kl_per_pixel(t, lq)
        m = mask_to_level(fg, outputs["strides"][lvl])
        if fg_depth_weight == 0:
            ok_fg = ok.to(kl.dtype)
        else:
            ok_fg = depth_weights(downsample_disparity(gt, outputs["strides"][lvl])[0], ok, fg_depth_weight)
        out[f"fg_level{lvl}"] = _weighted_mean(kl, m * ok_fg)
        out[f"bg_level{lvl}"] = _weighted_mean(kl, (1.0 - m) * ok)
        loss_fg = loss_fg + wl * out[f"fg_level{lvl}"]
        loss_bg = loss_bg + wl * out[f"bg_level{lvl}"]
    b = disparity.shape[0]
    pc = disparity.sum() * 0.0
    if alpha > 0:
        if focal_u is None or baseline is None or P2 is None:
            raise ValueError("the point-cloud loss (alpha > 0) needs focal_u, baseline and P2")
        fu = _batch_vector(focal_u, b, "focal_u", disparity.device)
        base = _batch_vector(baseline, b, "baseline", disparity.device)
        pc = point_cloud_loss(disparity, gt, fg, gt > 0, fu, base, _batch_projections(P2, b), gt_depth,
                              pc_beta, min_disparity)
    out.update(fg=loss_fg, bg=loss_bg, pc=pc,
               total=lambda_fg * loss_fg + (1.0 - lambda_fg) * loss_bg + alpha * pc)
    return out
