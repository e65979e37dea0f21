"""zarr store conventions: the contract between stages.

Every stage output is one zarr v3 store (a directory ``*.zarr``) laid out as::

    STORE.zarr/                     root attrs: schema, version, producer, splits {split: [frame ids]}
      <split>/                      one group per split (train, val, test), attrs: frame_ids
        image_shape   (N, 2) int32  true (H, W) of each frame's maps, pixels   [present when maps exist]
        <map>         (N, Hmax, Wmax[, C])  per-frame map, zero-padded to the largest frame of the split
        <frame>       (N, ...)      fixed-size per-frame record
        <ragged>/offsets (N + 1,) int64, <ragged>/<column> (M, ...)  rows of frame i are offsets[i]:offsets[i+1]

Chunks hold one frame (maps) or a block of rows (ragged, per-frame records) and are grouped into
shards of about ``shard_bytes`` uncompressed, so a store of thousands of frames is tens of files (DVC
hashes every file). Chunk keys join their indices with ``.`` (``left/c.0.0.0.0``), so an array's shards
lie in the array's own folder: DVC walks every folder of a dependency each time it asks for status,
and ``/`` keys would add one folder per dimension. Writers stream frames in order and keep at most one
shard per array in memory.
A writer builds the store at a hidden temporary path and renames it into place on success, so a killed
stage never leaves a half store at the declared path.

The schemas of every store used by any stage are declared once, at the bottom of this module, with
each array's shape, dtype, units and frame.
"""

from __future__ import annotations

import os
import shutil
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
import zarr

DEFAULT_SHARD_BYTES = 256 * 2**20
CHUNK_KEY_ENCODING: dict[str, Any] = {"name": "default", "separator": "."}
_RAGGED_CHUNK_ROWS = 1 << 16


class StoreError(ValueError):
    """A store is missing, of the wrong schema/version, or written against its schema."""


@dataclass(frozen=True)
class Column:
    """One column of a ragged array: ``(M, *trailing)`` of ``dtype``."""

    name: str
    dtype: str
    trailing: tuple[int, ...]
    units: str
    doc: str


@dataclass(frozen=True)
class ArraySpec:
    """One array of a schema.

    ``kind``: ``"map"`` (per-frame image-aligned map, (N, H, W, *trailing), padded), ``"frame"``
    (fixed-size per-frame record (N, *trailing)) or ``"ragged"`` (variable rows per frame, one or more
    ``columns`` sharing ``offsets``). ``frame`` names the coordinate frame ("image", "rect", "velo",
    "-" when none applies).
    """

    name: str
    kind: Literal["map", "frame", "ragged"]
    dtype: str = ""
    trailing: tuple[int, ...] = ()
    units: str = "-"
    frame: str = "-"
    doc: str = ""
    columns: tuple[Column, ...] = ()
    optional: bool = False
    fill: float = 0

    def describe(self) -> str:
        if self.kind == "ragged":
            cols = ", ".join(f"{c.name} (M, {', '.join(map(str, c.trailing)) or '-'}) {c.dtype} [{c.units}]"
                             for c in self.columns)  # fmt: skip
            return f"{self.name}: ragged; {cols}; frame {self.frame}. {self.doc}"
        lead = "(N, H, W" if self.kind == "map" else "(N"
        shape = lead + "".join(f", {t}" for t in self.trailing) + ")"
        return f"{self.name}: {shape} {self.dtype} [{self.units}] frame {self.frame}. {self.doc}"


@dataclass(frozen=True)
class StoreSchema:
    """A named, versioned set of arrays that one stage writes and later stages read."""

    name: str
    version: int
    arrays: tuple[ArraySpec, ...]
    doc: str = ""

    def spec(self, name: str) -> ArraySpec:
        for a in self.arrays:
            if a.name == name:
                return a
        raise StoreError(f"schema {self.name!r} has no array {name!r}; it has {[a.name for a in self.arrays]}")

    @property
    def has_maps(self) -> bool:
        return any(a.kind == "map" for a in self.arrays)


# --------------------------------------------------------------------------------------------------
# writing


@dataclass
class _Buffer:
    """Rows waiting to be written as one shard: ``start`` is the first row index of the buffer.

    Maps fill a preallocated ``block`` of one shard in place (no per-frame copies); ragged columns
    collect ``rows`` of varying length.
    """

    start: int = 0
    rows: list[np.ndarray] = field(default_factory=list)
    n: int = 0
    block: np.ndarray | None = None


class SplitWriter:
    """Streams the frames of one split, in order, into the arrays of a schema."""

    def __init__(self, group: zarr.Group, schema: StoreSchema, frame_ids: list[str],
                 map_shape: tuple[int, int] | None, shard_bytes: int) -> None:  # fmt: skip
        if schema.has_maps and map_shape is None:
            raise StoreError(f"schema {schema.name!r} has maps: map_shape (Hmax, Wmax) is required")
        self.group = group
        self.schema = schema
        self.frame_ids = list(frame_ids)
        self.map_shape = map_shape
        self.shard_bytes = shard_bytes
        self.next_index = 0
        self.written: set[str] = set()
        self.arrays: dict[str, Any] = {}
        self.buffers: dict[str, _Buffer] = {}
        self.shard_rows: dict[str, int] = {}
        self.offsets: dict[str, list[int]] = {}
        n = len(self.frame_ids)
        if schema.has_maps:
            self._create("image_shape", (n, 2), "int32", (min(max(n, 1), 65536), 2), 0)

    def _create(self, name: str, shape: tuple[int, ...], dtype: str, chunk: tuple[int, ...], fill: float) -> None:
        row_bytes = int(np.prod(chunk[1:], dtype=np.int64)) * np.dtype(dtype).itemsize
        per_shard = max(1, self.shard_bytes // max(row_bytes * chunk[0], 1)) * chunk[0]
        if shape[0] > 0:
            per_shard = min(per_shard, -(-shape[0] // chunk[0]) * chunk[0])
        shards = (per_shard, *chunk[1:])
        self.arrays[name] = self.group.create_array(
            name, shape=shape, chunks=chunk, shards=shards, dtype=dtype, fill_value=fill,
            chunk_key_encoding=CHUNK_KEY_ENCODING,
        )
        self.buffers[name] = _Buffer()
        self.shard_rows[name] = per_shard

    def _push(self, name: str, rows: np.ndarray, final: bool = False) -> None:
        buf = self.buffers[name]
        if len(rows):
            buf.rows.append(rows)
            buf.n += len(rows)
        while buf.n >= self.shard_rows[name] or (final and buf.n):
            data = np.concatenate(buf.rows) if len(buf.rows) > 1 else buf.rows[0]
            take = min(self.shard_rows[name], len(data))
            arr = self.arrays[name]
            end = buf.start + take
            if end > arr.shape[0]:
                arr.resize((end, *arr.shape[1:]))
            arr[buf.start : end] = data[:take]
            rest = data[take:]
            buf.start = end
            buf.rows = [rest] if len(rest) else []
            buf.n = len(rest)

    def _push_map(self, name: str, value: np.ndarray, fill: float) -> None:
        buf = self.buffers[name]
        arr = self.arrays[name]
        if buf.block is None:
            buf.block = np.empty((self.shard_rows[name], *arr.shape[1:]), dtype=arr.dtype)
        slot = buf.block[buf.n]
        h, w = value.shape[:2]
        if (h, w) != slot.shape[:2]:
            slot[...] = fill
        slot[:h, :w] = value
        buf.n += 1
        if buf.n == len(buf.block):
            self._flush_block(name)

    def _flush_block(self, name: str) -> None:
        buf = self.buffers[name]
        if buf.block is None or buf.n == 0:
            return
        self.arrays[name][buf.start : buf.start + buf.n] = buf.block[: buf.n]
        buf.start += buf.n
        buf.n = 0

    def _ensure(self, spec: ArraySpec, value: Any) -> None:
        n = len(self.frame_ids)
        if spec.name in self.arrays or (spec.kind == "ragged" and spec.name in self.offsets):
            return
        if spec.kind == "map":
            assert self.map_shape is not None
            shape = (n, *self.map_shape, *spec.trailing)
            self._create(spec.name, shape, spec.dtype, (1, *shape[1:]), spec.fill)
        elif spec.kind == "frame":
            shape = (n, *spec.trailing)
            self._create(spec.name, shape, spec.dtype, (min(max(n, 1), 4096), *spec.trailing), spec.fill)
        else:
            for col in spec.columns:
                self._create(f"{spec.name}/{col.name}", (0, *col.trailing), col.dtype,
                             (_RAGGED_CHUNK_ROWS, *col.trailing), 0)  # fmt: skip
            self.offsets[spec.name] = [0]

    def write(self, index: int, **values: Any) -> None:
        """Write frame ``index`` (must be the next frame). Keyword per array name of the schema.

        Maps are (H, W, *trailing) at the frame's true size (all maps of a frame must agree; the size
        is recorded in ``image_shape``); frame records are ``trailing``-shaped; ragged arrays take an
        (M, *trailing) array (single column) or a dict of columns.
        """
        if index != self.next_index:
            raise StoreError(f"frames must be written in order: expected index {self.next_index}, got {index}")
        if index >= len(self.frame_ids):
            raise StoreError(f"index {index} out of range for {len(self.frame_ids)} frames")
        frame = self.frame_ids[index]
        names = set(values)
        if index > 0 and names != self.written:
            raise StoreError(f"frame {frame}: arrays {sorted(names ^ self.written)} written for some frames only")
        self.written = names
        hw: tuple[int, int] | None = None
        for name, value in values.items():
            spec = self.schema.spec(name)
            self._ensure(spec, value)
            if spec.kind == "map":
                hw = self._write_map(spec, frame, np.asarray(value), hw)
            elif spec.kind == "frame":
                v = np.asarray(value, dtype=spec.dtype)
                if v.shape != spec.trailing:
                    raise StoreError(f"frame {frame}: {name} must have shape {spec.trailing}, got {v.shape}")
                self._push(name, v[None])
            else:
                self._write_ragged(spec, frame, value)
        if self.schema.has_maps:
            if hw is None:
                raise StoreError(f"frame {frame}: schema {self.schema.name!r} needs its maps written")
            self._push("image_shape", np.array([hw], dtype=np.int32))
        self.next_index += 1

    def _write_map(self, spec: ArraySpec, frame: str, v: np.ndarray,
                   hw: tuple[int, int] | None) -> tuple[int, int]:  # fmt: skip
        assert self.map_shape is not None
        if v.ndim != 2 + len(spec.trailing) or v.shape[2:] != spec.trailing:
            raise StoreError(f"frame {frame}: map {spec.name} must be (H, W{''.join(f', {t}' for t in spec.trailing)}),"
                             f" got {v.shape}")  # fmt: skip
        h, w = v.shape[:2]
        if hw is not None and (h, w) != hw:
            raise StoreError(f"frame {frame}: map {spec.name} is {h}x{w} but other maps of the frame are {hw}")
        if h > self.map_shape[0] or w > self.map_shape[1]:
            raise StoreError(f"frame {frame}: map {spec.name} {h}x{w} exceeds the store's {self.map_shape}")
        self._push_map(spec.name, v, spec.fill)
        return (h, w)

    def _write_ragged(self, spec: ArraySpec, frame: str, value: Any) -> None:
        cols = value if isinstance(value, dict) else {spec.columns[0].name: value}
        if set(cols) != {c.name for c in spec.columns}:
            raise StoreError(f"frame {frame}: {spec.name} needs columns {[c.name for c in spec.columns]}")
        m: int | None = None
        for col in spec.columns:
            v = np.asarray(cols[col.name], dtype=col.dtype)
            if v.shape[1:] != col.trailing:
                raise StoreError(f"frame {frame}: {spec.name}/{col.name} rows must be {col.trailing}, got {v.shape}")
            if m is not None and len(v) != m:
                raise StoreError(f"frame {frame}: {spec.name} columns have different row counts")
            m = len(v)
            self._push(f"{spec.name}/{col.name}", v)
        off = self.offsets[spec.name]
        off.append(off[-1] + (m or 0))

    def close(self) -> None:
        if self.next_index != len(self.frame_ids):
            raise StoreError(f"only {self.next_index} of {len(self.frame_ids)} frames were written")
        for spec in self.schema.arrays:
            if spec.name not in self.written and not spec.optional and self.frame_ids:
                raise StoreError(f"required array {spec.name!r} of schema {self.schema.name!r} was not written")
        for name, buf in self.buffers.items():
            if buf.block is not None:
                self._flush_block(name)
                buf.block = None
            else:
                self._push(name, np.zeros((0,)), final=True)
        for name, off in self.offsets.items():
            self.group.create_array(f"{name}/offsets", data=np.asarray(off, dtype=np.int64),
                                    chunks=(max(len(off), 1),), chunk_key_encoding=CHUNK_KEY_ENCODING)  # fmt: skip
        self.group.attrs["frame_ids"] = self.frame_ids


class StoreWriter:
    """Context manager that builds a store at a temporary path and renames it into place on success.

    >>> with StoreWriter("data/derived/frames.zarr", FRAMES, producer="ingest") as store:
    ...     split = store.split("train", frame_ids, map_shape=(376, 1242))
    ...     for i, frame in enumerate(frames):
    ...         split.write(i, left=..., right=..., calib=...)
    """

    def __init__(self, path: str | Path, schema: StoreSchema, producer: str,
                 attrs: dict[str, Any] | None = None, shard_bytes: int = DEFAULT_SHARD_BYTES) -> None:  # fmt: skip
        self.path = Path(path)
        self.schema = schema
        self.producer = producer
        self.attrs = dict(attrs or {})
        self.shard_bytes = shard_bytes
        self.tmp = self.path.parent / f".{self.path.name}.tmp-{os.getpid()}"
        self.splits: dict[str, SplitWriter] = {}
        self.root: zarr.Group | None = None

    def __enter__(self) -> StoreWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_temporaries(self.path)
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.root = zarr.open_group(str(self.tmp), mode="w")
        return self

    def split(self, name: str, frame_ids: list[str], map_shape: tuple[int, int] | None = None) -> SplitWriter:
        """Start the group of split ``name`` with ``frame_ids``; maps are padded to ``map_shape``."""
        assert self.root is not None, "use StoreWriter as a context manager"
        if name in self.splits:
            raise StoreError(f"split {name!r} written twice")
        writer = SplitWriter(self.root.create_group(name), self.schema, frame_ids, map_shape, self.shard_bytes)
        self.splits[name] = writer
        return writer

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        try:
            assert self.root is not None
            for split in self.splits.values():
                split.close()
            self.root.attrs.update({
                **self.attrs,
                "schema": self.schema.name,
                "version": self.schema.version,
                "producer": self.producer,
                "splits": {name: s.frame_ids for name, s in self.splits.items()},
            })  # fmt: skip
            consolidate(self.tmp)
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        _replace_dir(self.tmp, self.path)


def consolidate(path: str | Path) -> None:
    """Write consolidated metadata (one read opens the whole store)."""
    with warnings.catch_warnings():
        # zarr warns that consolidated metadata is not part of the v3 spec yet; we read it with zarr only.
        warnings.filterwarnings("ignore", message="Consolidated metadata", category=UserWarning)
        zarr.consolidate_metadata(str(path))


def _remove_stale_temporaries(path: Path) -> None:
    """Delete temporaries of ``path`` left by writers that were killed (their process is gone)."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        try:
            pid = int(tmp.name.rsplit("-", 1)[1])
            os.kill(pid, 0)
        except (ValueError, ProcessLookupError):
            shutil.rmtree(tmp, ignore_errors=True)
        except PermissionError:
            pass  # a live process of another user


def replace_dir(src: str | Path, dst: str | Path) -> None:
    """Move the complete directory ``src`` to ``dst``, replacing an existing ``dst`` (for a stage whose
    output is a folder of stores: build it at a temporary path, then call this)."""
    _replace_dir(Path(src), Path(dst))


@contextmanager
def _swap_in_on_success(staging: Path, dst: Path) -> Iterator[None]:
    """Replace ``dst`` by the complete folder ``staging`` when the body returns; remove ``staging`` and
    leave ``dst`` as it was when the body raises."""
    try:
        yield
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    _replace_dir(staging, dst)


@contextmanager
def staged_dir(dst: str | Path) -> Iterator[Path]:
    """Build a stage's output folder ``dst`` at a hidden temporary path beside it, then swap it in.

    Yields the empty staging folder (``.<name>.tmp`` next to ``dst``; a stale one from a killed run
    is removed first). When the ``with`` body returns, the staging folder replaces ``dst`` whole
    (:func:`replace_dir`); when it raises, ``dst`` is left exactly as it was and the staging folder is
    removed. Every stage that writes a folder output goes through this, so a killed or failing stage
    never leaves a half output at a declared path::

        with staged_dir(out_dir) as tmp:
            write_things(tmp / "car.zarr")
    """
    dst = Path(dst)
    staging = dst.parent / f".{dst.name}.tmp"
    if staging.exists() or staging.is_symlink():
        shutil.rmtree(staging) if staging.is_dir() and not staging.is_symlink() else staging.unlink()
    staging.mkdir(parents=True)
    with _swap_in_on_success(staging, dst):
        yield staging


@contextmanager
def writer_dir(dst: str | Path) -> Iterator[Path]:
    """Like :func:`staged_dir`, for a library function that writes a folder of plain files (not a zarr
    store) and may run beside another writer of the same kind: the staging folder is named for this
    process (``.<name>.tmp-<pid>`` beside ``dst``, as :class:`StoreWriter`'s), and the temporaries a
    killed writer left (``.<name>.tmp-<pid>``, ``.<name>.old-<pid>``) are removed once their process is
    gone. When the body returns, the staging folder replaces ``dst`` whole; when it raises, ``dst`` is
    left as it was and the staging folder is removed::

        with writer_dir(root) as tmp:
            (tmp / "ImageSets").mkdir()
    """
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(dst)
    for old in dst.parent.glob(f".{dst.name}.old-*"):
        try:
            os.kill(int(old.name.rsplit("-", 1)[1]), 0)
        except (ValueError, ProcessLookupError):
            shutil.rmtree(old, ignore_errors=True)
        except PermissionError:
            pass  # a live process of another user
    staging = dst.parent / f".{dst.name}.tmp-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    with _swap_in_on_success(staging, dst):
        yield staging


@contextmanager
def staged_file(dst: str | Path, durable: bool = False) -> Iterator[Path]:
    """Write the single file ``dst`` atomically: yields a temporary path beside it
    (``.<name>.tmp-<pid>``, parent folders created) for the body to write; when the body returns, it
    replaces ``dst`` in one rename, when it raises it is removed and ``dst`` is left as it was. So a
    killed writer leaves the previous file (or none), never a truncated one. ``durable``: also fsync
    the file before the rename and its folder after it (the rename survives a power cut)."""
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        if durable:
            _fsync(tmp, os.O_RDONLY)
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)
    if durable:
        _fsync(dst.parent, os.O_RDONLY)


def write_atomic(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` (text is UTF-8 encoded) to the file ``path`` through :func:`staged_file`."""
    with staged_file(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)


def _fsync(path: Path, flags: int) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _replace_dir(src: Path, dst: Path) -> None:
    """Move directory ``src`` to ``dst``, replacing an existing ``dst`` only once ``src`` is complete."""
    old = dst.parent / f".{dst.name}.old-{os.getpid()}"
    if dst.exists() or dst.is_symlink():
        os.replace(dst, old)
    os.replace(src, dst)
    if old.exists() or old.is_symlink():
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        else:
            old.unlink()


# --------------------------------------------------------------------------------------------------
# reading


class SplitReader:
    """Random access to the frames of one split of a store."""

    def __init__(self, group: zarr.Group, schema: StoreSchema, split: str, path: Path) -> None:
        self.group = group
        self.schema = schema
        self.split = split
        self.path = path
        self.frame_ids: list[str] = list(group.attrs["frame_ids"])  # type: ignore[arg-type]
        self._cache: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.frame_ids)

    def array(self, key: str) -> Any:
        """The raw zarr array at ``key`` (e.g. ``"left"`` or ``"lidar/values"``)."""
        return self.group[key]

    @property
    def map_shape(self) -> tuple[int, int]:
        """(Hmax, Wmax): the padded size of this split's maps."""
        maps = [a.name for a in self.schema.arrays if a.kind == "map" and self.has(a.name)]
        if not maps:
            raise StoreError(f"{self.path}: split {self.split!r} has no maps")
        shape = self.array(maps[0]).shape
        return int(shape[1]), int(shape[2])

    def has(self, name: str) -> bool:
        spec = self.schema.spec(name)
        key = f"{name}/offsets" if spec.kind == "ragged" else name
        return key in self.group

    def _small(self, key: str) -> np.ndarray:
        if key not in self._cache:
            self._cache[key] = self._read(key, ...)
        return self._cache[key]

    def _read(self, key: str, selection: Any, index: int | None = None) -> np.ndarray:
        """``array(key)[selection]``; a damaged chunk (truncated, bad checksum) is a StoreError naming the
        store, split, array and frame instead of a bare codec error."""
        try:
            return np.asarray(self.array(key)[selection])
        except StoreError:
            raise
        except Exception as exc:  # zarr and its codecs raise several types for damaged chunks
            frame = f" (frame {self.frame_ids[index]})" if index is not None and index < len(self.frame_ids) else ""
            raise StoreError(f"{self.path}: split {self.split!r}, array {key!r}{frame} cannot be read, the store is "
                             f"damaged (re-run the stage that wrote it): {type(exc).__name__}: {exc}") from exc  # fmt: skip

    def image_shape(self, index: int) -> tuple[int, int]:
        h, w = self._small("image_shape")[index]
        return int(h), int(w)

    def map(self, name: str, index: int) -> np.ndarray:
        """Frame ``index`` of map ``name`` cropped to its true (H, W[, C])."""
        self._expect(name, "map")
        h, w = self.image_shape(index)
        return self._read(name, (index, slice(0, h), slice(0, w)), index)

    def frame(self, name: str, index: int) -> np.ndarray:
        """Frame ``index`` of per-frame record ``name``."""
        self._expect(name, "frame")
        return self._small(name)[index]

    def all_frames(self, name: str) -> np.ndarray:
        """(N, ...) all per-frame records of ``name``."""
        self._expect(name, "frame")
        return self._small(name)

    def ragged(self, name: str, index: int, column: str | None = None) -> np.ndarray:
        """Rows of frame ``index`` of ragged array ``name`` (its first column unless ``column``)."""
        spec = self._expect(name, "ragged")
        col = column or spec.columns[0].name
        off = self._small(f"{name}/offsets")
        return self._read(f"{name}/{col}", slice(int(off[index]), int(off[index + 1])), index)

    def offsets(self, name: str) -> np.ndarray:
        self._expect(name, "ragged")
        return self._small(f"{name}/offsets")

    def _expect(self, name: str, kind: str) -> ArraySpec:
        spec = self.schema.spec(name)
        if spec.kind != kind:
            raise StoreError(f"{name} is a {spec.kind} array, not a {kind}")
        if not self.has(name):
            raise StoreError(f"{self.path}: split {self.split!r} has no array {name!r}")
        return spec


class StoreReader:
    """Opens a store, checking its schema name and version."""

    def __init__(self, path: str | Path, schema: StoreSchema) -> None:
        self.path = Path(path)
        if not (self.path / "zarr.json").is_file():
            raise StoreError(f"{self.path}: no zarr store here (did the producing stage run?)")
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Consolidated metadata", category=UserWarning)
                self.root = zarr.open_consolidated(str(self.path), mode="r")
        except Exception as exc:  # zarr raises several types for a damaged store; report them as one
            raise StoreError(f"{self.path}: cannot open store: {exc}") from exc
        attrs = dict(self.root.attrs)
        if attrs.get("schema") != schema.name:
            raise StoreError(f"{self.path}: schema is {attrs.get('schema')!r}, expected {schema.name!r}")
        if attrs.get("version") != schema.version:
            raise StoreError(
                f"{self.path}: schema {schema.name!r} version {attrs.get('version')} but this code reads "
                f"version {schema.version}; re-run the producing stage ({attrs.get('producer')})"
            )
        self.schema = schema
        self.attrs = attrs
        self.producer: str = str(attrs["producer"])
        splits: Any = attrs["splits"]
        self.split_ids: dict[str, list[str]] = {str(k): list(v) for k, v in splits.items()}

    @property
    def splits(self) -> list[str]:
        return list(self.split_ids)

    def split(self, name: str) -> SplitReader:
        if name not in self.split_ids:
            raise StoreError(f"{self.path}: no split {name!r}; it has {self.splits}")
        group = self.root[name]
        assert isinstance(group, zarr.Group)
        return SplitReader(group, self.schema, name, self.path)


def count_files(path: str | Path) -> int:
    """Number of files under a store directory (what DVC has to hash)."""
    return sum(len(files) for _, _, files in os.walk(path))


def schema_table(schema: StoreSchema) -> str:
    """Human-readable description of a schema's arrays (for docs and ``--help``)."""
    return "\n".join([f"{schema.name} v{schema.version}: {schema.doc}", *("  " + a.describe() for a in schema.arrays)])


# --------------------------------------------------------------------------------------------------
# schemas: every array exchanged between stages, declared once

LABEL_COLUMNS = (
    Column("values", "float32", (14,), "mixed",
           "KITTI label fields 1..14 in file order: truncated, occluded, alpha (rad), bbox l/t/r/b (px), "
           "h, w, l (m), x, y, z (m, rect frame, bottom centre), rotation_y (rad)"),
    Column("type", "uint8", (), "-", "class index into the root attribute 'classes'"),
)  # fmt: skip

FRAMES = StoreSchema(
    name="frames",
    version=1,
    doc="Ingested KITTI object frames (written by stage ingest).",
    arrays=(
        ArraySpec("left", "map", "uint8", (3,), "RGB", "image", "left colour image (image_2)"),
        ArraySpec("right", "map", "uint8", (3,), "RGB", "image", "right colour image (image_3)"),
        ArraySpec("calib", "frame", "float64", (81,), "px / m", "-",
                  "Calibration.as_array(): P0..P3, R0_rect, Tr_velo_to_cam, Tr_imu_to_velo"),
        ArraySpec("lidar", "ragged", frame="rect", doc="Velodyne scan converted to the rect frame",
                  columns=(Column("values", "float32", (4,), "m, -", "x, y, z (rect frame, m), reflectance"),)),
        ArraySpec("labels", "ragged", frame="rect", doc="KITTI labels (absent for the test split)",
                  columns=LABEL_COLUMNS, optional=True),
        ArraySpec("plane", "frame", "float64", (4,), "m", "rect",
                  "ground plane a x + b y + c z + d = 0, unit normal up (b < 0); NaN when unknown", optional=True),
        ArraySpec("semantic", "map", "uint8", (), "class id", "image",
                  "Cityscapes train-id label map of the left image (255 = unlabelled)", optional=True),
    ),
)  # fmt: skip

DEPTH_GT = StoreSchema(
    name="depth_gt",
    version=1,
    doc="LiDAR depth ground truth in the left image (written by stage depth_gt).",
    arrays=(
        ArraySpec("sparse", "map", "float32", (), "m", "image", "projected LiDAR depth, nearest point per pixel, 0 = none"),
        ArraySpec("dense", "map", "float32", (), "m", "image", "IP-Basic completed depth, 0 = unfilled"),
        ArraySpec("disparity", "map", "float32", (), "px", "image", "f_u * b / dense, 0 = invalid"),
        ArraySpec("valid", "map", "bool", (), "-", "image", "dense > 0"),
        ArraySpec("dense_right", "map", "float32", (), "m", "image",
                  "IP-Basic completed depth of the right image (LiDAR projected with P3), 0 = unfilled"),
        ArraySpec("disparity_right", "map", "float32", (), "px", "image",
                  "right-view GT disparity f_u * b / dense_right (for the swap-and-flip augmentation)"),
    ),
)  # fmt: skip

MASKS = StoreSchema(
    name="masks",
    version=1,
    doc="Instance masks of the left image (GT projection, segmentation network, or external label maps).",
    arrays=(
        ArraySpec("instance", "map", "uint16", (), "instance id", "image",
                  "0 = background; id k > 0 is row k - 1 of the frame's 'instances' table"),
        ArraySpec("instance_right", "map", "uint16", (), "instance id", "image",
                  "the same instances in the right image (GT masks only; ids as in 'instance')", optional=True),
        ArraySpec("probability", "map", "float32", (), "probability", "image",
                  "segmentation network's foreground probability 1 - p(background) (learned masks only)",
                  optional=True),
        ArraySpec("road", "map", "bool", (), "-", "image",
                  "road-class pixels, where the source labels road (external label maps only)", optional=True),
        ArraySpec("instances", "ragged", frame="-", doc="per-instance table of the frame",
                  columns=(Column("type", "uint8", (), "-", "class index into the root attribute 'classes'"),
                           Column("label_index", "int32", (), "-", "row of the frame's labels, -1 if none"),
                           Column("score", "float32", (), "-", "mask confidence (1 for GT masks)"))),
    ),
)  # fmt: skip

DISPARITY = StoreSchema(
    name="disparity",
    version=1,
    doc="Stereo network output at full resolution (written by stage infer_stereo).",
    arrays=(
        ArraySpec("disparity", "map", "float32", (), "px", "image", "predicted left-image disparity, 0 = invalid"),
        ArraySpec("confidence", "map", "float32", (), "probability", "image", "per-pixel confidence in [0, 1]"),
        ArraySpec("seconds", "frame", "float64", (), "s", "-", "network forward time of the frame"),
    ),
)  # fmt: skip

CLOUDS = StoreSchema(
    name="clouds",
    version=1,
    doc="Pseudo-LiDAR clouds of one class group: foreground and ground-plane points (written by stage clouds).",
    arrays=(
        ArraySpec("points", "ragged", frame="rect", doc="the frame's kept points",
                  columns=(Column("values", "float32", (4,), "m, -",
                                  "x, y, z (rect frame, m), 4th channel: stereo confidence in [0, 1] "
                                  "(or 1 / reflectance for LiDAR clouds)"),
                           Column("kind", "uint8", (), "-", "0 = foreground, 1 = ground"))),
        ArraySpec("plane", "frame", "float64", (4,), "m", "rect",
                  "ground plane a x + b y + c z + d = 0, unit normal up (b < 0), as KITTI planes/ files"),
        ArraySpec("plane_fallback", "frame", "bool", (), "-", "-", "True where the fit failed and the nominal plane is used"),
        ArraySpec("counts", "frame", "int64", (3,), "points", "-", "foreground, ground, total points of the frame"),
    ),
)  # fmt: skip

DETECTIONS = StoreSchema(
    name="detections",
    version=1,
    doc="3D detections of one class group (written by stage detect).",
    arrays=(
        ArraySpec("boxes", "ragged", frame="rect", doc="the frame's detections after NMS, best first",
                  columns=(Column("box", "float32", (7,), "m, rad",
                                  "h, w, l, x, y, z, ry (KITTI camera convention, bottom centre, rect frame)"),
                           Column("bbox", "float32", (4,), "px", "2D box l, t, r, b of the projected corners, clipped"),
                           Column("alpha", "float32", (), "rad", "observation angle"),
                           Column("score", "float32", (), "-", "detection confidence"),
                           Column("type", "uint8", (), "-", "class index into the root attribute 'classes'"))),
        ArraySpec("seconds", "frame", "float64", (), "s", "-", "detector time of the frame"),
    ),
)  # fmt: skip

SCHEMAS = {s.name: s for s in (FRAMES, DEPTH_GT, MASKS, DISPARITY, CLOUDS, DETECTIONS)}
