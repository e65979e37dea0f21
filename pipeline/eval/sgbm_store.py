"""The classical stereo baseline as a disparity store: OpenCV's StereoSGBM on every frame, so its
pseudo-LiDAR clouds go through the same detector recipe as the network's (``clouds.source=sgbm``).

The disparity is the one ``stereo.json`` scores for SGBM (:func:`pipeline.eval.stereo_baselines.sgbm_disparity`:
no-match pixels filled along their row with the farther neighbour); the confidence is 1 where SGBM
found a match and 0 where the row fill put a value, so a detector that reads the 4th channel can tell
them apart. Shapes: (H, W) float32 per frame, px of the left image.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.stereo_baselines import SgbmSettings, sgbm_disparity
from pipeline.framewise import map_frames
from pipeline.store import DEFAULT_SHARD_BYTES, DISPARITY, FRAMES, StoreReader

#: the SGBM store of a disparity folder: ``<disparity_dir>_sgbm.zarr`` (dvc.yaml names the same path)
SGBM_SUFFIX = "_sgbm.zarr"


def sgbm_store_path(disparity_dir: str | Path) -> Path:
    """The SGBM disparity store that sits beside the network's disparity folder ``disparity_dir``."""
    d = Path(disparity_dir)
    return d.with_name(d.name + SGBM_SUFFIX)


def _frame(frames: str, settings: SgbmSettings, split: str, index: int) -> dict[str, Any]:
    fr = StoreReader(frames, FRAMES).split(split)
    left, right = fr.map("left", index), fr.map("right", index)
    start = time.perf_counter()
    disparity, missing = sgbm_disparity(left, right, settings)
    seconds = time.perf_counter() - start
    return {"disparity": disparity, "confidence": np.where(missing, 0.0, 1.0).astype(np.float32),
            "seconds": np.float64(seconds)}  # fmt: skip


def write_sgbm_store(frames: str | Path, out: str | Path, settings: SgbmSettings, splits: list[str] | None = None,
                     workers: int = 1, shard_bytes: int = DEFAULT_SHARD_BYTES, progress: bool = True) -> dict[str, int]:  # fmt: skip
    """Write the ``disparity`` store ``out`` with SGBM's disparity and match confidence for every frame
    of ``splits`` (default: every split of the frames store); returns the frame count per split."""
    fstore = StoreReader(frames, FRAMES)
    chosen = splits or list(fstore.splits)
    for s in chosen:
        if s not in fstore.splits:
            raise ValueError(f"{frames}: no split {s!r} (it has {sorted(fstore.splits)})")
    ids = {s: fstore.split_ids[s] for s in chosen}
    map_frames(partial(_frame, str(frames), settings), out, DISPARITY, "sgbm", ids,
               map_shapes={s: fstore.split(s).map_shape for s in chosen},
               attrs={"method": "opencv_sgbm", "settings": {k: getattr(settings, k) for k in settings.__dataclass_fields__},
                      "confidence": "1 = SGBM match, 0 = filled along the row"},
               workers=workers, shard_bytes=shard_bytes, progress=progress)  # fmt: skip
    return {s: len(v) for s, v in ids.items()}
