"""PointRCNN networks: the PointNet++ MSG backbone with the RPN heads, and the RCNN refinement net.

Points are (B, N, 3) rect-frame metres (any frame for the RCNN: its input is canonical); features
are channel-first (B, C, N). Index ops (FPS, ball query, three-NN) come from
:mod:`pipeline.detector.ops` and carry no gradient; grouping and interpolation do.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from pipeline.detector import ops
from pipeline.detector.coder import BinLayout
from pipeline.detector.config import DetectorNetConfig


def _w(c: int, width: float) -> int:
    return max(8, int(round(c * width)))


class PointMLP(nn.Module):
    """Shared per-point MLP on the last dimension (Linear [+ BatchNorm] + ReLU per layer), any leading shape.

    Channel-last ``Linear`` is several times faster on CPU than the equivalent 1x1 ``Conv2d`` of the
    published channel-first code; the arithmetic is the same.
    """

    def __init__(self, channels: list[int], bn: bool = True, last_relu: bool = True) -> None:
        super().__init__()
        self.linears = nn.ModuleList([nn.Linear(a, b, bias=not bn) for a, b in zip(channels[:-1], channels[1:])])
        self.norms = nn.ModuleList([nn.BatchNorm1d(b) for b in channels[1:]]) if bn else None
        self.last_relu = last_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for i, lin in enumerate(self.linears):
            x = lin(x)
            if self.norms is not None:
                x = self.norms[i](x)
            if self.last_relu or i < len(self.linears) - 1:
                x = torch.relu_(x)  # in place: the Linear / BatchNorm before it keeps its input, not its output
        return x.reshape(*lead, x.shape[-1])


class SetAbstractionMSG(nn.Module):
    """FPS ``npoint`` centres (all points when ``npoint`` is None: global pooling), ball-query groups at
    each radius, relative xyz (metres, not divided by the radius) concatenated to the features, shared
    MLP, max over the group; scales concatenated. Channel-last: (B, N, C) features."""

    def __init__(self, npoint: int | None, radii: list[float], nsamples: list[int], in_ch: int,
                 mlps: list[list[int]], bn: bool = True) -> None:  # fmt: skip
        super().__init__()
        self.npoint, self.radii, self.nsamples = npoint, radii, nsamples
        self.mlps = nn.ModuleList([PointMLP([in_ch + 3, *m], bn) for m in mlps])
        self.out_channels = sum(m[-1] for m in mlps)

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3), (B, N, C) or None -> centres (B, S, 3), features (B, S, C_out)."""
        if self.npoint is None:  # one group of every point, coordinates as they are
            g = xyz if feats is None else torch.cat([xyz, feats], dim=2)
            return xyz.new_zeros(xyz.shape[0], 1, 3), self.mlps[0](g).max(dim=1, keepdim=True).values
        idx = ops.farthest_point_sample(xyz, self.npoint).to(xyz.device)
        centres = ops.group_last(xyz, idx)
        outs = []
        for radius, ns, mlp in zip(self.radii, self.nsamples, self.mlps):
            nidx = ops.ball_query(xyz, centres, radius, ns).to(xyz.device)
            g = ops.group_last(xyz, nidx) - centres[:, :, None, :]
            if feats is not None:
                g = torch.cat([g, ops.group_last(feats, nidx)], dim=3)
            outs.append(mlp(g).max(dim=2).values)
        return centres, torch.cat(outs, dim=2)


class FeaturePropagation(nn.Module):
    """Three-NN inverse-distance interpolation of the sparse level onto the dense one, skip concat, MLP."""

    def __init__(self, channels: list[int]) -> None:
        super().__init__()
        self.mlp = PointMLP(channels)

    def forward(self, dense_xyz: torch.Tensor, sparse_xyz: torch.Tensor, dense_feats: torch.Tensor | None,
                sparse_feats: torch.Tensor) -> torch.Tensor:  # fmt: skip
        dist, idx = ops.three_nn(dense_xyz, sparse_xyz)
        x = ops.interpolate_last(sparse_feats, dist.to(sparse_feats.device), idx.to(sparse_feats.device))
        if dense_feats is not None:
            x = torch.cat([x, dense_feats], dim=2)
        return self.mlp(x)


# Published MLPs of the four SA levels (two scales each) and the four FP levels.
_SA_MLPS = [[[16, 16, 32], [32, 32, 64]], [[64, 64, 128], [64, 96, 128]],
            [[128, 196, 256], [128, 196, 256]], [[256, 256, 512], [256, 384, 512]]]  # fmt: skip
_FP_MLPS = [[128, 128], [256, 256], [512, 512], [512, 512]]


class PointNet2MSG(nn.Module):
    """The RPN backbone: 4 SA levels then 4 FP levels back to every input point (128 channels at width 1)."""

    def __init__(self, cfg: DetectorNetConfig) -> None:
        super().__init__()
        w = cfg.width
        self.sa = nn.ModuleList()
        ch = cfg.in_channels
        skip = [ch]
        for level in range(4):
            mlps = [[_w(c, w) for c in m] for m in _SA_MLPS[level]]
            sa = SetAbstractionMSG(cfg.sa_npoints[level], list(cfg.sa_radii[level]), list(cfg.sa_nsamples), ch, mlps)
            self.sa.append(sa)
            ch = sa.out_channels
            skip.append(ch)
        self.fp = nn.ModuleList()
        for level in (3, 2, 1, 0):  # deepest first
            out = [_w(c, w) for c in _FP_MLPS[level]]
            self.fp.append(FeaturePropagation([ch + skip[level], *out]))
            ch = out[-1]
        self.fp = nn.ModuleList(list(self.fp)[::-1])  # fp[i] maps level i+1 onto level i
        self.out_channels = ch

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3 + C_in) -> (B, N, C_out) point-wise features."""
        xyz = points[..., :3].contiguous()
        feats = points[..., 3:].contiguous() if points.shape[-1] > 3 else None
        xyzs, fs = [xyz], [feats]
        for sa in self.sa:
            x, f = sa(xyzs[-1], fs[-1])
            xyzs.append(x)
            fs.append(f)
        up = fs[4]
        assert up is not None
        for level in (3, 2, 1, 0):
            up = self.fp[level](xyzs[level], xyzs[level + 1], fs[level], up)
        return up


class RPN(nn.Module):
    """Backbone + point-wise heads: per-class foreground logits (B, N, K) and box regression (B, N, 76)."""

    def __init__(self, cfg: DetectorNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.layout = BinLayout(cfg.loc_scope, cfg.loc_bin_size, cfg.num_head_bin)
        self.backbone = PointNet2MSG(cfg)
        c = self.backbone.out_channels
        self.cls_head = nn.Sequential(PointMLP([c, c]), nn.Dropout(0.5), nn.Linear(c, len(cfg.classes)))
        self.reg_head = nn.Sequential(PointMLP([c, c]), nn.Dropout(0.5), nn.Linear(c, self.layout.size))
        last_cls = self.cls_head[-1]
        last_reg = self.reg_head[-1]
        assert isinstance(last_cls, nn.Linear) and isinstance(last_reg, nn.Linear)
        nn.init.constant_(last_cls.bias, -math.log((1 - 0.01) / 0.01))
        nn.init.normal_(last_reg.weight, mean=0.0, std=0.001)
        nn.init.zeros_(last_reg.bias)

    def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        feats = self.backbone(points)
        return {"features": feats, "cls": self.cls_head(feats), "reg": self.reg_head(feats)}  # (B, N, C / K / 76)


class RCNNNet(nn.Module):
    """Refinement of pooled, canonical RoI points: (R, P, 3 + extra) canonical xyz and point extras
    (confidence, seg mask, depth) plus (R, P, C_rpn) RPN features -> cls (R, K), reg (R, 46)."""

    def __init__(self, cfg: DetectorNetConfig, rpn_channels: int) -> None:
        super().__init__()
        w = cfg.width
        self.cfg = cfg
        self.layout = BinLayout(cfg.rcnn_loc_scope, cfg.rcnn_loc_bin_size, cfg.rcnn_num_head_bin, fine_heading=True)
        self.extra_channels = cfg.in_channels + 2  # [confidence], seg mask, depth
        c128 = _w(128, w)
        self.xyz_up = PointMLP([3 + self.extra_channels, c128, c128], bn=False)
        self.merge = PointMLP([c128 + rpn_channels, c128], bn=False)
        n1, n2 = cfg.rcnn_npoints
        r1, r2 = cfg.rcnn_radii
        ns = cfg.rcnn_nsample
        self.sa1 = SetAbstractionMSG(n1, [r1], [ns], c128, [[c128, c128, c128]], bn=False)
        self.sa2 = SetAbstractionMSG(n2, [r2], [ns], c128, [[c128, c128, _w(256, w)]], bn=False)
        self.sa3 = SetAbstractionMSG(None, [], [], _w(256, w), [[_w(256, w), _w(256, w), _w(512, w)]], bn=False)
        c = _w(512, w)
        f = _w(256, w)
        self.cls_head = nn.Sequential(PointMLP([c, f, f], bn=False), nn.Linear(f, len(cfg.classes)))
        self.reg_head = nn.Sequential(PointMLP([c, f, f], bn=False), nn.Linear(f, self.layout.size))
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_normal_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        last = self.reg_head[-1]
        assert isinstance(last, nn.Linear)
        nn.init.normal_(last.weight, mean=0.0, std=0.001)

    def forward(self, pts: torch.Tensor, rpn_feats: torch.Tensor) -> dict[str, torch.Tensor]:
        """``pts`` (R, P, 3 + extra) canonical xyz + extras; ``rpn_feats`` (R, P, C)."""
        xyz = pts[..., :3].contiguous()
        f = self.merge(torch.cat([self.xyz_up(pts), rpn_feats], dim=2))
        x, f = self.sa1(xyz, f)
        x, f = self.sa2(x, f)
        _, g = self.sa3(x, f)
        g = g[:, 0]
        return {"cls": self.cls_head(g), "reg": self.reg_head(g)}
