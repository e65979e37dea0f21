"""HD3 stereo network with optional split foreground/background density decoders (CG-Stereo III-B).

Per level l = 0 (stride 64) .. L-1 (stride 2 for the published L = 6), coarse to fine:

1. warp the right features by the 2x-upsampled disparity of level l-1 (no warp at l = 0);
2. 1-D cost volume over +-R px (R = ``corr_range[l]``), batch-normalised;
3. decoder input = [cost volume, left features, previous embedding, disparity prior] (level 0: the
   cost volume only); the disparity channel carries HD3's sign (negative) so published weights apply;
4. each decoder chain (one, or foreground and background when ``split``) gives density logits and an
   embedding for level l+1; with ``split`` the two densities are fused with the foreground mask
   averaged down to the level, ``p = m p_fg + (1 - m) p_bg`` (a mixture in probability space, see
   below);
5. residual disparity by the two-bin local expectation, plus the prior, clamped at 0.

Why fuse probabilities: for a binary mask at the level (the common case) it is the same as picking
each decoder's output per pixel, as in the paper's Fig. 3; at mixed boundary pixels a convex mix of
two densities is again a density, so decoding, confidence and the KL loss apply unchanged, and each
decoder's gradient is weighted by its share of the pixel (exactly zero where the mask excludes it).
The fused density is returned as normalised log-probabilities (valid logits).

Embeddings: by default each decoder reads its *own* chain's previous embedding, as the paper says
("E^{l-1}_fg or E^{l-1}_bg"); ``fuse_embeddings=True`` instead feeds both decoders the mask-fused
embedding.

With ``first_level`` f > 0 the f coarsest levels are not decoded: the backbone still aggregates its
coarser maps into the finer ones, but decoding starts at stride 2 ** (6 - f) with no prior, as level
0 does (for small images, where the stride-64 level is a few pixels high and learns nothing).

Shape glossary: B batch, H x W input (multiples of 64), h_l x w_l = (H, W) / 2 ** (6 - f - l), K bins
(l counts the decoded levels).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from pipeline.stereo.backbone import DLA34_LEVELS, DLAUpBackbone, scale_channels
from pipeline.stereo.correlation import correlation_1d, upsample_disparity, warp_by_disparity
from pipeline.stereo.decoder import DensityDecoder
from pipeline.stereo.density import ConfidenceMode, density_confidence, density_to_residual

#: Stride of pyramid level 0 as a power of two (HD3's ``ds``): level l has stride 2 ** (6 - l).
COARSEST_LOG2_STRIDE = 6


@dataclass(frozen=True)
class StereoNetConfig:
    """Constructor arguments of :class:`HD3Stereo`.

    width: multiplier of every channel count (1.0 = published HD3).
    split: two density decoders (foreground, background) per level instead of one.
    corr_range: correlation radius R per level, coarse to fine; its length is the number of levels
        (published stereo: six levels of 4, output at stride 2).
    first_level: pyramid levels skipped at the coarse end (0: decode from stride 64, as published;
        1: from stride 32); ``corr_range`` lists the decoded levels only.
    tree_levels: DLA-34 depth per level (published (1, 1, 1, 2, 2, 1, 1)); smaller = shallower net.
    decoder_channels: hidden width of each density decoder at width 1.0 (scaled by ``width``).
    min_channels: lower bound of any scaled channel count.
    confidence: "pair" (mass of the decoded bin pair, HD3) or "max" (largest bin).
    fuse_embeddings: feed both split decoders the mask-fused embedding instead of their own.
    """

    width: float = 1.0
    split: bool = False
    corr_range: tuple[int, ...] = (4, 4, 4, 4, 4, 4)
    tree_levels: tuple[int, ...] = DLA34_LEVELS
    decoder_channels: int = 128
    min_channels: int = 4
    confidence: ConfidenceMode = "pair"
    fuse_embeddings: bool = False
    first_level: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.first_level < COARSEST_LOG2_STRIDE:
            raise ValueError(f"first_level must be in 0..{COARSEST_LOG2_STRIDE - 1}, got {self.first_level}")
        if not 1 <= len(self.corr_range) <= COARSEST_LOG2_STRIDE - self.first_level:
            raise ValueError(f"corr_range needs 1..{COARSEST_LOG2_STRIDE - self.first_level} levels with "
                             f"first_level {self.first_level}, got {self.corr_range}")  # fmt: skip
        if any(r < 1 for r in self.corr_range):
            raise ValueError(f"every correlation radius must be >= 1, got {self.corr_range}")
        if self.width <= 0:
            raise ValueError(f"width must be positive, got {self.width}")
        if self.confidence not in ("pair", "max"):
            raise ValueError(f"confidence must be 'pair' or 'max', got {self.confidence!r}")

    @property
    def num_levels(self) -> int:
        return len(self.corr_range)

    @property
    def output_stride(self) -> int:
        """Stride of the finest predicted level (2 for the published six levels)."""
        return level_stride(self.first_level + self.num_levels - 1)


def level_stride(level: int) -> int:
    """Stride (input pixels per level pixel) of backbone pyramid level ``level`` (0 = coarsest, 64)."""
    return int(2 ** (COARSEST_LOG2_STRIDE - level))


def mask_to_level(fg_mask: torch.Tensor, stride: int) -> torch.Tensor:
    """(B, 1, H, W) foreground mask in [0, 1] -> (B, 1, H/s, W/s) foreground area fraction."""
    return fg_mask if stride == 1 else F.avg_pool2d(fg_mask, stride)


def as_foreground_weight(fg_mask: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A (B, 1, H, W) / (B, H, W) mask -> float (B, 1, H, W) in [0, 1] shaped as ``like``'s batch/size.

    bool and integer masks (instance ids, 0 = background) mean foreground where non-zero; float
    masks are taken as soft foreground weights and must lie in [0, 1].
    """
    m = fg_mask.unsqueeze(1) if fg_mask.dim() == 3 else fg_mask
    if m.dim() != 4 or m.shape[1] != 1 or m.shape[0] != like.shape[0] or m.shape[-2:] != like.shape[-2:]:
        raise ValueError(
            f"fg_mask must be (B, 1, H, W) or (B, H, W) matching images {tuple(like.shape)}, "
            f"got {tuple(fg_mask.shape)}"
        )
    if m.dtype == torch.bool or not torch.is_floating_point(m):
        return (m != 0).to(like.dtype)
    if m.numel() and (m.min() < 0 or m.max() > 1):
        raise ValueError("a float fg_mask must lie in [0, 1]")
    return m.to(like.dtype)


def fuse_log_densities(logits_fg: torch.Tensor, logits_bg: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """log(m softmax(z_fg) + (1 - m) softmax(z_bg)): (B, K, h, w) normalised log-probabilities.

    ``m``: (B, 1, h, w) in [0, 1]. Computed in log space; where m is 0 or 1 the excluded decoder
    contributes exactly nothing, to the value and to the gradient.
    """
    log_m = torch.log(m)
    log_1m = torch.log1p(-m)
    return torch.logaddexp(log_m + F.log_softmax(logits_fg, 1), log_1m + F.log_softmax(logits_bg, 1))


@dataclass
class _Branch:
    """Running state of one decoder chain across levels."""

    embedding: torch.Tensor | None = None
    logits: list[torch.Tensor] = field(default_factory=list)


class HD3Stereo(nn.Module):
    """HD3 stereo matcher; with ``config.split`` the CG-Stereo split-decoder variant.

    ``forward(left, right, fg_mask=None)``: ``left``/``right`` (B, 3, H, W) ImageNet-normalised images
    (:func:`pipeline.stereo.images.normalize_images`), H and W multiples of 64; ``fg_mask`` (B, 1, H, W)
    (required when split, ignored otherwise). Returns a dict:

    * ``disparity`` (B, 1, H, W) float, full-resolution pixels, >= 0;
    * ``confidence`` (B, 1, H, W) in [0, 1] from the finest level's density;
    * ``log_density`` list over levels of (B, K, h_l, w_l) normalised log-densities (fused if split);
    * ``logits`` list over decoder chains (``[single]`` or ``[fg, bg]``) of lists over levels of
      (B, K, h_l, w_l) raw logits;
    * ``disparity_levels`` list of (B, 1, h_l, w_l) disparity at level l in *full-resolution* pixels;
    * ``prior_levels`` list of (B, 1, h_l, w_l) upsampled coarser disparity that level l refined, in
      level-l pixels (zeros at level 0); ``strides`` the level strides;
    * ``fg_levels`` list of (B, 1, h_l, w_l) foreground fractions used for fusion (empty unless split).
    """

    def __init__(self, config: StereoNetConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config if config is not None else StereoNetConfig()
        self.backbone = DLAUpBackbone(cfg.width, cfg.tree_levels, cfg.min_channels, cfg.first_level + cfg.num_levels)
        bins = [2 * r + 1 for r in cfg.corr_range]
        hidden = scale_channels(cfg.decoder_channels, cfg.width, cfg.min_channels)
        self.cost_bn = nn.ModuleList([nn.BatchNorm2d(k) for k in bins])
        chains = []
        for _ in range(2 if cfg.split else 1):
            levels = []
            for lvl, k in enumerate(bins):
                # cost volume + left features + embedding of level l-1 (k channels) + disparity
                cin = k if lvl == 0 else 2 * k + self.backbone.pyramid_channels[cfg.first_level + lvl] + 1
                embed = bins[lvl + 1] if lvl + 1 < len(bins) else 0
                levels.append(DensityDecoder(cin, k, embed, hidden))
            chains.append(nn.ModuleList(levels))
        self.decoders = nn.ModuleList(chains)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """HD3's initialisation: conv weights N(0, 0.02), zero biases, BN identity.

        The depthwise upsampling convs of IDA-up keep their bilinear initialisation (HD3 overwrites
        them with noise; a bilinear start is DLA-up's intent and trains faster from scratch).
        """
        ida_ups = {id(m) for stage in self.backbone.up.stages for m in stage.up}  # type: ignore[union-attr]
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.ConvTranspose2d) and id(m) not in ida_ups:
                nn.init.normal_(m.weight, 0.0, 0.02)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def sync_split_decoders(self) -> None:
        """Copy the foreground decoder chain into the background one (the paper starts both equal)."""
        if len(self.decoders) == 2:
            self.decoders[1].load_state_dict(self.decoders[0].state_dict())

    def load_shared_decoder(self, single: HD3Stereo) -> None:
        """Start this split model from a single-decoder model of the same structure: every weight is
        copied, the single decoder chain into both split chains (the paper starts both decoders from
        one pretrained HD3). Raises ValueError when the structures differ."""
        if not self.config.split or single.config.split:
            raise ValueError("load_shared_decoder copies a single-decoder model into a split one")
        if replace(single.config, split=True) != self.config:
            raise ValueError(f"structures differ: single {single.config}, split {self.config}")
        state: dict[str, torch.Tensor] = {}
        for key, value in single.state_dict().items():
            if key.startswith("decoders.0."):
                rest = key.removeprefix("decoders.0.")
                state[f"decoders.0.{rest}"] = value.clone()
                state[f"decoders.1.{rest}"] = value.clone()
            else:
                state[key] = value.clone()
        self.load_state_dict(state, strict=True)

    def forward(self, left: torch.Tensor, right: torch.Tensor, fg_mask: torch.Tensor | None = None
                ) -> dict[str, Any]:
        cfg = self.config
        if left.shape != right.shape or left.dim() != 4 or left.shape[1] != 3:
            raise ValueError(f"left/right must be two (B, 3, H, W) images of one size, got "
                             f"{tuple(left.shape)} and {tuple(right.shape)}")
        fg = None
        if cfg.split:
            if fg_mask is None:
                raise ValueError("the split model needs fg_mask (B, 1, H, W)")
            fg = as_foreground_weight(fg_mask, left)
        b = left.shape[0]
        feats = self.backbone(torch.cat([left, right], 0))[cfg.first_level :]
        branches = [_Branch() for _ in self.decoders]
        out: dict[str, Any] = {"log_density": [], "disparity_levels": [], "prior_levels": [],
                               "strides": [], "fg_levels": []}
        prior = torch.zeros_like(feats[0][:b, :1])
        log_density = disp = torch.empty(0)
        for lvl in range(cfg.num_levels):
            stride = level_stride(cfg.first_level + lvl)
            ref, tar = feats[lvl][:b], feats[lvl][b:]
            if lvl > 0:
                tar = warp_by_disparity(tar, prior)
            cost = self.cost_bn[lvl](correlation_1d(ref, tar, cfg.corr_range[lvl]))
            m = mask_to_level(fg, stride) if fg is not None else None
            m_next = mask_to_level(fg, stride // 2) if fg is not None and cfg.fuse_embeddings else None
            log_density = self._decode_level(lvl, cost, ref, prior, branches, m, m_next)
            prob = log_density.exp()
            disp = (density_to_residual(prob) + prior).clamp(min=0.0)
            out["log_density"].append(log_density)
            out["disparity_levels"].append(disp * stride)
            out["prior_levels"].append(prior)
            out["strides"].append(stride)
            if m is not None:
                out["fg_levels"].append(m)
            if lvl + 1 < cfg.num_levels:
                prior = upsample_disparity(disp)
        out["logits"] = [br.logits for br in branches]
        full = left.shape[-2:]
        up = F.interpolate(disp, size=full, mode="bilinear", align_corners=True)
        out["disparity"] = up * cfg.output_stride
        conf = density_confidence(log_density.exp(), cfg.confidence)
        out["confidence"] = F.interpolate(conf, size=full, mode="nearest")  # as HD3's confidence view
        return out

    def _decode_level(self, lvl: int, cost: torch.Tensor, ref: torch.Tensor, prior: torch.Tensor,
                      branches: list[_Branch], m: torch.Tensor | None, m_next: torch.Tensor | None
                      ) -> torch.Tensor:
        """Run every decoder chain at one level; returns the (fused) normalised log-density.

        ``m``: foreground fraction at this level (split only); ``m_next``: at the next level, given
        only when the embeddings are to be fused.
        """
        outs = []
        for chain, br in zip(self.decoders, branches, strict=True):
            decoder: nn.Module = chain[lvl]  # type: ignore[index]
            if lvl == 0:
                x = cost
            else:
                assert br.embedding is not None
                # HD3 feeds its (negative) flow-style disparity; keep that sign for its weights.
                x = torch.cat([cost, ref, br.embedding, -prior], 1)
            logits, br.embedding = decoder(x)
            br.logits.append(logits)
            outs.append(logits)
        if m is None:
            return F.log_softmax(outs[0], 1)
        e_fg, e_bg = branches[0].embedding, branches[1].embedding
        if m_next is not None and e_fg is not None and e_bg is not None:
            fused = m_next * e_fg + (1 - m_next) * e_bg
            for br in branches:
                br.embedding = fused
        return fuse_log_densities(outs[0], outs[1], m)
