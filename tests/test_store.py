"""zarr store conventions: round trips, padding, ragged rows, schema checks, atomic writes, file counts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.store import (
    DEPTH_GT,
    FRAMES,
    SCHEMAS,
    StoreError,
    StoreReader,
    StoreWriter,
    consolidate,
    count_files,
    schema_table,
)


def _frame(i: int) -> dict:
    h, w = 20 + i % 3, 30 + i % 4
    return {
        "left": np.full((h, w, 3), i, np.uint8),
        "right": np.full((h, w, 3), 100 + i, np.uint8),
        "calib": np.arange(81, dtype=np.float64) + i,
        "lidar": np.full((i, 4), float(i), np.float32),
        "labels": {"values": np.full((i % 3, 14), i, np.float32), "type": np.full(i % 3, i % 9, np.uint8)},
    }


def _write(path: Path, n: int, shard_bytes: int = 1 << 20, split: str = "train") -> None:
    with StoreWriter(path, FRAMES, producer="test", attrs={"classes": ["Car"]}, shard_bytes=shard_bytes) as st:
        writer = st.split(split, [f"{i:06d}" for i in range(n)], map_shape=(22, 33))
        for i in range(n):
            writer.write(i, **_frame(i))


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "frames.zarr"
    _write(path, 12)
    store = StoreReader(path, FRAMES)
    assert store.attrs["schema"] == "frames" and store.attrs["producer"] == "test"
    assert store.split_ids["train"][:2] == ["000000", "000001"]
    split = store.split("train")
    for i in (0, 5, 11):
        ref = _frame(i)
        assert split.image_shape(i) == ref["left"].shape[:2]
        np.testing.assert_array_equal(split.map("left", i), ref["left"])
        np.testing.assert_array_equal(split.map("right", i), ref["right"])
        np.testing.assert_array_equal(split.frame("calib", i), ref["calib"])
        np.testing.assert_array_equal(split.ragged("lidar", i), ref["lidar"])
        np.testing.assert_array_equal(split.ragged("labels", i, "type"), ref["labels"]["type"])
    assert split.offsets("lidar")[-1] == sum(range(12))
    # padding beyond the true size is zero
    raw = np.asarray(split.group["left"][0])
    assert raw.shape == (22, 33, 3) and raw[20:].max() == 0
    assert not split.has("plane")


def test_schema_and_version_checked(tmp_path: Path) -> None:
    path = tmp_path / "frames.zarr"
    _write(path, 2)
    with pytest.raises(StoreError, match="schema is 'frames', expected 'depth_gt'"):
        StoreReader(path, DEPTH_GT)
    import zarr

    zarr.open_group(str(path), mode="r+").attrs["version"] = 99
    consolidate(path)
    with pytest.raises(StoreError, match="version 99 but this code reads version 1; re-run .*test"):
        StoreReader(path, FRAMES)
    with pytest.raises(StoreError, match="no zarr store"):
        StoreReader(tmp_path / "nothing.zarr", FRAMES)


def test_writer_rejects_bad_frames(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="in order"):
        with StoreWriter(tmp_path / "a.zarr", FRAMES, producer="t") as st:
            st.split("train", ["0", "1"], map_shape=(22, 33)).write(1, **_frame(1))
    bad = _frame(0)
    bad["right"] = np.zeros((5, 5, 3), np.uint8)
    with pytest.raises(StoreError, match="frame 000000: map right is 5x5 but other maps"):
        with StoreWriter(tmp_path / "b.zarr", FRAMES, producer="t") as st:
            st.split("train", ["000000"], map_shape=(22, 33)).write(0, **bad)
    with pytest.raises(StoreError, match="only 1 of 2 frames"):
        with StoreWriter(tmp_path / "c.zarr", FRAMES, producer="t") as st:
            st.split("train", ["000000", "000001"], map_shape=(22, 33)).write(0, **_frame(0))
    # nothing half-written is left behind, at the declared path or beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_failed_rewrite_keeps_previous_store(tmp_path: Path) -> None:
    path = tmp_path / "frames.zarr"
    _write(path, 3)
    with pytest.raises(RuntimeError):
        with StoreWriter(path, FRAMES, producer="t") as st:
            st.split("train", ["000000"], map_shape=(22, 33)).write(0, **_frame(0))
            raise RuntimeError("stage crashed")
    assert len(StoreReader(path, FRAMES).split("train")) == 3


@pytest.mark.integration
def test_killed_writer_leaves_no_store(tmp_path: Path) -> None:
    path = tmp_path / "frames.zarr"
    script = textwrap.dedent(f"""
        import numpy as np, time
        from pipeline.store import FRAMES, StoreWriter
        with StoreWriter({str(path)!r}, FRAMES, producer="t", shard_bytes=4096) as st:
            w = st.split("train", [str(i) for i in range(10_000)], map_shape=(8, 8))
            for i in range(10_000):
                w.write(i, left=np.zeros((8, 8, 3), np.uint8), right=np.zeros((8, 8, 3), np.uint8),
                        calib=np.zeros(81), lidar=np.zeros((3, 4), np.float32))
                if i == 50:
                    print("started", flush=True)
                time.sleep(0.001)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "started"
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert not path.exists()
    assert list(tmp_path.glob(".frames.zarr.tmp-*"))  # the killed writer's temporary ...
    _write(path, 2)
    assert not list(tmp_path.glob(".frames.zarr.tmp-*"))  # ... is cleaned up by the next writer
    assert len(StoreReader(path, FRAMES).split("train")) == 2


def test_thousands_of_frames_are_few_files(tmp_path: Path) -> None:
    path = tmp_path / "frames.zarr"
    n = 7481
    with StoreWriter(path, FRAMES, producer="t", attrs={"classes": ["Car"]}) as st:
        w = st.split("train", [f"{i:06d}" for i in range(n)], map_shape=(6, 9))
        for i in range(n):
            w.write(i, left=np.full((6, 9, 3), i % 7, np.uint8), right=np.full((6, 9, 3), i % 5, np.uint8),
                    calib=np.full(81, float(i)), lidar=np.full((5, 4), 1.0, np.float32))
    assert count_files(path) < 40
    # Shards are files of their array's folder: no chunk folders below it (DVC walks every folder).
    array_dirs = {p.parent for p in path.rglob("zarr.json") if '"node_type": "array"' in p.read_text()}
    chunk_files = [p for p in path.rglob("c*") if p.is_file()]
    assert chunk_files and all(p.parent in array_dirs for p in chunk_files)
    assert not [p for p in path.rglob("*") if p.is_dir() and p.name == "c"]
    split = StoreReader(path, FRAMES).split("train")
    assert split.frame("calib", 7480)[0] == 7480.0
    assert split.map("left", 7000)[0, 0, 0] == 7000 % 7


def test_every_schema_documents_units_and_frames() -> None:
    for schema in SCHEMAS.values():
        for spec in schema.arrays:
            assert spec.doc, f"{schema.name}.{spec.name} lacks a description"
            if spec.kind != "ragged":
                assert spec.dtype and spec.units
            else:
                assert spec.columns and all(c.units and c.dtype for c in spec.columns)
        assert schema.name in schema_table(schema)


def test_staged_dir_swaps_in_a_complete_output_and_replaces_the_old_one(tmp_path: Path) -> None:
    from pipeline.store import staged_dir

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    (tmp_path / ".out.tmp").mkdir()  # a stale staging folder of a killed run
    (tmp_path / ".out.tmp" / "stale.txt").write_text("stale")
    with staged_dir(out) as tmp:
        assert tmp == tmp_path / ".out.tmp" and list(tmp.iterdir()) == []
        (tmp / "new.txt").write_text("new")
        assert (out / "old.txt").read_text() == "old"  # the old output stays until the new one is complete
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_staged_dir_leaves_the_old_output_when_the_body_fails(tmp_path: Path) -> None:
    from pipeline.store import staged_dir

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(RuntimeError, match="boom"), staged_dir(out) as tmp:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("boom")
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_writer_dir_names_its_staging_for_the_process_and_removes_a_dead_writers(tmp_path: Path) -> None:
    from pipeline.store import writer_dir

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    for stale in (".out.tmp-999999999", ".out.old-999999999"):  # left by a killed writer (no such process)
        (tmp_path / stale).mkdir()
    with writer_dir(out) as tmp:
        assert tmp == tmp_path / f".out.tmp-{os.getpid()}" and list(tmp.iterdir()) == []
        assert sorted(p.name for p in tmp_path.iterdir()) == [tmp.name, "out"]
        (tmp / "new.txt").write_text("new")
        assert (out / "old.txt").read_text() == "old"
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with pytest.raises(RuntimeError, match="boom"), writer_dir(out) as tmp:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("boom")
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("durable", [False, True])
def test_staged_file_replaces_the_file_only_when_complete(tmp_path: Path, durable: bool) -> None:
    from pipeline.store import staged_file

    path = tmp_path / "sub" / "a.bin"
    with staged_file(path, durable=durable) as tmp:
        assert tmp.parent == path.parent and tmp.name == f".a.bin.tmp-{os.getpid()}"
        tmp.write_bytes(b"one")
    assert path.read_bytes() == b"one"
    with pytest.raises(RuntimeError, match="boom"), staged_file(path, durable=durable) as tmp:
        tmp.write_bytes(b"tw")
        raise RuntimeError("boom")
    assert path.read_bytes() == b"one"  # the previous file, not the half-written one
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.bin"]


def test_write_atomic_writes_text_and_bytes(tmp_path: Path) -> None:
    from pipeline.store import write_atomic

    write_atomic(tmp_path / "t.txt", "h\u00e9\n")
    assert (tmp_path / "t.txt").read_bytes() == "h\u00e9\n".encode()
    write_atomic(tmp_path / "t.txt", b"\x00\x01")
    assert (tmp_path / "t.txt").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]
