"""pipeline.progress: a bar on a terminal, a bounded number of plain lines in a log, one line per epoch."""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pipeline.kitti.calib import Calibration, write_calib
from pipeline.kitti.images import write_image
from pipeline.kitti.ingest import ingest
from pipeline.kitti.layout import KittiRoot, write_split
from pipeline.kitti.velodyne import write_velodyne
from pipeline.progress import EpochLog, format_figure, format_seconds, summary_line, track


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@dataclass
class _Step:
    step: int
    losses: dict[str, float]
    lr: float = 1e-3


LINE = re.compile(r"^seg val: (\d+)/(\d+) \((\d+) %\) (.+)$")


def test_a_log_gets_a_line_about_every_tenth_and_one_at_the_end() -> None:
    log = io.StringIO()
    assert list(track(range(1000), "seg val", stream=log)) == list(range(1000))
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 10  # 10 %, ..., 90 %, then the end line
    done = [int(LINE.match(line).group(1)) for line in lines]  # type: ignore[union-attr]
    assert done == [100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]
    assert all(int(LINE.match(line).group(2)) == 1000 for line in lines)  # type: ignore[union-attr]
    assert "left" in lines[0] and lines[-1].endswith(" s") and "(100 %) in " in lines[-1]


@pytest.mark.parametrize("n", [1, 3, 7, 10, 13, 99, 101, 5000])
def test_the_number_of_lines_is_bounded_whatever_the_length(n: int) -> None:
    log = io.StringIO()
    for _ in track(iter(range(n)), "seg val", total=n, stream=log):
        pass
    lines = log.getvalue().splitlines()
    assert len(lines) == min(n, 10)
    assert lines[-1].startswith(f"seg val: {n}/{n} (100 %) in ")
    percents = [int(LINE.match(line).group(3)) for line in lines]  # type: ignore[union-attr]
    assert percents == sorted(percents) and len(set(percents)) == len(percents)


def test_unknown_total_empty_and_disabled() -> None:
    log = io.StringIO()
    assert list(track((i for i in range(5)), "clouds", stream=log)) == [0, 1, 2, 3, 4]
    lines = log.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("clouds: 5 done in ")
    log = io.StringIO()
    assert list(track([], "clouds", stream=log)) == []
    assert log.getvalue().startswith("clouds: 0/0 (100 %) in ")
    log = io.StringIO()
    assert list(track(range(50), "clouds", enabled=False, stream=log)) == list(range(50))
    assert log.getvalue() == ""


def test_an_interrupted_iteration_prints_no_end_line() -> None:
    log = io.StringIO()
    with pytest.raises(KeyError):
        for i in track(range(100), "seg val", stream=log):
            if i == 25:
                raise KeyError(i)
    lines = log.getvalue().splitlines()
    assert [LINE.match(line).group(1) for line in lines] == ["10", "20"]  # type: ignore[union-attr]


def test_a_terminal_gets_a_tqdm_bar() -> None:
    term = _Terminal()
    assert list(track(range(20), "seg val", stream=term)) == list(range(20))
    text = term.getvalue()
    assert "\r" in text and "seg val" in text and "20/20" in text
    assert not re.search(r"\(\d+ %\)", text)  # not the plain lines


def test_summary_line_names_units_and_formats_figures() -> None:
    line = summary_line("infer_stereo@car", "val", epe=(1.23456, "px"), d1=(4.5, "%"), frames=40, note="sparse GT")
    assert line == "infer_stereo@car val: epe 1.235 px, d1 4.5 %, frames 40, note sparse GT"
    assert summary_line("export_clouds", None, files=12) == "export_clouds: files 12"
    assert summary_line("clouds@car", "val", **{"fg in box": 0.912345, "plane error": (None, "deg")}) == (
        "clouds@car val: fg in box 0.9123, plane error n/a deg"
    )
    assert "\n" not in summary_line("x", "y", a=1.0, b=float("nan"), c=123456.7)
    assert format_figure(123456.7) == "123457" and format_figure(True) == "True" and format_figure(0.000123) == "0.000123"
    assert format_seconds(42.4) == "42 s" and format_seconds(185) == "3 min 05 s"
    assert format_seconds(7620) == "2 h 07 min" and format_seconds(float("nan")) == "?"


def test_epoch_log_prints_one_line_per_epoch_in_a_log() -> None:
    log = io.StringIO()
    rep = EpochLog(total_steps=6, epochs=3, label="train_seg", stream=log)
    for epoch in range(3):
        for k in (1, 2):
            rep.on_step(_Step(step=2 * epoch + k, losses={"total": float(k)}))
        rep.on_epoch(epoch, {"miou": 0.5 + epoch / 10} if epoch else {})
    rep.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert len(lines) == 3
    assert lines[0].startswith("train_seg epoch 1/3  step 2/6  loss 1.5000  elapsed ")
    assert lines[1].startswith("train_seg epoch 2/3  step 4/6  loss 1.5000  val miou 0.6  elapsed ")
    assert lines[2].startswith("train_seg epoch 3/3  step 6/6") and lines[2].endswith("left ~0 s")


def test_epoch_log_takes_the_loss_given_and_counts_a_resumed_run_from_its_start() -> None:
    log = io.StringIO()
    rep = EpochLog(total_steps=10, epochs=5, stream=log, start_step=6)
    rep.on_step(_Step(step=7, losses={"total": 9.0}))
    rep.on_step(_Step(step=8, losses={"total": 9.0}))
    rep.on_epoch(3, {}, loss=0.25)
    assert log.getvalue().startswith("epoch 4/5  step 8/10  loss 0.2500  elapsed ")


def test_epoch_log_on_a_terminal_keeps_a_bar_and_writes_the_lines_above_it() -> None:
    term = _Terminal()
    rep = EpochLog(total_steps=4, epochs=2, label="rpn", stream=term)
    for k in range(1, 5):
        rep.on_step(_Step(step=k, losses={"total": 1.0}))
        if k % 2 == 0:
            rep.on_epoch(k // 2 - 1, {})
    rep.close()
    text = term.getvalue()
    assert "\r" in text and "4/4" in text
    assert len(re.findall(r"rpn epoch \d/2  step", text)) == 2


def test_a_library_run_into_a_log_prints_a_bounded_number_of_progress_lines(
    tmp_path: Path, kitti_calib: Calibration, capsys: pytest.CaptureFixture[str]
) -> None:
    """ingest of 24 tiny frames (stderr captured: not a terminal): per split at most 10 progress lines
    and the end line, no carriage return, nothing on stdout."""
    root = KittiRoot(tmp_path / "kitti")
    root.make_dirs("training")
    rng = np.random.default_rng(0)
    frames = [f"{i:06d}" for i in range(24)]
    for frame in frames:
        for path in (root.image_2("train", frame), root.image_3("train", frame)):
            write_image(path, rng.integers(0, 255, (6, 8, 3), dtype=np.uint8))
        write_calib(root.calib("train", frame), kitti_calib)
        write_velodyne(root.velodyne("train", frame), rng.uniform(-5, 30, (10, 4)).astype(np.float32))
        root.label_2("train", frame).write_text("")  # no objects
    write_split(root.split_file("train"), frames[:20])
    write_split(root.split_file("val"), frames[20:])
    ingest(root.root, ["train", "val"], tmp_path / "frames.zarr", workers=1)
    out = capsys.readouterr()
    assert out.out == "" and "\r" not in out.err
    lines = out.err.splitlines()
    train = [line for line in lines if line.startswith("ingest train: ")]
    val = [line for line in lines if line.startswith("ingest val: ")]
    assert len(train) == 10 and train[-1].startswith("ingest train: 20/20 (100 %) in ")
    assert len(val) == 4 and val[-1].startswith("ingest val: 4/4 (100 %) in ")
    assert len(lines) == len(train) + len(val)
