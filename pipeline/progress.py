"""What a run prints: progress over frames, one line per training epoch, one summary line per stage and split.

A stage's output is read in two places: on a terminal, where a live bar is the right thing, and in
the log of a ``dvc repro`` (stdout not a terminal), where a bar's carriage-return updates are
thousands of lines of noise. So:

- :func:`track` wraps an iterable: a tqdm bar when its stream is a terminal, otherwise a plain line
  ``"<label>: k/n (p %) <elapsed>, ~<eta> left"`` about every 10 % and one at the end;
- :class:`EpochLog` is what :func:`pipeline.train.fit` prints on rank 0: a bar over the optimizer
  steps on a terminal and, in any case, one line per epoch (step, mean loss, validation metrics,
  elapsed and remaining time);
- :func:`summary_line` formats the one line a stage prints per split (a few key figures, units
  named); the full results stay in the stage's metrics file, never on stdout.

Progress goes to stderr (like tqdm); summary lines are the stages' stdout.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterable, Iterator, Mapping
from typing import Any, Protocol, TextIO, TypeVar

from tqdm import tqdm

T = TypeVar("T")
EVERY = 0.1  # fraction of the total between two progress lines when the stream is not a terminal


def is_terminal(stream: Any) -> bool:
    """Whether ``stream`` is an interactive terminal (a closed or odd stream counts as not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def format_seconds(seconds: float) -> str:
    """A duration for a person: ``"42 s"``, ``"3 min 05 s"``, ``"2 h 07 min"`` (``"?"`` when unknown)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def format_figure(value: Any) -> str:
    """A figure for a summary or epoch line: ints as they are, floats to 4 significant digits below
    1000 and to the unit above, None as ``n/a``."""
    if value is None:
        return "n/a"
    if isinstance(value, bool) or isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.0f}" if abs(value) >= 1000 else f"{value:.4g}"
    return str(value)


class _Lines:
    """Counts done items and prints a line each time another ``every`` of ``total`` is crossed."""

    def __init__(self, label: str, total: int | None, stream: TextIO, every: float) -> None:
        self.label, self.total, self.stream = label, total, stream
        self.every = every
        self.start = time.perf_counter()
        self.done = 0
        self.next_mark = 1

    def update(self, n: int = 1) -> None:
        self.done += n
        if not self.total:
            return
        marks = math.floor(self.done / self.total / self.every + 1e-9)
        if marks >= self.next_mark and self.done < self.total:
            self.next_mark = marks + 1
            elapsed = time.perf_counter() - self.start
            left = elapsed / self.done * (self.total - self.done)
            self._print(f"{format_seconds(elapsed)}, ~{format_seconds(left)} left")

    def close(self) -> None:
        self._print(f"in {format_seconds(time.perf_counter() - self.start)}")

    def _print(self, timing: str) -> None:
        if self.total is None:
            head = f"{self.done} done"
        else:
            pct = 100.0 * self.done / self.total if self.total else 100.0
            head = f"{self.done}/{self.total} ({pct:.0f} %)"
        print(f"{self.label}: {head} {timing}", file=self.stream, flush=True)


def track(
    iterable: Iterable[T],
    label: str,
    total: int | None = None,
    enabled: bool = True,
    stream: TextIO | None = None,
    unit: str = "frame",
    every: float = EVERY,
) -> Iterator[T]:
    """Yield the items of ``iterable`` while showing progress on ``stream`` (default: stderr).

    On a terminal a tqdm bar; otherwise a line ``"<label>: k/n (p %) <elapsed>, ~<eta> left"`` each
    time another ``every`` (10 %) of ``total`` is done and ``"<label>: n/n (100 %) in <elapsed>"`` at
    the end (``total`` defaults to ``len(iterable)``; without one only the end line, ``"k done"``).
    ``enabled=False`` shows nothing. An iteration left early (an error, a break) prints no end line.
    """
    if not enabled:
        yield from iterable
        return
    out = stream if stream is not None else sys.stderr
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    if is_terminal(out):
        with tqdm(iterable, total=total, desc=label, unit=unit, file=out, dynamic_ncols=True) as bar:
            yield from bar
        return
    lines = _Lines(label, total, out, every)
    for item in iterable:
        yield item
        lines.update()
    lines.close()


def summary_line(stage: str, split: str | None = None, **figures: Any) -> str:
    """The one line a stage prints for ``split``: ``"<stage> <split>: name value [unit], ..."``.

    Each figure is a number, a string, or a ``(number, unit)`` pair, e.g.
    ``summary_line("infer_stereo@car", "val", epe=(1.234, "px"), d1=(4.5, "%"), frames=40)`` is
    ``"infer_stereo@car val: epe 1.234 px, d1 4.5 %, frames 40"``. Names with spaces go through a
    dict: ``**{"fg IoU": 0.8}``.
    """
    parts = []
    for name, value in figures.items():
        if isinstance(value, tuple) and len(value) == 2 and isinstance(value[1], str):
            number, unit = value
            parts.append(f"{name} {format_figure(number)}{' ' + unit if unit else ''}")
        else:
            parts.append(f"{name} {format_figure(value)}")
    head = f"{stage} {split}" if split else stage
    return f"{head}: {', '.join(parts)}" if parts else head


class StepLike(Protocol):
    """What :meth:`EpochLog.on_step` reads (:class:`pipeline.train.StepInfo` is one)."""

    @property
    def step(self) -> int: ...

    @property
    def losses(self) -> Mapping[str, float]: ...

    @property
    def lr(self) -> float: ...


class EpochLog:
    """Training progress on rank 0: a bar over steps on a terminal and one line per epoch in any case.

    The line: ``"<label> epoch e/E  step s/S  loss L  val <metrics>  elapsed T  left ~T"``; the
    remaining time extrapolates the steps done by this process (a resumed run counts from where it
    resumed). Subclasses change the line through :meth:`format_line`.
    """

    def __init__(
        self,
        total_steps: int,
        epochs: int,
        label: str = "",
        stream: TextIO | None = None,
        start_step: int | None = None,
    ) -> None:
        self.total_steps, self.epochs, self.label = total_steps, epochs, label
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.perf_counter()
        self.first_step = start_step  # None: taken from the first on_step
        self.step = start_step or 0
        self.losses: list[float] = []
        self.bar: Any = None
        if is_terminal(self.stream):
            self.bar = tqdm(total=total_steps, initial=self.step, desc=label or "train", unit="step",
                            file=self.stream, dynamic_ncols=True)  # fmt: skip

    def on_step(self, info: StepLike) -> None:
        """After an optimizer step: ``info.step`` steps done, this step's ``info.losses["total"]``."""
        if self.first_step is None:
            self.first_step = info.step - 1
        if self.bar is not None:
            self.bar.update(info.step - self.bar.n)
            self.bar.set_postfix(loss=f"{info.losses['total']:.3f}", lr=f"{info.lr:.2e}")
        self.step = info.step
        self.losses.append(float(info.losses["total"]))

    def on_epoch(self, epoch: int, metrics: Mapping[str, float], loss: float | None = None) -> None:
        """Print the line of epoch ``epoch`` (0-based) with its validation ``metrics``; ``loss`` is the
        epoch's mean training loss (default: the mean of the losses seen by :meth:`on_step` since the last line)."""
        elapsed = time.perf_counter() - self.start
        done = self.step - (self.first_step or 0)
        left = elapsed / done * (self.total_steps - self.step) if done else float("nan")
        if loss is None:
            loss = sum(self.losses) / len(self.losses) if self.losses else float("nan")
        self.losses = []
        line = self.format_line(epoch, loss, metrics, elapsed, left)
        if self.bar is not None:
            self.bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def format_line(self, epoch: int, loss: float, metrics: Mapping[str, float], elapsed: float, left: float) -> str:
        head = f"{self.label} " if self.label else ""
        val = "  val " + " ".join(f"{k} {format_figure(float(v))}" for k, v in metrics.items()) if metrics else ""
        return (f"{head}epoch {epoch + 1}/{self.epochs}  step {self.step}/{self.total_steps}  loss {loss:.4f}{val}  "
                f"elapsed {format_seconds(elapsed)}  left ~{format_seconds(left)}")  # fmt: skip

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
