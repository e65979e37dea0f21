"""PointRCNN's bin-based box coding: targets of a box relative to a reference point, and decoding.

Boxes here are camera boxes (N, 7) ``(h, w, l, x, y, z, ry)`` of :mod:`pipeline.geometry.boxes`
(bottom centre, rect frame, metres / radians). The coder works on the *gravity* centre
``(x, y - h / 2, z)``, as PointRCNN does.

Layout of a regression vector (``layout(...)``) with ``nb = 2 * loc_scope / loc_bin_size`` location
bins per axis and ``nh`` heading bins: ``[x_bin (nb), z_bin (nb), x_res (nb), z_res (nb),
heading_bin (nh), heading_res (nh), size (3), y (1)]`` (RPN: 12, 12, 12, 12, 12, 12, 3, 1 = 76).

* x / z: the offset from the reference point to the centre is shifted by ``+loc_scope``, clamped to
  ``[0, 2 loc_scope - 1e-3]``, binned with ``loc_bin_size``; the residual to the bin centre is divided
  by the bin size (in [-0.5, 0.5)).
* y: the plain offset of the gravity centre (metres).
* heading, full circle (RPN): ``ry mod 2 pi`` shifted by half a bin, ``nh`` bins over 2 pi (bin k
  centred at ``k 2 pi / nh``); residual divided by half a bin.
* heading, fine (RCNN, ``fine=True``): ``ry`` folded to (-pi/2, pi/2] (a box is symmetric under a
  half turn for IoU), shifted by pi/4, clamped into the quarter circle and binned over [-pi/4, pi/4].
* size: ``(hwl - mean) / mean`` against the class mean size.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class BinLayout:
    """Slices of the regression vector for ``loc_scope``, ``loc_bin_size`` and ``num_head_bin``."""

    loc_scope: float
    loc_bin_size: float
    num_head_bin: int
    fine_heading: bool = False

    @property
    def num_loc_bins(self) -> int:
        return int(round(2 * self.loc_scope / self.loc_bin_size))

    @property
    def size(self) -> int:
        return 4 * self.num_loc_bins + 2 * self.num_head_bin + 4

    def slices(self) -> dict[str, slice]:
        nb, nh = self.num_loc_bins, self.num_head_bin
        starts = {"x_bin": 0, "z_bin": nb, "x_res": 2 * nb, "z_res": 3 * nb, "ry_bin": 4 * nb,
                  "ry_res": 4 * nb + nh, "size": 4 * nb + 2 * nh, "y": 4 * nb + 2 * nh + 3}  # fmt: skip
        widths = {"x_bin": nb, "z_bin": nb, "x_res": nb, "z_res": nb, "ry_bin": nh, "ry_res": nh, "size": 3, "y": 1}
        return {k: slice(s, s + widths[k]) for k, s in starts.items()}

    @property
    def angle_per_bin(self) -> float:
        return (torch.pi / 2 if self.fine_heading else 2 * torch.pi) / self.num_head_bin


def encode(boxes: torch.Tensor, ref: torch.Tensor, mean_size: torch.Tensor, lay: BinLayout) -> dict[str, torch.Tensor]:
    """Targets of (P, 7) camera boxes relative to (P, 3) reference points, (P, 3) mean sizes (h, w, l).

    Returns ``x_bin, z_bin, ry_bin`` (P,) int64, ``x_res, z_res, ry_res`` (P,) normalised residuals,
    ``y`` (P,) metres and ``size`` (P, 3) relative size residuals.
    """
    h = boxes[:, 0]
    cx, cy, cz = boxes[:, 3], boxes[:, 4] - h / 2, boxes[:, 5]
    bs, scope, nb = lay.loc_bin_size, lay.loc_scope, lay.num_loc_bins
    out: dict[str, torch.Tensor] = {}
    for axis, c, r in (("x", cx, ref[:, 0]), ("z", cz, ref[:, 2])):
        shift = torch.clamp(c - r + scope, 0, 2 * scope - 1e-3)
        b = torch.clamp(torch.floor(shift / bs).long(), 0, nb - 1)
        out[f"{axis}_bin"] = b
        out[f"{axis}_res"] = (shift - (b.to(shift.dtype) * bs + bs / 2)) / bs
    out["y"] = cy - ref[:, 1]
    apb = lay.angle_per_bin
    ry = torch.remainder(boxes[:, 6], 2 * torch.pi)
    if lay.fine_heading:
        opposite = (ry > torch.pi * 0.5) & (ry < torch.pi * 1.5)
        ry = torch.where(opposite, torch.remainder(ry + torch.pi, 2 * torch.pi), ry)
        ry = torch.where(ry > torch.pi, ry - 2 * torch.pi, ry)  # (-pi/2, pi/2)
        shift = torch.clamp(ry + torch.pi / 4, 1e-3, torch.pi / 2 - 1e-3)
    else:
        shift = torch.remainder(ry + apb / 2, 2 * torch.pi)
    rb = torch.clamp(torch.floor(shift / apb).long(), 0, lay.num_head_bin - 1)
    out["ry_bin"] = rb
    out["ry_res"] = (shift - (rb.to(shift.dtype) * apb + apb / 2)) / (apb / 2)
    out["size"] = (boxes[:, :3] - mean_size) / mean_size
    return out


def decode(reg: torch.Tensor, ref: torch.Tensor, mean_size: torch.Tensor, lay: BinLayout) -> torch.Tensor:
    """(P, lay.size) regression vectors, (P, 3) reference points, (P, 3) mean sizes -> (P, 7) camera boxes.

    Takes the arg-max bin of x, z and heading and adds that bin's residual.
    """
    sl = lay.slices()
    bs, scope = lay.loc_bin_size, lay.loc_scope
    centre = []
    for axis, r in (("x", ref[:, 0]), ("z", ref[:, 2])):
        b = reg[:, sl[f"{axis}_bin"]].argmax(dim=1, keepdim=True)
        res = torch.gather(reg[:, sl[f"{axis}_res"]], 1, b).squeeze(1) * bs
        centre.append(b.squeeze(1).to(reg.dtype) * bs + bs / 2 + res - scope + r)
    cx, cz = centre
    cy = ref[:, 1] + reg[:, sl["y"]].squeeze(1)
    apb = lay.angle_per_bin
    rb = reg[:, sl["ry_bin"]].argmax(dim=1, keepdim=True)
    rres = torch.gather(reg[:, sl["ry_res"]], 1, rb).squeeze(1) * (apb / 2)
    if lay.fine_heading:
        ry = rb.squeeze(1).to(reg.dtype) * apb + apb / 2 + rres - torch.pi / 4
    else:
        ry = torch.remainder(rb.squeeze(1).to(reg.dtype) * apb + rres, 2 * torch.pi)
        ry = torch.where(ry > torch.pi, ry - 2 * torch.pi, ry)
    hwl = reg[:, sl["size"]] * mean_size + mean_size
    return torch.stack([hwl[:, 0], hwl[:, 1], hwl[:, 2], cx, cy + hwl[:, 0] / 2, cz, ry], dim=1)


def one_hot_vector(targets: dict[str, torch.Tensor], lay: BinLayout) -> torch.Tensor:
    """The regression vector that decodes exactly to the encoded box (large logits at the target bins)."""
    p = targets["y"].shape[0]
    out = torch.zeros(p, lay.size, dtype=targets["y"].dtype)
    sl = lay.slices()
    rows = torch.arange(p)
    for name in ("x", "z", "ry"):
        out[rows, sl[f"{name}_bin"].start + targets[f"{name}_bin"]] = 10.0
        out[rows, sl[f"{name}_res"].start + targets[f"{name}_bin"]] = targets[f"{name}_res"]
    out[:, sl["size"]] = targets["size"]
    out[:, sl["y"]] = targets["y"][:, None]
    return out
