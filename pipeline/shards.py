"""Fan-out of the per-frame stages by shard: which frames a shard holds, where its outputs live, and
the merge of shard stores into the one store that later stages read.

With ``fanout.shards: [0, 1, ..., n-1]`` every split of N frames is cut into n contiguous blocks (the
sizes of :func:`numpy.array_split`: the first N % n blocks hold one frame more), and shard k holds
block k of every split. Per-frame seeds use a frame's index in its split, never its index in the
shard, so the merged output is the same for any number of shards (tested).

Shard k of an output directory ``D`` lives in ``D_shards/k`` (``D_shards/<group>/k`` for outputs
kept per class group), beside ``D`` and never inside it, so a stage that depends on ``D`` does not
hash the shards, and the merge stage depends on ``D_shards`` as a whole.

(These shards are blocks of frames, one per stage; the shards of ``profile.shard_mb`` are zarr's
grouping of chunks into files inside one store.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.store import (
    DEFAULT_SHARD_BYTES,
    SplitReader,
    StoreError,
    StoreReader,
    StoreSchema,
    StoreWriter,
)

#: Root attributes every store writer sets itself (never copied from a shard store).
_WRITER_ATTRS = ("schema", "version", "producer", "splits")


@dataclass(frozen=True)
class FanoutConfig:
    """Params section ``fanout``: the shard ids of the fanned-out stages, ``[0, 1, ..., n-1]``."""

    shards: list[int] = field(default_factory=lambda: [0])

    def __post_init__(self) -> None:
        if list(self.shards) != list(range(len(self.shards))) or not self.shards:
            raise ValueError(f"params key 'fanout.shards' must be the list [0, 1, ..., n-1] with n >= 1, "
                             f"got {list(self.shards)}")  # fmt: skip

    @property
    def count(self) -> int:
        return len(self.shards)

    def check(self, shard: int) -> int:
        """``shard`` if it is one of ``shards``, else a ValueError naming the valid ids."""
        if shard not in self.shards:
            raise ValueError(f"shard {shard} is not one of fanout.shards {list(self.shards)}")
        return shard


def shard_range(n: int, shard: int, count: int) -> range:
    """Indices (into a split of ``n`` frames) of shard ``shard`` of ``count``: contiguous, in order,
    sizes as :func:`numpy.array_split` (``n // count`` frames, one more for the first ``n % count``)."""
    if count < 1 or not 0 <= shard < count:
        raise ValueError(f"shard {shard} of {count}: need 0 <= shard < count")
    base, extra = divmod(n, count)
    start = shard * base + min(shard, extra)
    return range(start, start + base + (1 if shard < extra else 0))


def shard_frames(split_ids: dict[str, list[str]], shard: int, count: int) -> dict[str, range]:
    """Per split, the range of frame indices that shard ``shard`` of ``count`` holds."""
    return {s: shard_range(len(ids), shard, count) for s, ids in split_ids.items()}


def shard_dir(out: str | Path, shard: int, group: str | None = None) -> Path:
    """Where shard ``shard`` of output directory ``out`` is written: ``<out>_shards[/<group>]/<shard>``."""
    root = shards_root(out)
    return (root / group if group is not None else root) / str(int(shard))


def shards_root(out: str | Path) -> Path:
    """``<out>_shards``: the directory of every shard of ``out`` (the merge stage's dependency)."""
    out = Path(out)
    return out.with_name(f"{out.name}_shards")


def read_frame(reader: SplitReader, index: int) -> dict[str, Any]:
    """Every array of frame ``index`` that the split holds, as :meth:`SplitWriter.write` takes them:
    maps at their true size, per-frame records, ragged arrays as dicts of columns."""
    values: dict[str, Any] = {}
    for spec in reader.schema.arrays:
        if not reader.has(spec.name):
            continue  # an optional array the writer did not write
        if spec.kind == "ragged":
            values[spec.name] = {c.name: reader.ragged(spec.name, index, c.name) for c in spec.columns}
        else:
            values[spec.name] = reader.map(spec.name, index) if spec.kind == "map" else reader.frame(spec.name, index)
    return values


def merge_stores(parts: list[Path], out: str | Path, schema: StoreSchema, producer: str,
                 expected: dict[str, list[str]], map_shapes: dict[str, tuple[int, int]] | None = None,
                 attrs: dict[str, Any] | None = None, drop_attrs: tuple[str, ...] = (),
                 shard_bytes: int = DEFAULT_SHARD_BYTES) -> None:  # fmt: skip
    """Concatenate the shard stores ``parts`` (in shard order) into one store ``out``.

    Every part must hold the splits of ``expected`` and, concatenated, exactly its frame ids in order
    (else a :class:`StoreError` naming the part and the split). Maps are padded to ``map_shapes[split]``
    (default: the first part's padded size). The root attributes are the first part's (less
    ``drop_attrs``), updated with ``attrs``. ``out`` is built at a temporary path and renamed into place,
    so a failed merge leaves the previous ``out`` (or none).
    """
    if not parts:
        raise ValueError(f"{out}: no shard stores to merge")
    readers = [StoreReader(p, schema) for p in parts]
    for p, r in zip(parts, readers, strict=True):
        missing = [s for s in expected if s not in r.splits]
        if missing:
            raise StoreError(f"{p}: shard store has no split {missing[0]!r}; re-run the stage that wrote it")
    root_attrs = {k: v for k, v in readers[0].attrs.items() if k not in _WRITER_ATTRS and k not in drop_attrs}
    root_attrs.update(attrs or {})
    with StoreWriter(out, schema, producer=producer, attrs=root_attrs, shard_bytes=shard_bytes) as store:
        for split, ids in expected.items():
            held = [r.split_ids[split] for r in readers]
            start = 0
            for p, part_ids in zip(parts, held, strict=True):
                if part_ids != ids[start : start + len(part_ids)]:
                    raise StoreError(f"{p}: split {split!r} holds frames {_span(part_ids)} where the shards "
                                     f"should continue with {_span(ids[start : start + len(part_ids)])}; "
                                     f"re-run the shard stages with the same fanout.shards")  # fmt: skip
                start += len(part_ids)
            if start != len(ids):
                raise StoreError(f"{out}: the {len(parts)} shards hold {start} of the {len(ids)} frames of split "
                                 f"{split!r}; re-run the shard stages with the same fanout.shards")  # fmt: skip
            first = readers[0].split(split)
            shape = (map_shapes or {}).get(split) or (first.map_shape if schema.has_maps else None)
            writer = store.split(split, ids, map_shape=shape)
            index = 0
            for r in readers:
                part = r.split(split)
                for i in range(len(part)):
                    writer.write(index, **read_frame(part, i))
                    index += 1


def _span(ids: list[str]) -> str:
    if not ids:
        return "(none)"
    return ids[0] if len(ids) == 1 else f"{ids[0]}..{ids[-1]} ({len(ids)})"
