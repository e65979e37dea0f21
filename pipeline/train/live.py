"""Metric logging to a dvclive folder: per-step training losses and per-epoch validation metrics.

:class:`MetricLogger` writes dvclive's files -- ``<dir>/metrics.json`` (latest value of each metric,
for ``dvc metrics``) and ``<dir>/plots/metrics/<name>.tsv`` (one row per logged step, for
``dvc plots``) -- and nothing else: the training stage declares those files in ``dvc.yaml``. dvclive's
own DVC, Git and Studio integration is switched off: no DVC repo is looked up (dvclive would
``dvc init`` a Git repository that has none), no experiment is saved, no ``dvc.yaml`` is written, no
network request is made, whatever the environment says.

Steps are global optimizer steps set explicitly on every call, so a resumed run continues the same
step axis. On resume, rows logged after the checkpoint being resumed (by the run that was killed)
are cut from the ``.tsv`` files first, so every step appears once.

A checkpoint also keeps the folder's files as they were when it was written (:meth:`MetricLogger.snapshot`),
and a resumed run writes them back before it continues (:meth:`MetricLogger.restore`): DVC removes a
stage's declared outputs before it runs the stage again, log folder included, so without them a
killed training's history would restart at the resumed step.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def _file_only_live(directory: Path, resume: bool) -> Any:
    """A ``dvclive.Live`` writing only files under ``directory`` (imported lazily: dvclive pulls in dvc)."""
    from dvclive import Live

    class _FileOnlyLive(Live):
        # dvclive 3.49: _init_dvc finds (or creates) a DVC repo, names an experiment and may git-add
        # the folder; _init_studio reads Studio credentials and posts events. Neither is wanted here.
        def _init_dvc(self) -> None:
            self._save_dvc_exp = False
            self._dvc_file = "dvc.yaml"  # never written: dvcyaml=None

        def _init_studio(self) -> None:
            self._dvc_studio_config = {}
            self._studio_events_to_skip.update({"start", "data", "done"})

    return _FileOnlyLive(dir=str(directory), resume=resume, save_dvc_exp=False, dvcyaml=None, report=None)


def truncate_after(directory: Path, step: int) -> None:
    """Drop the rows with step > ``step`` from every metric history ``.tsv`` under ``directory``."""
    for tsv in sorted((Path(directory) / "plots" / "metrics").rglob("*.tsv")):
        text = tsv.read_text(encoding="utf-8")
        rows = list(csv.DictReader(io.StringIO(text), delimiter="\t"))
        if not rows or "step" not in rows[0]:
            continue
        kept = [r for r in rows if int(r["step"]) <= step]
        if len(kept) == len(rows):
            continue
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=list(rows[0].keys()), delimiter="\t", lineterminator="\n")
        writer.writeheader()
        writer.writerows(kept)
        tsv.write_text(out.getvalue(), encoding="utf-8")


class MetricLogger:
    """dvclive-backed logger; :func:`pipeline.train.fit` opens it on rank 0 only.

    Construct it with the folder (cheap, touches nothing); ``open`` starts a fresh log (deleting
    earlier metrics in the folder) or, with ``resume_step``, continues one; ``log`` records metrics at
    a global step; ``close`` writes the summary. Metric names use "/" for groups ("train/total").

    ``step_offset`` / ``epoch_offset``: the steps and epochs an earlier training phase logged in the
    same folder. ``open`` then continues after them (a fresh start truncates to ``step_offset`` rather
    than deleting the log), and ``log`` adds them to the steps and to an ``epoch`` metric, so two phases
    make one curve.
    """

    def __init__(self, directory: Path, step_offset: int = 0, epoch_offset: int = 0) -> None:
        if step_offset < 0 or epoch_offset < 0:
            raise ValueError(f"step_offset and epoch_offset must be >= 0, got {step_offset}, {epoch_offset}")
        self.directory = Path(directory)
        self.step_offset, self.epoch_offset = int(step_offset), int(epoch_offset)
        self._live: Any = None

    @property
    def is_open(self) -> bool:
        return self._live is not None

    def open(self, resume_step: int | None = None) -> None:
        """Start logging: fresh when ``resume_step`` is None, else continuing after that step."""
        if self._live is not None:
            self.close()
        after = None if resume_step is None else resume_step + self.step_offset
        if after is None and self.step_offset:
            after = self.step_offset  # a later phase starting: keep the earlier phase's rows
        if after is not None:
            truncate_after(self.directory, after)
        self._live = _file_only_live(self.directory, resume=after is not None)

    def snapshot(self) -> dict[str, str]:
        """The text of every file under the folder, keyed by its POSIX path relative to the folder
        (empty when the folder does not exist): what a checkpoint keeps of the log."""
        if not self.directory.is_dir():
            return {}
        return {f.relative_to(self.directory).as_posix(): f.read_text(encoding="utf-8")
                for f in sorted(self.directory.rglob("*")) if f.is_file()}  # fmt: skip

    def restore(self, files: Mapping[str, str]) -> None:
        """Write the files of a :meth:`snapshot` back into the folder, replacing those of the same name.

        Rows the killed run logged after its snapshot are in no file written here; ``open`` with the
        checkpoint's step then cuts any later rows that a surviving folder still holds."""
        for name, text in files.items():
            rel = Path(name)
            if rel.is_absolute() or ".." in rel.parts:
                raise ValueError(f"log snapshot names a path outside {self.directory}: {name!r}")
            target = self.directory / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text, encoding="utf-8")

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        """Record ``metrics`` at global ``step`` (one row per metric) and refresh ``metrics.json``."""
        if self._live is None:
            raise RuntimeError(f"MetricLogger({self.directory}) is not open")
        self._live.step = int(step) + self.step_offset
        for name, value in metrics.items():
            if name == "epoch" and self.epoch_offset:
                value = value + self.epoch_offset
            # ints (epoch numbers) stay ints; dvclive writes NaN/inf as strings
            self._live.log_metric(name, value if isinstance(value, int) else float(value))
        self._live.make_summary()

    def close(self) -> None:
        """Write the final summary and release the writer (the logger may be opened again)."""
        if self._live is not None:
            self._live.make_summary()
            self._live = None
