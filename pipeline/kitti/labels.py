"""KITTI object labels (``label_2/NNNNNN.txt``) and result files: the :class:`Labels` table and its I/O.

One object per line, 15 whitespace-separated fields (16 for results, the last being the score):

=====  ==============  =====================================================================
index  field           meaning
=====  ==============  =====================================================================
0      type            Car, Van, Truck, Pedestrian, Person_sitting, Cyclist, Tram, Misc, DontCare
1      truncated       float in [0, 1]: fraction of the object outside the image
2      occluded        int 0 visible, 1 partly occluded, 2 largely occluded, 3 unknown
3      alpha           observation angle, rad, [-pi, pi]
4-7    bbox            2D box in the left colour image: left, top, right, bottom (pixels)
8-10   dimensions      height, width, length (metres)
11-13  location        bottom centre x, y, z in the rect camera frame (metres)
14     rotation_y      rotation about the camera y axis, rad, [-pi, pi]
15     score           detection confidence (result files only; higher is better)
=====  ==============  =====================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.kitti.errors import KittiFormatError

LABEL_FIELDS = (
    "type", "truncated", "occluded", "alpha",
    "bbox_left", "bbox_top", "bbox_right", "bbox_bottom",
    "height", "width", "length", "x", "y", "z", "rotation_y",
)  # fmt: skip
CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram", "Misc", "DontCare")
CLASS_INDEX = {name: i for i, name in enumerate(CLASSES)}


@dataclass
class Labels:
    """The objects of one frame as columns; N objects.

    ``type`` (N,) str; ``truncated`` (N,) float32; ``occluded`` (N,) int8; ``alpha`` (N,) float32 rad;
    ``bbox`` (N, 4) float32 pixels (left, top, right, bottom); ``dimensions`` (N, 3) float32 metres
    (h, w, l); ``location`` (N, 3) float32 rect-frame metres (bottom centre); ``rotation_y`` (N,)
    float32 rad; ``score`` (N,) float32 or None for ground-truth labels.
    """

    type: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U16"))
    truncated: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    occluded: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    alpha: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    bbox: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    dimensions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    location: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    rotation_y: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    score: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.type = np.asarray(self.type, dtype="<U16").reshape(-1)
        n = len(self.type)
        self.truncated = np.asarray(self.truncated, np.float32).reshape(n)
        self.occluded = np.asarray(self.occluded, np.int8).reshape(n)
        self.alpha = np.asarray(self.alpha, np.float32).reshape(n)
        self.bbox = np.asarray(self.bbox, np.float32).reshape(n, 4)
        self.dimensions = np.asarray(self.dimensions, np.float32).reshape(n, 3)
        self.location = np.asarray(self.location, np.float32).reshape(n, 3)
        self.rotation_y = np.asarray(self.rotation_y, np.float32).reshape(n)
        if self.score is not None:
            self.score = np.asarray(self.score, np.float32).reshape(n)

    def __len__(self) -> int:
        return len(self.type)

    def boxes(self) -> np.ndarray:
        """(N, 7) float64 camera boxes ``(h, w, l, x, y, z, ry)`` (see :mod:`pipeline.geometry.boxes`)."""
        return np.column_stack([self.dimensions, self.location, self.rotation_y]).astype(np.float64)

    def select(self, index: np.ndarray) -> Labels:
        """A new table with the rows picked by a boolean mask or an integer index array."""
        return Labels(
            type=self.type[index], truncated=self.truncated[index], occluded=self.occluded[index],
            alpha=self.alpha[index], bbox=self.bbox[index], dimensions=self.dimensions[index],
            location=self.location[index], rotation_y=self.rotation_y[index],
            score=None if self.score is None else self.score[index],
        )  # fmt: skip

    def numeric(self) -> np.ndarray:
        """(N, 14) float32 of fields 1..14 in file order (``score`` excluded)."""
        return np.column_stack(
            [self.truncated, self.occluded.astype(np.float32), self.alpha, self.bbox,
             self.dimensions, self.location, self.rotation_y]
        ).astype(np.float32).reshape(len(self), 14)  # fmt: skip

    @classmethod
    def from_numeric(cls, types: np.ndarray, numeric: np.ndarray, score: np.ndarray | None = None) -> Labels:
        """Inverse of :meth:`numeric`: ``types`` (N,) str and ``numeric`` (N, 14)."""
        v = np.asarray(numeric, np.float32).reshape(-1, 14)
        return cls(
            type=types, truncated=v[:, 0], occluded=np.rint(v[:, 1]).astype(np.int8), alpha=v[:, 2],
            bbox=v[:, 3:7], dimensions=v[:, 7:10], location=v[:, 10:13], rotation_y=v[:, 13], score=score,
        )  # fmt: skip


def parse_labels(text: str, source: str, with_score: bool | None = None) -> Labels:
    """Parse label text. ``with_score``: True requires 16 fields, False requires 15, None accepts either
    (but the same count on every line). Raises :class:`KittiFormatError` naming ``source`` and the line.
    """
    types: list[str] = []
    rows: list[list[float]] = []
    scores: list[float] = []
    n_fields: int | None = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        allowed = {True: (16,), False: (15,), None: (15, 16)}[with_score]
        if len(tokens) not in allowed:
            raise KittiFormatError(
                source, f"line {lineno} has {len(tokens)} fields, expected {' or '.join(map(str, allowed))}"
            )
        if n_fields is not None and len(tokens) != n_fields:
            raise KittiFormatError(source, f"line {lineno} has {len(tokens)} fields, earlier lines {n_fields}")
        n_fields = len(tokens)
        if tokens[0] not in CLASSES:
            raise KittiFormatError(source, f"line {lineno}: unknown object type {tokens[0]!r}")
        try:
            values = [float(t) for t in tokens[1:]]
        except ValueError as exc:
            raise KittiFormatError(source, f"line {lineno} has a non-numeric field: {exc}") from None
        if not all(np.isfinite(values)):
            raise KittiFormatError(source, f"line {lineno} has a non-finite field")
        types.append(tokens[0])
        rows.append(values[:14])
        if n_fields == 16:
            scores.append(values[14])
    numeric = np.array(rows, dtype=np.float32).reshape(-1, 14)
    score = np.array(scores, dtype=np.float32) if n_fields == 16 else None
    if with_score and score is None:
        score = np.zeros(0, np.float32)
    return Labels.from_numeric(np.array(types, dtype="<U16"), numeric, score)


def read_labels(path: str | Path, with_score: bool | None = False) -> Labels:
    """Read a label file (``with_score=False``) or a result file (``True``); see :func:`parse_labels`."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise KittiFormatError(path, "file not found") from None
    except UnicodeDecodeError:
        raise KittiFormatError(path, "not a text file") from None
    return parse_labels(text, str(path), with_score)


def format_labels(labels: Labels) -> str:
    """KITTI text: 15 fields per line, plus the score when ``labels.score`` is set (results)."""
    lines = []
    num = labels.numeric()
    for i in range(len(labels)):
        v = num[i]
        parts = [
            str(labels.type[i]), f"{v[0]:.2f}", f"{int(round(v[1]))}", f"{v[2]:.2f}",
            *(f"{x:.2f}" for x in v[3:7]), *(f"{x:.2f}" for x in v[7:13]), f"{v[13]:.2f}",
        ]  # fmt: skip
        if labels.score is not None:
            parts.append(f"{labels.score[i]:.4f}")
        lines.append(" ".join(parts))
    return "".join(line + "\n" for line in lines)


def write_labels(path: str | Path, labels: Labels) -> None:
    """Write a label file (or a result file when ``labels.score`` is set)."""
    Path(path).write_text(format_labels(labels))


def labels_to_columns(labels: Labels) -> dict[str, np.ndarray]:
    """Labels -> the ragged ``labels`` columns of stores (``pipeline.store.LABEL_COLUMNS``).

    ``values`` (M, 14) float32 fields 1..14 and ``type`` (M,) uint8 class index into ``CLASSES``.
    """
    return {"values": labels.numeric(), "type": np.array([CLASS_INDEX[t] for t in labels.type], np.uint8)}


def columns_to_labels(values: np.ndarray, types: np.ndarray) -> Labels:
    """Inverse of :func:`labels_to_columns`."""
    names = np.array([CLASSES[int(t)] for t in types], dtype="<U16")
    return Labels.from_numeric(names, values)
