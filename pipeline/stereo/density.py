"""Decomposed match densities: decoding to residual disparity, confidence, and GT densities.

At every pyramid level HD3 predicts a discrete density over K = 2R + 1 bins (R = 4 for stereo).
Bin ``k`` stands for the offset ``o = k - R`` (level pixels) from the left pixel to its match in the
*warped* right view (see :mod:`pipeline.stereo.correlation`); the residual disparity is ``-o``.

Decoding (HD3's local expectation, ``density2vector``): pick the pair of adjacent bins ``(c, c+1)``
with the largest total mass and take the expectation of the offset over that pair only:
``o = (c - R) + p[c+1] / (p[c] + p[c+1])``. Its confidence is that pair's mass (HD3's
``prob_gather``: a 2-wide average pool times 2, then the max), or optionally the largest single bin.

GT densities (HD3's ``vector2density``): a residual offset clamped to ``[-R, R]`` is split linearly
between its two neighbouring bins, so decoding it gives the residual back exactly.

Shape glossary: B batch, K bins, h x w one level; disparities in pixels of that level.
"""

from __future__ import annotations

from typing import Literal

import torch

ConfidenceMode = Literal["pair", "max"]

# Guards the pair normalisation against a pair of exactly zero mass (an all-zero GT density).
_EPS = 1e-12


def _radius(num_bins: int) -> int:
    if num_bins < 3 or num_bins % 2 == 0:
        raise ValueError(f"a match density needs an odd number of bins >= 3, got {num_bins}")
    return (num_bins - 1) // 2


def _best_pair(prob: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Index ``c`` (B, 1, h, w) of the heaviest adjacent pair, and its two masses p[c], p[c+1]."""
    pair_mass = prob[:, :-1] + prob[:, 1:]  # (B, K-1, h, w)
    c = pair_mass.argmax(1, keepdim=True)  # first maximum on ties
    return c, prob.gather(1, c), prob.gather(1, c + 1)


def density_to_residual(prob: torch.Tensor) -> torch.Tensor:
    """(B, K, h, w) probabilities -> (B, 1, h, w) residual *disparity* (level pixels, positive = nearer).

    The two-bin local expectation described in the module docstring; differentiable through the two
    probabilities of the selected pair (the pair choice itself is discrete, as in HD3).
    """
    r = _radius(prob.shape[1])
    c, p0, p1 = _best_pair(prob)
    offset = (c - r).to(prob.dtype) + p1 / (p0 + p1).clamp_min(_EPS)
    return -offset


def logits_to_residual(logits: torch.Tensor) -> torch.Tensor:
    """(B, K, h, w) unnormalised log-densities -> (B, 1, h, w) residual disparity (softmax first)."""
    return density_to_residual(torch.softmax(logits, 1))


def density_confidence(prob: torch.Tensor, mode: ConfidenceMode = "pair") -> torch.Tensor:
    """(B, K, h, w) probabilities -> (B, 1, h, w) confidence in [0, 1].

    ``"pair"``: mass of the decoded adjacent bin pair (HD3's confidence map for stereo);
    ``"max"``: the largest single-bin probability.
    """
    _radius(prob.shape[1])
    if mode == "pair":
        return (prob[:, :-1] + prob[:, 1:]).amax(1, keepdim=True).clamp(0.0, 1.0)
    if mode == "max":
        return prob.amax(1, keepdim=True).clamp(0.0, 1.0)
    raise ValueError(f"unknown confidence mode {mode!r} (expected 'pair' or 'max')")


def residual_to_density(residual: torch.Tensor, num_bins: int) -> torch.Tensor:
    """(B, 1, h, w) residual disparity (level pixels) -> (B, K, h, w) GT density (sums to 1).

    The offset ``-residual`` is clamped to ``[-R, R]`` and split linearly between the bins
    ``floor(o)`` and ``floor(o) + 1`` (weights ``1 - frac`` and ``frac``); at ``o = R`` all mass
    goes to the last bin.
    """
    r = _radius(num_bins)
    if residual.dim() != 4 or residual.shape[1] != 1:
        raise ValueError(f"residual must be (B, 1, h, w), got {tuple(residual.shape)}")
    offset = (-residual).clamp(-r, r)
    lower = torch.floor(offset).clamp(max=r - 1)  # o = R lands in the last pair with frac = 1
    frac = offset - lower
    idx = (lower + r).long()
    out = torch.zeros(residual.shape[0], num_bins, *residual.shape[2:], dtype=residual.dtype,
                      device=residual.device)
    out.scatter_add_(1, idx, 1.0 - frac)
    out.scatter_add_(1, idx + 1, frac)
    return out
