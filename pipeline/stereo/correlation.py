"""1-D stereo cost volume and disparity warping, in plain PyTorch (no CUDA extension).

Sign convention (HD3's, kept so that published weights apply): cost-volume channel ``k`` of a range
``R`` correlates left pixel ``x`` with right pixel ``x + (k - R)``, i.e. with an *offset*
``o = k - R``. A positive disparity ``d`` (this pipeline's convention: left pixel ``x`` shows the
point that the right image shows at ``x - d``) is the offset ``o = -d``, channel ``R - d``.

Shape glossary: B batch, C channels, h x w one pyramid level, K = 2R + 1 bins.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def correlation_1d(left: torch.Tensor, right: torch.Tensor, max_offset: int = 4) -> torch.Tensor:
    """Horizontal correlation cost volume, normalised by the channel count (as HD3's kernel).

    ``left``, ``right``: (B, C, h, w) features of one level. Returns (B, 2R+1, h, w) with
    ``out[:, k, y, x] = mean_c left[:, c, y, x] * right[:, c, y, x + k - R]`` and 0 where
    ``x + k - R`` falls outside the image (zero padding), R = ``max_offset``.
    """
    if left.shape != right.shape or left.dim() != 4:
        raise ValueError(
            "correlation needs two (B, C, h, w) maps of one shape, "
            f"got {tuple(left.shape)} and {tuple(right.shape)}"
        )
    if max_offset < 0:
        raise ValueError(f"max_offset must be >= 0, got {max_offset}")
    w = left.shape[-1]
    padded = F.pad(right, (max_offset, max_offset))
    # padded[..., x + k] == right[..., x + k - R]: one slice per offset, no gather needed.
    costs = [(left * padded[..., k : k + w]).mean(1) for k in range(2 * max_offset + 1)]
    return torch.stack(costs, 1)


def warp_by_disparity(right: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """Resample right-view features at ``x - d`` so they line up with the left view.

    ``right``: (B, C, h, w) features; ``disparity``: (B, 1, h, w) positive disparity in pixels of
    this level. Bilinear sampling (pixel-centre grid, border padding) as HD3's ``flow_warp``, then
    samples whose source lies outside ``[0, w - 1]`` are zeroed (HD3 thresholds a warped all-ones
    map at 0.9999; the explicit bound below is the same test with a 1e-4 px tolerance).
    """
    if disparity.dim() != 4 or disparity.shape[1] != 1 or disparity.shape[-2:] != right.shape[-2:]:
        raise ValueError(
            f"disparity must be (B, 1, h, w) matching {tuple(right.shape)}, got {tuple(disparity.shape)}"
        )
    b, _, h, w = right.shape
    xs = torch.arange(w, device=right.device, dtype=right.dtype).view(1, 1, w) - disparity[:, 0]
    ys = torch.arange(h, device=right.device, dtype=right.dtype).view(1, h, 1).expand(b, h, w)
    grid = torch.stack([2.0 * xs / max(w - 1, 1) - 1.0, 2.0 * ys / max(h - 1, 1) - 1.0], dim=-1)
    out = F.grid_sample(right, grid, mode="bilinear", padding_mode="border", align_corners=True)
    inside = (xs >= -1e-4) & (xs <= w - 1 + 1e-4)
    return out * inside.unsqueeze(1).to(out.dtype)


def upsample_disparity(disparity: torch.Tensor, factor: int = 2) -> torch.Tensor:
    """(B, 1, h, w) disparity in level pixels -> (B, 1, f*h, f*w) in the finer level's pixels.

    Bilinear with ``align_corners=True`` (HD3's choice), values multiplied by ``factor``.
    """
    up = F.interpolate(disparity, scale_factor=factor, mode="bilinear", align_corners=True)
    return up * factor
