"""HD3's density decoder (the "HDA" decoder) for one pyramid level.

Body: two pre-activation residual blocks and a 1x1 root over the concatenation of their outputs
(BN-ReLU-conv), with ``hidden`` channels (128 at width 1.0). Heads, each BN-ReLU first:
a 1x1 conv to K match-density logits, and (except at the finest level) a 4x4 stride-2 transposed
conv to the density embedding E^l that the same decoder chain reads at the next, finer level.

Shape glossary: B batch, Cin input channels, h x w the level; K bins; E embedding channels.
"""

from __future__ import annotations

import torch
from torch import nn


class PreActBlock(nn.Module):
    """Pre-activation basic block: [BN-ReLU]-conv3x3-BN-ReLU-conv3x3 plus a shortcut.

    With ``normalize=False`` the input is used as is (no leading BN-ReLU): HD3's first block reads
    the raw concatenation of cost volume, features, embedding and disparity. When the channel count
    changes, the shortcut is a 1x1 conv of the (pre-activated) input.
    """

    def __init__(self, cin: int, cout: int, normalize: bool = True) -> None:
        super().__init__()
        self.bn1 = nn.BatchNorm2d(cin) if normalize else None
        self.conv1 = nn.Conv2d(cin, cout, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1, bias=False)
        self.shortcut = nn.Conv2d(cin, cout, 1, bias=False) if cin != cout else None
        self.relu = nn.ReLU(inplace=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        act = self.relu(self.bn1(x)) if self.bn1 is not None else x
        skip = self.shortcut(act) if self.shortcut is not None else x
        out = self.conv2(self.relu(self.bn2(self.conv1(act))))
        return out + skip


class HDABody(nn.Module):
    """Two pre-activation blocks and a BN-ReLU-1x1 root over both outputs: (B, Cin) -> (B, hidden)."""

    def __init__(self, cin: int, hidden: int) -> None:
        super().__init__()
        self.block1 = PreActBlock(cin, hidden, normalize=False)
        self.block2 = PreActBlock(hidden, hidden, normalize=True)
        self.root = nn.Sequential(
            nn.BatchNorm2d(2 * hidden), nn.ReLU(), nn.Conv2d(2 * hidden, hidden, 1, bias=False)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y1 = self.block1(x)
        y2 = self.block2(y1)
        out: torch.Tensor = self.root(torch.cat([y1, y2], 1))
        return out


class DensityDecoder(nn.Module):
    """One level's decoder: (B, Cin, h, w) -> logits (B, K, h, w), embedding (B, E, 2h, 2w) or None."""

    def __init__(self, cin: int, num_bins: int, embed_channels: int, hidden: int = 128) -> None:
        super().__init__()
        self.body = HDABody(cin, hidden)
        self.density_head = nn.Sequential(
            nn.BatchNorm2d(hidden), nn.ReLU(), nn.Conv2d(hidden, num_bins, 1, bias=True)
        )
        self.embed_head = (
            nn.Sequential(
                nn.BatchNorm2d(hidden),
                nn.ReLU(),
                nn.ConvTranspose2d(hidden, embed_channels, 4, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(embed_channels),
                nn.ReLU(),
            )
            if embed_channels > 0
            else None
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        hidden = self.body(x)
        logits = self.density_head(hidden)
        embedding = self.embed_head(hidden) if self.embed_head is not None else None
        return logits, embedding
