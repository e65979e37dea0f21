"""The error raised for any defective KITTI-format input; it always names the offending file."""

from __future__ import annotations

from pathlib import Path


class KittiFormatError(ValueError):
    """A KITTI file is missing, truncated or malformed.

    ``path`` is the file at fault and ``frame`` (when known) the frame id, so a user can find it.
    """

    def __init__(self, path: str | Path, problem: str, frame: str | None = None) -> None:
        self.path = str(path)
        self.problem = problem
        self.frame = frame
        where = f"frame {frame}: " if frame is not None else ""
        super().__init__(f"{where}{self.path}: {problem}")

    def __reduce__(self) -> tuple[type[KittiFormatError], tuple[str, str, str | None]]:
        # pickled by its constructor arguments, so an error raised in a worker process reaches the
        # parent (and the user) unchanged instead of breaking the process pool
        return (type(self), (self.path, self.problem, self.frame))
