"""RPN training targets: point-wise foreground labels with PointRCNN's ignore band, and box targets.

Points (N, 3) rect frame metres; GT boxes (G, 7) camera boxes (:mod:`pipeline.geometry.boxes`).
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.boxes import points_in_boxes


def enlarge_boxes(boxes: np.ndarray, extra: float) -> np.ndarray:
    """(G, 7) camera boxes grown by ``extra`` metres on every side: h, w, l += 2 extra, bottom y += extra."""
    b = np.array(boxes, np.float64, copy=True).reshape(-1, 7)
    b[:, 0:3] += 2 * extra
    b[:, 4] += extra
    return b


def rpn_point_labels(points: np.ndarray, boxes: np.ndarray, box_class: np.ndarray, num_classes: int,
                     extra: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Per-point targets: ``cls`` (N, K) float32 one-hot of the box's class (0 for background),
    ``weight`` (N,) float32 (0 in the ignore band: inside the box grown by ``extra`` but not in the box)
    and ``box_index`` (N,) int64, the GT box a foreground point is inside (-1 for none; the first box
    when boxes overlap).
    """
    n = len(points)
    cls = np.zeros((n, num_classes), np.float32)
    weight = np.ones(n, np.float32)
    index = np.full(n, -1, np.int64)
    if len(boxes) == 0 or n == 0:
        return cls, weight, index
    inside = points_in_boxes(points[:, :3], boxes)  # (N, G)
    band = points_in_boxes(points[:, :3], enlarge_boxes(boxes, extra))
    fg = inside.any(axis=1)
    index[fg] = inside[fg].argmax(axis=1)
    cls[np.flatnonzero(fg), np.asarray(box_class)[index[fg]]] = 1.0
    weight[band.any(axis=1) & ~fg] = 0.0
    return cls, weight, index
