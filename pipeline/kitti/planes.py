"""KITTI ground planes (``planes/NNNNNN.txt``): a plane ``a x + b y + c z + d = 0`` in the rect frame.

File layout (as distributed with AVOD/MonoPSR)::

    # Matrix
    WIDTH 4
    HEIGHT 1
    a b c d

The normal is stored pointing up (``b`` < 0 since y points down); readers normalise it to unit
length and flip it so that ``b <= 0``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.kitti.errors import KittiFormatError


def parse_plane(text: str, source: str) -> np.ndarray:
    """Parse plane text -> (4,) float64 ``(a, b, c, d)`` with unit normal pointing up (b <= 0)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    data = [ln for ln in lines if not ln.upper().startswith(("WIDTH", "HEIGHT"))]
    if len(data) != 1:
        raise KittiFormatError(source, f"expected one line of 4 plane coefficients, found {len(data)} lines")
    try:
        coeffs = np.array([float(t) for t in data[0].split()], dtype=np.float64)
    except ValueError as exc:
        raise KittiFormatError(source, f"non-numeric plane coefficient: {exc}") from None
    if coeffs.size != 4:
        raise KittiFormatError(source, f"plane has {coeffs.size} coefficients, expected 4")
    norm = np.linalg.norm(coeffs[:3])
    if not np.isfinite(norm) or norm == 0:
        raise KittiFormatError(source, "plane normal is zero or non-finite")
    coeffs /= norm
    if coeffs[1] > 0:
        coeffs = -coeffs
    return coeffs


def read_plane(path: str | Path) -> np.ndarray:
    """Read a plane file -> (4,) float64, see :func:`parse_plane`."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise KittiFormatError(path, "file not found") from None
    return parse_plane(text, str(path))


def write_plane(path: str | Path, plane: np.ndarray) -> None:
    """Write a (4,) plane ``(a, b, c, d)`` (rect frame, metres) in the KITTI planes format."""
    p = np.asarray(plane, dtype=np.float64).ravel()
    if p.size != 4:
        raise ValueError(f"plane must have 4 coefficients, got {p.size}")
    Path(path).write_text("# Matrix\nWIDTH 4\nHEIGHT 1\n" + " ".join(f"{v:.6e}" for v in p) + "\n")
