"""KITTI test-server submission: validate a folder of result files and pack it into a zip archive.

The object benchmark expects one result file per test image, named ``000000.txt`` .. ``007517.txt``, in
the label format with a 16th field, the score (:mod:`pipeline.kitti.labels`), all at the root of one zip
archive ("store your results (only the results of the test set) in its root folder", devkit readme).
An image without detections gets an empty file.

:func:`validate_results` reads every file and raises :class:`~pipeline.kitti.errors.KittiFormatError`
naming the frame and the file at the first defect:

* the folder holds exactly the split's frames: no missing file, no file of a frame outside the split
  (``expected_frames``: 7,518 for KITTI's testing split, :data:`KITTI_TEST_FRAMES`);
* every line has 16 fields, a known class (:data:`SUBMIT_CLASSES`: KITTI's classes but ``DontCare``),
  numeric and finite values (no NaN or infinity), the score included;
* the 2D box has positive width and height and lies inside the image: ``-tol <= left < right <= W - 1 +
  tol`` and ``-tol <= top < bottom <= H - 1 + tol`` with ``tol`` = :data:`CLIP_TOLERANCE_PX` (1 px).
  KITTI labels use pixel-index coordinates 0 .. W-1; a detector clipping to the continuous border 0 .. W
  lands up to 1 px beyond, and the two-decimal format rounds by 0.005 px. Boxes beyond that were not
  clipped at all (the server ignores what it cannot see, but such boxes mean a projection bug);
* the 3D box has positive height, width and length (metres).

:func:`write_submission` validates, then writes the archive to a temporary file beside ``out`` and renames
it into place, so a failed run never leaves a partial archive. The archive is deterministic (sorted names,
fixed timestamps), so the same results give the same bytes and the same DVC hash.
"""

from __future__ import annotations

import math
import zipfile
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.kitti.errors import KittiFormatError
from pipeline.kitti.labels import CLASSES, read_labels
from pipeline.store import staged_file

KITTI_TEST_FRAMES = 7518  # images of KITTI object's testing split
CLIP_TOLERANCE_PX = 1.0  # see the module docstring
SUBMIT_CLASSES = tuple(c for c in CLASSES if c != "DontCare")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest zip timestamp: archives do not depend on the clock


@dataclass
class SubmissionSummary:
    """What a validated result folder holds: frames, detections per class, frames without detections."""

    frames: int
    detections: dict[str, int] = field(default_factory=dict)
    empty_frames: int = 0

    def as_dict(self) -> dict[str, object]:
        return {"frames": self.frames, "detections": dict(self.detections), "empty_frames": self.empty_frames,
                "total_detections": int(sum(self.detections.values()))}  # fmt: skip


def result_path(result_dir: str | Path, frame: str) -> Path:
    """The result file of ``frame`` (a 6-digit id) in ``result_dir``."""
    return Path(result_dir) / f"{frame}.txt"


def _check_file_set(result_dir: Path, frame_ids: Sequence[str], expected_frames: int | None) -> None:
    if not result_dir.is_dir():
        raise KittiFormatError(result_dir, "result folder not found (did stage detect / evaluate run on test?)")
    if expected_frames is not None and len(frame_ids) != expected_frames:
        raise KittiFormatError(result_dir, f"the test split lists {len(frame_ids)} frames, the server expects "
                                           f"{expected_frames}")  # fmt: skip
    wanted = set(frame_ids)
    for frame in frame_ids:
        if not result_path(result_dir, frame).is_file():
            raise KittiFormatError(result_path(result_dir, frame), "result file missing (write an empty file for a "
                                   "frame without detections)", frame=frame)  # fmt: skip
    extra = sorted(p.name for p in result_dir.iterdir() if p.stem not in wanted or p.suffix != ".txt")
    if extra:
        raise KittiFormatError(result_dir / extra[0], f"not a result file of the test split ({len(extra)} such "
                                                      f"entries in {result_dir})")  # fmt: skip
    n_files = sum(1 for p in result_dir.iterdir() if p.suffix == ".txt")
    if n_files != len(frame_ids):  # cannot differ after the checks above; kept as the stated invariant
        raise KittiFormatError(result_dir, f"{n_files} result files for {len(frame_ids)} frames")


def _check_boxes(path: Path, frame: str, bbox: np.ndarray, dims: np.ndarray, image_shape: tuple[int, int],
                 tol: float) -> None:  # fmt: skip
    h, w = image_shape
    for i, (left, top, right, bottom) in enumerate(bbox.astype(np.float64)):
        line = i + 1
        if not (right > left and bottom > top):
            raise KittiFormatError(path, f"line {line}: 2D box ({left:.2f}, {top:.2f}, {right:.2f}, {bottom:.2f}) "
                                         "has no positive width and height", frame=frame)  # fmt: skip
        if left < -tol or top < -tol or right > w - 1 + tol or bottom > h - 1 + tol:
            raise KittiFormatError(path, f"line {line}: 2D box ({left:.2f}, {top:.2f}, {right:.2f}, {bottom:.2f}) "
                                         f"leaves the {w}x{h} image by more than {tol} px", frame=frame)  # fmt: skip
    bad = np.flatnonzero(~(dims > 0).all(axis=1))
    if len(bad):
        raise KittiFormatError(path, f"line {int(bad[0]) + 1}: 3D box size (h, w, l) "
                                     f"{tuple(float(v) for v in dims[bad[0]])} is not positive", frame=frame)  # fmt: skip


def validate_results(result_dir: str | Path, frame_ids: Sequence[str], image_shapes: Mapping[str, tuple[int, int]],
                     expected_frames: int | None = None, tolerance: float = CLIP_TOLERANCE_PX) -> SubmissionSummary:  # fmt: skip
    """Check the result files of ``frame_ids`` in ``result_dir`` (see the module docstring).

    ``image_shapes``: (H, W) pixels of each frame's left image. Raises :class:`KittiFormatError` naming the
    frame and the file at the first defect; returns what the folder holds.
    """
    if not math.isfinite(tolerance) or tolerance < 0:
        raise ValueError(f"tolerance must be a non-negative number of pixels, got {tolerance}")
    result_dir = Path(result_dir)
    _check_file_set(result_dir, frame_ids, expected_frames)
    counts: Counter[str] = Counter()
    empty = 0
    for frame in frame_ids:
        path = result_path(result_dir, frame)
        try:
            labels = read_labels(path, with_score=True)
        except KittiFormatError as exc:
            raise KittiFormatError(exc.path, exc.problem, frame=frame) from None
        unknown = [i for i, t in enumerate(labels.type) if t not in SUBMIT_CLASSES]
        if unknown:
            raise KittiFormatError(path, f"line {unknown[0] + 1}: class {str(labels.type[unknown[0]])!r} is not submitted "
                                         f"(one of {', '.join(SUBMIT_CLASSES)})", frame=frame)  # fmt: skip
        if frame not in image_shapes:
            raise KittiFormatError(path, "no image size known for this frame", frame=frame)
        _check_boxes(path, frame, labels.bbox, labels.dimensions, image_shapes[frame], tolerance)
        counts.update(str(t) for t in labels.type)
        empty += len(labels) == 0
    return SubmissionSummary(frames=len(frame_ids), detections={c: counts[c] for c in sorted(counts)},
                             empty_frames=empty)  # fmt: skip


def write_submission(result_dir: str | Path, out: str | Path, frame_ids: Sequence[str],
                     image_shapes: Mapping[str, tuple[int, int]], expected_frames: int | None = None,
                     tolerance: float = CLIP_TOLERANCE_PX) -> SubmissionSummary:  # fmt: skip
    """Validate ``result_dir`` and write the zip archive ``out`` (result files at its root, sorted).

    Nothing is written when validation fails; an existing ``out`` is replaced only by a complete archive.
    """
    summary = validate_results(result_dir, frame_ids, image_shapes, expected_frames, tolerance)
    with staged_file(out) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for frame in sorted(frame_ids):
            info = zipfile.ZipInfo(f"{frame}.txt", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, result_path(result_dir, frame).read_bytes())
    return summary
