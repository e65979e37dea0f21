"""Stereo inference over stores: disparity + confidence for every frame of some splits (or one shard
of them), written as ``disparity`` stores.

The network half of the fanned-out stage ``infer_stereo`` (:mod:`pipeline.shards`): :func:`infer_shard`
writes one shard's folder of group stores, built beside the old one and swapped in whole
(:func:`pipeline.store.staged_dir`); :func:`pipeline.stereo.score.merge_and_score` merges the shards and
scores them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from pipeline.jsonio import write_json
from pipeline.masks.gt import foreground_mask
from pipeline.progress import track
from pipeline.shards import shard_dir, shard_frames
from pipeline.stereo.inference import predict_disparity
from pipeline.stereo.model import HD3Stereo
from pipeline.stereo.persist import load_stereo_model
from pipeline.store import DEFAULT_SHARD_BYTES, DISPARITY, FRAMES, MASKS, StoreReader, StoreWriter, staged_dir


def infer_store(model: HD3Stereo, classes: list[str], frames: str | Path, masks: str | Path, out: str | Path,
                splits: list[str], producer: str, device: str | torch.device = "cpu",
                shard_bytes: int = DEFAULT_SHARD_BYTES, progress: bool = True,
                frame_ranges: dict[str, range] | None = None) -> None:  # fmt: skip
    """Write the ``disparity`` store ``out`` (disparity, confidence and forward seconds per frame) for
    ``splits`` (scored by :func:`pipeline.stereo.score.evaluate_store`).

    Test-time masks (input of split models) come from ``masks``. ``frame_ranges``: per split, the frame
    indices to write (one shard, :mod:`pipeline.shards`; default every frame); maps stay padded to the
    split's size in ``frames``, so shard stores merge into the store of the whole split.
    """
    fr_store = StoreReader(frames, FRAMES)
    mk_store = StoreReader(masks, MASKS)
    with StoreWriter(out, DISPARITY, producer=producer, attrs={"classes": classes}, shard_bytes=shard_bytes) as st:
        for split in splits:
            fr, mk = fr_store.split(split), mk_store.split(split)
            if mk.frame_ids != fr.frame_ids:
                raise ValueError(f"{masks}: split {split!r} frames differ from {frames}")
            indices = frame_ranges[split] if frame_ranges is not None else range(len(fr))
            writer = st.split(split, [fr.frame_ids[i] for i in indices], map_shape=fr.map_shape)
            for j, i in enumerate(track(indices, f"{producer} {split}", enabled=progress)):
                fg = foreground_mask(mk.map("instance", i), mk.ragged("instances", i, "type"), classes)
                disp, conf, seconds = predict_disparity(model, fr.map("left", i), fr.map("right", i), fg, device)
                writer.write(j, disparity=disp, confidence=conf, seconds=np.float64(seconds))


def infer_shard(models: Mapping[str, Path], groups: Mapping[str, list[str]], frames: str | Path, masks: str | Path,
                out: str | Path, splits: list[str], shard: int, count: int, device: str = "cpu",
                shard_bytes: int = DEFAULT_SHARD_BYTES) -> dict[str, range]:  # fmt: skip
    """Shard ``shard`` of ``count`` (:func:`pipeline.shards.shard_frames`): the network ``models[g]`` of
    every class group ``g`` (``groups[g]`` its classes) on the shard's frames of ``splits``, written as
    ``shard_dir(out, shard)``/<g>.zarr with ``shard.json`` (shard, count, frame range per split),
    swapped in whole. Returns the frame range of each split."""
    ranges = shard_frames({s: StoreReader(frames, FRAMES).split_ids[s] for s in splits}, shard, count)
    with staged_dir(shard_dir(out, shard)) as tmp:
        for group, classes in groups.items():
            model, _ = load_stereo_model(models[group], device)
            infer_store(model, classes, frames, masks, tmp / f"{group}.zarr", splits, producer="infer_stereo",
                        device=device, shard_bytes=shard_bytes, frame_ranges=ranges)  # fmt: skip
        write_json(tmp / "shard.json", {"shard": shard, "of": count,
                                        "frames": {s: [r.start, r.stop] for s, r in ranges.items()}})  # fmt: skip
    return ranges
