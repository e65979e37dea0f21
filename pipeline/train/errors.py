"""The error raised for a training checkpoint or model file that cannot be used; it names the file."""

from __future__ import annotations

from pathlib import Path


class CheckpointError(ValueError):
    """A checkpoint or model file is missing, truncated, of another format, or does not fit the model.

    ``path`` is the file at fault; ``problem`` says what is wrong with it.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self) -> tuple[type[CheckpointError], tuple[str, str]]:
        # pickled by its constructor arguments (the default pickles the message only and fails to rebuild)
        return (type(self), (self.path, self.problem))
