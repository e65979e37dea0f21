"""Metrics files: strict JSON (NaN and infinities become null, numpy scalars become numbers)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.store import write_atomic


def to_jsonable(value: Any) -> Any:
    """``value`` with numpy scalars/arrays turned into Python numbers/lists and non-finite floats into None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented strict JSON (DVC's metrics readers reject NaN), creating parent dirs.

    The text goes to a temporary file beside ``path`` that replaces it in one rename
    (:func:`pipeline.store.write_atomic`): a killed writer leaves the previous file (or none), never a
    truncated one."""
    write_atomic(Path(path), json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
