"""DLA-34 encoder with iterative deep aggregation upsampling (DLA-up): HD3's shared feature pyramid.

The layout follows HD3's ``dlaup`` encoder: a DLA-34 body (a 7x7 stem, two plain conv levels and
five hierarchical trees of basic residual blocks, each level halving the resolution) whose six
coarsest outputs are merged coarse-to-fine by IDA-up stages. The result is a 6-level pyramid at
strides 64, 32, 16, 8, 4, 2 with, at width 1.0, 512, 512, 256, 128, 64, 32 channels.

Shape glossary: B batch (both views stacked), C channels, H x W the input size (multiples of 64).

``width`` scales every channel count (rounded, at least ``min_channels``), ``tree_levels`` the depth
of each DLA level, so a CPU profile can use a tiny network with the same code. Only width 1.0 with
the default depth matches the published weights (see :mod:`pipeline.stereo.checkpoint`).

Deviation, documented: for a DLA tree of depth > 1 the published code builds a 1x1 projection whose
output is never used; it is left out here (its weights are dropped at checkpoint load), so every
parameter gets a gradient (DistributedDataParallel needs that).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

#: DLA-34 channel counts of its 7 levels (stride 1 .. 64) at width 1.0, as HD3 configures it.
DLA34_CHANNELS: tuple[int, ...] = (16, 32, 64, 128, 256, 512, 512)
#: DLA-34 depth per level: convs in levels 0-1, tree depth in levels 2-6.
DLA34_LEVELS: tuple[int, ...] = (1, 1, 1, 2, 2, 1, 1)


def scale_channels(channels: int, width: float, min_channels: int = 4) -> int:
    """``channels * width`` rounded, at least ``min_channels``; width 1.0 returns ``channels``."""
    if width <= 0:
        raise ValueError(f"width multiplier must be positive, got {width}")
    return max(min_channels, round(channels * width))


def _conv_bn_relu(cin: int, cout: int, kernel: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class BasicBlock(nn.Module):
    """Two 3x3 convs with batch norm and an additive residual (given by the caller when strided)."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None) -> torch.Tensor:
        skip = x if residual is None else residual
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + skip)


class Root(nn.Module):
    """Aggregation node of a tree: 1x1 conv over the concatenated children, batch norm, ReLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, children: Sequence[torch.Tensor]) -> torch.Tensor:
        return self.relu(self.bn(self.conv(torch.cat(list(children), 1))))


class Tree(nn.Module):
    """Hierarchical deep aggregation tree of ``depth`` levels of basic blocks.

    A depth-1 tree is two blocks and a root over (second block, first block, extra children). A
    deeper tree nests two trees and hands the first one's output down as an extra child of the
    second one's root. ``level_root`` adds the (downsampled) input to the root's children.
    """

    def __init__(
        self,
        depth: int,
        cin: int,
        cout: int,
        stride: int = 1,
        level_root: bool = False,
        root_dim: int = 0,
    ) -> None:
        super().__init__()
        if depth < 1:
            raise ValueError(f"tree depth must be >= 1, got {depth}")
        root_dim = (2 * cout if root_dim == 0 else root_dim) + (cin if level_root else 0)
        self.depth = depth
        self.level_root = level_root
        self.tree1: nn.Module
        self.tree2: nn.Module
        if depth == 1:
            self.tree1 = BasicBlock(cin, cout, stride)
            self.tree2 = BasicBlock(cout, cout, 1)
            self.root = Root(root_dim, cout)
        else:
            self.tree1 = Tree(depth - 1, cin, cout, stride)
            self.tree2 = Tree(depth - 1, cout, cout, root_dim=root_dim + cout)
        self.downsample = nn.MaxPool2d(stride, stride=stride) if stride > 1 else None
        # The projected residual only feeds the first block of a depth-1 tree (see module docstring).
        self.project = (
            nn.Sequential(nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout))
            if cin != cout and depth == 1
            else None
        )

    def forward(self, x: torch.Tensor, children: list[torch.Tensor] | None = None) -> torch.Tensor:
        children = [] if children is None else children
        bottom = self.downsample(x) if self.downsample is not None else x
        if self.level_root:
            children.append(bottom)
        if self.depth == 1:
            residual = self.project(bottom) if self.project is not None else bottom
            x1 = self.tree1(x, residual)
            x2 = self.tree2(x1)
            out: torch.Tensor = self.root([x2, x1, *children])
            return out
        x1 = self.tree1(x)
        children.append(x1)
        deep: torch.Tensor = self.tree2(x1, children=children)
        return deep


class DLA34(nn.Module):
    """DLA-34 body: (B, 3, H, W) image -> 7 feature maps at strides 1, 2, 4, ..., 64."""

    def __init__(self, channels: Sequence[int], levels: Sequence[int] = DLA34_LEVELS) -> None:
        super().__init__()
        if len(channels) != 7 or len(levels) != 7:
            raise ValueError(f"DLA-34 needs 7 channel counts and 7 depths, got {channels}, {levels}")
        ch = list(channels)
        self.stem = nn.Sequential(
            nn.Conv2d(3, ch[0], 7, padding=3, bias=False), nn.BatchNorm2d(ch[0]), nn.ReLU(inplace=True)
        )
        self.level0 = self._conv_level(ch[0], ch[0], levels[0], 1)
        self.level1 = self._conv_level(ch[0], ch[1], levels[1], 2)
        self.level2 = Tree(levels[2], ch[1], ch[2], 2, level_root=False)
        self.level3 = Tree(levels[3], ch[2], ch[3], 2, level_root=True)
        self.level4 = Tree(levels[4], ch[3], ch[4], 2, level_root=True)
        self.level5 = Tree(levels[5], ch[4], ch[5], 2, level_root=True)
        self.level6 = Tree(levels[6], ch[5], ch[6], 2, level_root=True)

    @staticmethod
    def _conv_level(cin: int, cout: int, convs: int, stride: int) -> nn.Sequential:
        mods: list[nn.Module] = []
        for i in range(convs):
            mods.extend(_conv_bn_relu(cin if i == 0 else cout, cout, 3, stride if i == 0 else 1))
        return nn.Sequential(*mods)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        outs = []
        for i in range(7):
            x = getattr(self, f"level{i}")(x)
            outs.append(x)
        return outs


def _bilinear_upsampling_weights(up: nn.ConvTranspose2d) -> None:
    """Fill a depthwise transposed conv with a separable bilinear interpolation kernel."""
    k = up.weight.shape[-1]
    f = math.ceil(k / 2)
    centre = (2 * f - 1 - f % 2) / (2.0 * f)
    r = 1 - torch.abs(torch.arange(k, dtype=torch.float64) / f - centre)
    with torch.no_grad():
        up.weight.copy_((r[:, None] * r[None, :]).to(up.weight.dtype).expand_as(up.weight))


class IDAUp(nn.Module):
    """One iterative deep aggregation stage.

    Inputs (fine to coarse) are projected to ``cout`` channels (1x1 conv, unless they already have
    it), upsampled to the finest input's resolution (depthwise transposed conv, bilinear init) and
    merged left to right by 3x3 conv nodes. Returns the last node and the list of all node outputs.
    """

    def __init__(self, cout: int, cins: Sequence[int], factors: Sequence[int]) -> None:
        super().__init__()
        self.proj = nn.ModuleList(
            [nn.Identity() if c == cout else _conv_bn_relu(c, cout, 1) for c in cins]
        )
        ups: list[nn.Module] = []
        for f in factors:
            if f == 1:
                ups.append(nn.Identity())
                continue
            up = nn.ConvTranspose2d(cout, cout, 2 * f, stride=f, padding=f // 2, groups=cout, bias=False)
            _bilinear_upsampling_weights(up)
            ups.append(up)
        self.up = nn.ModuleList(ups)
        self.nodes = nn.ModuleList([_conv_bn_relu(2 * cout, cout, 3) for _ in range(len(cins) - 1)])

    def forward(self, layers: Sequence[torch.Tensor]) -> tuple[torch.Tensor, list[torch.Tensor]]:
        if len(layers) != len(self.proj):
            raise ValueError(f"IDAUp expects {len(self.proj)} inputs, got {len(layers)}")
        feats = [up(proj(t)) for t, proj, up in zip(layers, self.proj, self.up, strict=True)]
        x = feats[0]
        nodes = []
        for node, f in zip(self.nodes, feats[1:], strict=True):
            x = node(torch.cat([x, f], 1))
            nodes.append(x)
        return x, nodes


class DLAUp(nn.Module):
    """Coarse-to-fine IDA-up over n feature maps (fine to coarse, strides doubling).

    Stage i aggregates the (i + 2) coarsest maps -- the raw map at its own scale plus the node
    outputs of stage i - 1 -- at the scale of the finest of them. Returns the coarsest raw map
    followed by each stage's output: ``num_outputs`` (default n) maps, coarse to fine; stages for
    finer outputs than that are not built.
    """

    def __init__(self, channels: Sequence[int], num_outputs: int | None = None) -> None:
        super().__init__()
        n = len(channels)
        num_outputs = n if num_outputs is None else num_outputs
        if not 1 <= num_outputs <= n:
            raise ValueError(f"DLAUp can give 1..{n} outputs, asked for {num_outputs}")
        cins = list(channels)
        scales = [2**i for i in range(n)]
        stages = []
        for i in range(num_outputs - 1):
            j = n - 2 - i  # the finest input of this stage
            stages.append(IDAUp(channels[j], cins[j:], [s // scales[j] for s in scales[j:]]))
            # Every coarser input of the next stage is now a node output at scale j.
            scales[j + 1 :] = [scales[j]] * (n - j - 1)
            cins[j + 1 :] = [channels[j]] * (n - j - 1)
        self.stages = nn.ModuleList(stages)

    def forward(self, layers: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        layers = list(layers)
        pyramid = [layers[-1]]
        for i, stage in enumerate(self.stages):
            x, nodes = stage(layers[-i - 2 :])
            layers[-i - 1 :] = nodes
            pyramid.append(x)
        return pyramid


class DLAUpBackbone(nn.Module):
    """Shared stereo feature extractor: (B, 3, H, W) normalised images -> maps, coarse to fine.

    Output ``l`` (l = 0 .. num_levels - 1, at most 6) has stride ``2 ** (6 - l)`` and
    ``pyramid_channels[l]`` channels (width 1.0: 512, 512, 256, 128, 64, 32). Aggregation stages
    for levels finer than ``num_levels`` are not built (they would be parameters without a
    gradient). H and W must be multiples of 64.
    """

    def __init__(
        self,
        width: float = 1.0,
        tree_levels: Sequence[int] = DLA34_LEVELS,
        min_channels: int = 4,
        num_levels: int = 6,
    ) -> None:
        super().__init__()
        channels = [scale_channels(c, width, min_channels) for c in DLA34_CHANNELS]
        self.dla = DLA34(channels, tree_levels)
        self.up = DLAUp(channels[1:], num_levels)  # the stride-1 level only feeds the next one
        self.pyramid_channels: tuple[int, ...] = tuple(channels[1:][::-1][:num_levels])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        if x.shape[-1] % 64 or x.shape[-2] % 64:
            raise ValueError(f"image size {tuple(x.shape[-2:])} is not a multiple of 64 (pad it first)")
        pyramid: list[torch.Tensor] = self.up(self.dla(x)[1:])
        return pyramid
