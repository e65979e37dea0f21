"""Export clouds as a KITTI object folder that OpenPCDet and mmdetection3d train on unchanged.

::

    OUT/
      ImageSets/{train,val,trainval}.txt (+ test.txt)   the clouds store's splits
      training/velodyne/NNNNNN.bin    float32 (x, y, z, confidence), Velodyne frame (via the frame's own
                                      R0_rect and Tr_velo_to_cam), foreground + ground points only
      training/planes/NNNNNN.txt      the fitted ground plane (rect frame, KITTI planes format)
      training/{calib,label_2,image_2}/NNNNNN.*   taken from the source KITTI root (hard-linked,
                                      symbolic-linked or copied; ``files``)
      testing/{velodyne,planes,calib,image_2}/...    for a test split

The clouds are in the rect frame; the Velodyne frame is ``x_velo = inv(R0_rect Tr_velo_to_cam) x_rect``
(:func:`pipeline.geometry.frames.rect_to_velo`), so a reader that applies the frame's calibration gets
the rect-frame cloud back within float32 precision. The whole folder is written to a temporary path
and renamed into place.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.geometry.frames import rect_to_velo
from pipeline.kitti.calib import Calibration
from pipeline.kitti.layout import SPLIT_DIRS, KittiRoot, write_split
from pipeline.kitti.planes import write_plane
from pipeline.kitti.velodyne import write_velodyne
from pipeline.store import CLOUDS, FRAMES, StoreError, StoreReader, writer_dir

FILE_MODES = ("hardlink", "symlink", "copy")


def cloud_to_velodyne(values: np.ndarray, calib: Calibration) -> np.ndarray:
    """(M, 4) rect-frame cloud (x, y, z m + 4th channel) -> (M, 4) float32 Velodyne-frame records."""
    v = np.asarray(values)
    out = np.empty((len(v), 4), np.float32)
    out[:, :3] = rect_to_velo(v[:, :3].astype(np.float64), calib) if len(v) else np.zeros((0, 3))
    out[:, 3] = v[:, 3]
    return out


def _place(src: Path, dst: Path, mode: str) -> None:
    if not src.is_file():
        raise FileNotFoundError(f"{src}: missing in the source KITTI root (needed for {dst.name})")
    if mode == "hardlink":
        try:
            os.link(src, dst)
            return
        except OSError:
            pass  # another file system: copy instead
    elif mode == "symlink":
        dst.symlink_to(src.resolve())
        return
    shutil.copy2(src, dst)


def export_clouds(clouds: str | Path, frames: str | Path, kitti_root: str | Path, out: str | Path,
                  files: str = "hardlink") -> dict[str, Any]:  # fmt: skip
    """Write the clouds store ``clouds`` (frames and calibration from ``frames``, calib/label_2/image_2
    files from ``kitti_root``) as a KITTI folder at ``out``; returns frame and point counts per split."""
    if files not in FILE_MODES:
        raise ValueError(f"export files must be one of {FILE_MODES}, got {files!r}")
    cstore = StoreReader(clouds, CLOUDS)
    fstore = StoreReader(frames, FRAMES)
    src = KittiRoot(kitti_root)
    summary: dict[str, Any] = {}
    with writer_dir(out) as tmp:
        dst = KittiRoot(tmp)
        for split in cstore.splits:
            cs, fs = cstore.split(split), fstore.split(split)
            if cs.frame_ids != fs.frame_ids:
                raise StoreError(f"{clouds}: split {split!r} frames differ from those of {frames}")
            subset = SPLIT_DIRS[split]
            names = ["velodyne", "planes", "calib", "image_2"] + (["label_2"] if subset == "training" else [])
            for name in names:
                (tmp / subset / name).mkdir(parents=True, exist_ok=True)
            (tmp / "ImageSets").mkdir(parents=True, exist_ok=True)
            write_split(dst.split_file(split), cs.frame_ids)
            points = 0
            for i, frame in enumerate(cs.frame_ids):
                calib = Calibration.from_array(fs.frame("calib", i))
                values = cs.ragged("points", i, "values")
                write_velodyne(dst.velodyne(split, frame), cloud_to_velodyne(values, calib))
                write_plane(dst.plane(split, frame), cs.frame("plane", i))
                _place(src.calib(split, frame), dst.calib(split, frame), files)
                _place(src.image_2(split, frame), dst.image_2(split, frame), files)
                if subset == "training":
                    _place(src.label_2(split, frame), dst.label_2(split, frame), files)
                points += len(values)
            summary[split] = {"frames": len(cs.frame_ids), "points": points}
        if "train" in cstore.splits and "val" in cstore.splits:
            write_split(dst.split_file("trainval"), cstore.split_ids["train"] + cstore.split_ids["val"])
    return summary
