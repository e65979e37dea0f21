"""The KITTI object directory layout and split lists (``ImageSets/*.txt``).

::

    ROOT/
      ImageSets/{train,val,trainval,test}.txt    one 6-digit frame id per line
      training/{image_2,image_3,velodyne,calib,label_2,planes,semantic}/NNNNNN.{png,bin,txt}
      testing/{image_2,image_3,velodyne,calib}/NNNNNN.{png,bin,txt}

``planes`` and ``semantic`` are optional extras (ground planes; per-pixel class-id maps).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.kitti.errors import KittiFormatError

SPLIT_DIRS = {"train": "training", "val": "training", "trainval": "training", "test": "testing"}


@dataclass(frozen=True)
class KittiRoot:
    """Paths of one KITTI object root. ``root`` holds ``training/``, ``testing/`` and ``ImageSets/``."""

    root: Path

    def __init__(self, root: str | Path) -> None:
        object.__setattr__(self, "root", Path(root))

    def split_file(self, split: str) -> Path:
        return self.root / "ImageSets" / f"{split}.txt"

    def subset_dir(self, split: str) -> Path:
        """``training`` or ``testing`` directory holding a split's frames."""
        try:
            return self.root / SPLIT_DIRS[split]
        except KeyError:
            raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLIT_DIRS)}") from None

    def image_2(self, split: str, frame: str) -> Path:
        return self.subset_dir(split) / "image_2" / f"{frame}.png"

    def image_3(self, split: str, frame: str) -> Path:
        return self.subset_dir(split) / "image_3" / f"{frame}.png"

    def velodyne(self, split: str, frame: str) -> Path:
        return self.subset_dir(split) / "velodyne" / f"{frame}.bin"

    def calib(self, split: str, frame: str) -> Path:
        return self.subset_dir(split) / "calib" / f"{frame}.txt"

    def label_2(self, split: str, frame: str) -> Path:
        return self.subset_dir(split) / "label_2" / f"{frame}.txt"

    def plane(self, split: str, frame: str) -> Path:
        return self.subset_dir(split) / "planes" / f"{frame}.txt"

    def semantic(self, split: str, frame: str) -> Path:
        return self.subset_dir(split) / "semantic" / f"{frame}.png"

    def has_labels(self, split: str) -> bool:
        return SPLIT_DIRS.get(split) == "training"

    def make_dirs(self, subset: str = "training", extras: tuple[str, ...] = ()) -> None:
        """Create the directories of ``subset`` (``training``/``testing``) and ``ImageSets``."""
        names = ["image_2", "image_3", "velodyne", "calib"]
        if subset == "training":
            names.append("label_2")
        for name in (*names, *extras):
            (self.root / subset / name).mkdir(parents=True, exist_ok=True)
        (self.root / "ImageSets").mkdir(parents=True, exist_ok=True)


def read_split(path: str | Path) -> list[str]:
    """Read an ImageSets file -> frame ids (6-digit strings) in file order.

    Raises :class:`KittiFormatError` naming the file on a missing file, a non-numeric id or a duplicate.
    """
    path = Path(path)
    try:
        lines = path.read_text().split()
    except FileNotFoundError:
        raise KittiFormatError(path, "split file not found") from None
    ids: list[str] = []
    seen: set[str] = set()
    for i, token in enumerate(lines, start=1):
        if not token.isdigit():
            raise KittiFormatError(path, f"entry {i} ({token!r}) is not a numeric frame id")
        frame = f"{int(token):06d}"
        if frame in seen:
            raise KittiFormatError(path, f"frame id {frame} listed twice")
        seen.add(frame)
        ids.append(frame)
    return ids


def split_frames(root: KittiRoot, split: str) -> list[str]:
    """The frame ids of ``split``: its ``ImageSets/<split>.txt``; for ``test`` without that file (KITTI
    ships none), every ``testing/image_2/*.png`` in id order."""
    path = root.split_file(split)
    if split == "test" and not path.exists():
        images = root.subset_dir(split) / "image_2"
        frames = sorted(p.stem for p in images.glob("*.png")) if images.is_dir() else []
        if not frames:
            raise KittiFormatError(path, f"split file not found, and {images} holds no images to list instead")
        return [f"{int(f):06d}" for f in frames if f.isdigit()]
    return read_split(path)


def write_split(path: str | Path, frames: list[str]) -> None:
    """Write frame ids one per line (6-digit)."""
    Path(path).write_text("".join(f"{int(f):06d}\n" for f in frames))


def check_split_files(root: KittiRoot, split: str, frames: list[str], need_labels: bool) -> None:
    """Raise :class:`KittiFormatError` for the first frame of ``frames`` whose files are missing.

    Checks image_2, image_3, velodyne, calib (and label_2 when ``need_labels``); the error names the
    split file, the frame and the missing path, so a wrong ImageSets list is caught before any work.
    """
    for frame in frames:
        paths = [root.image_2(split, frame), root.image_3(split, frame), root.velodyne(split, frame),
                 root.calib(split, frame)]  # fmt: skip
        if need_labels:
            paths.append(root.label_2(split, frame))
        for p in paths:
            if not p.is_file():
                raise KittiFormatError(
                    root.split_file(split), f"lists frame {frame} but {p} does not exist", frame=frame
                )
