"""Run a per-frame function over every frame of some splits and stream the results into a new store.

The function runs in worker processes (it must be picklable: a module-level function, possibly wrapped
in ``functools.partial``) and returns the arrays of one frame as a dict; this process writes them in
order, so memory stays bounded by a few frames. ``on_result`` sees each result too (for statistics).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from pipeline.parallel import ordered_map
from pipeline.progress import track
from pipeline.store import DEFAULT_SHARD_BYTES, StoreSchema, StoreWriter

FrameFn = Callable[[str, int], dict[str, Any]]


def _call(fn: FrameFn, split: str, index: int) -> dict[str, Any]:
    return fn(split, index)


def map_frames(
    fn: FrameFn,
    out: str | Path,
    schema: StoreSchema,
    producer: str,
    splits: dict[str, list[str]],
    map_shapes: dict[str, tuple[int, int]] | None = None,
    attrs: dict[str, Any] | None = None,
    workers: int = 1,
    shard_bytes: int = DEFAULT_SHARD_BYTES,
    progress: bool = True,
    on_result: Callable[[str, int, dict[str, Any]], None] | None = None,
) -> None:
    """Write ``out`` with ``fn(split, i)`` for every frame ``i`` of every split (frame ids in ``splits``).

    Result keys starting with ``_`` are passed to ``on_result`` but not written.
    """
    with StoreWriter(out, schema, producer=producer, attrs=attrs, shard_bytes=shard_bytes) as store:
        for split, frame_ids in splits.items():
            shape = map_shapes[split] if map_shapes else None
            writer = store.split(split, frame_ids, map_shape=shape)
            results = ordered_map(partial(_call, fn, split), range(len(frame_ids)), workers)
            for i, result in enumerate(track(results, f"{producer} {split}", total=len(frame_ids), enabled=progress)):
                if on_result is not None:
                    on_result(split, i, result)
                writer.write(i, **{k: v for k, v in result.items() if not k.startswith("_")})
