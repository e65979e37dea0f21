"""Training checkpoints and final model files: atomic writes, checked reads, never a partial load.

Two file formats, both ``torch.save`` archives of a plain dict (tensors, numbers, strings, lists,
dicts only, so they load with ``torch.load(weights_only=True)``):

Training checkpoint (``<checkpoint_dir>/last.pt``, written by :func:`pipeline.train.fit`)::

    format      "cg-stereo-train-checkpoint"
    version     1
    model       state dict of the bare model (never the DDP wrapper: no "module." prefix)
    optimizer   optimizer state dict
    scheduler   LR scheduler state dict
    progress    {"step": optimizer steps done, "epoch": epoch index being trained,
                 "position": batches of that epoch done, "completed": bool, ...running sums}
    run         the settings that shape the trajectory (seed, batch size, lr, ...): a resume with
                other values is refused
    history     list of per-epoch records (train means, val metrics)

Model file (e.g. ``data/models/stereo_car.pt``, written by :func:`save_model`)::

    format      "cg-stereo-model"
    version     1
    state_dict  state dict of the bare model
    meta        JSON-compatible dict chosen by the writer, e.g. {"config": {...}} with the arguments
                that rebuild the model, so an inference stage can construct it before loading

Writes go to a temporary file in the same folder, are fsync'ed and renamed over the target
(``os.replace``), so a killed process leaves either the old file or the new one. Reads check the
format, then check every key and shape against the model *before* copying anything, so a mismatch
raises :class:`~pipeline.train.errors.CheckpointError` naming the file and leaves the model untouched.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from pipeline.store import staged_file
from pipeline.train.errors import CheckpointError

CHECKPOINT_FORMAT = "cg-stereo-train-checkpoint"
MODEL_FORMAT = "cg-stereo-model"
FORMAT_VERSION = 1
_MAX_LISTED = 8  # keys named in an error message before "... and N more"


def atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save(obj)`` to ``path`` through a temporary file, fsync'd and renamed over it
    (:func:`pipeline.store.staged_file`)."""
    with staged_file(path, durable=True) as tmp, open(tmp, "wb") as fobj:  # fsync'd file and rename
        torch.save(obj, fobj)


def read_archive(path: Path, expected_format: str | None = None) -> dict[str, Any]:
    """Load one of this package's files as a dict, checking its format tag and version.

    ``expected_format`` None accepts either format. Raises :class:`CheckpointError` for a missing,
    truncated or foreign file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "file does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError, OSError) as err:
        raise CheckpointError(path, f"cannot be read (truncated or not a torch file): {err}") from err
    if not isinstance(data, dict) or data.get("format") not in (CHECKPOINT_FORMAT, MODEL_FORMAT):
        raise CheckpointError(path, f"not a {CHECKPOINT_FORMAT} or {MODEL_FORMAT} file")
    if expected_format is not None and data["format"] != expected_format:
        raise CheckpointError(path, f"is a {data['format']} file, expected a {expected_format} file")
    if data.get("version") != FORMAT_VERSION:
        raise CheckpointError(path, f"format version {data.get('version')!r}, expected {FORMAT_VERSION}")
    return data


def _listed(keys: list[str]) -> str:
    shown = ", ".join(keys[:_MAX_LISTED])
    more = len(keys) - _MAX_LISTED
    return shown + (f" ... and {more} more" if more > 0 else "")


def check_state_dict(
    model: nn.Module, state: Mapping[str, Any], path: Path, strict: bool = True
) -> tuple[list[str], list[str]]:
    """Check ``state`` against ``model``'s own state dict without changing the model.

    Shape mismatches are always an error; missing and unexpected keys are an error when ``strict``.
    Returns the (missing, unexpected) key lists.
    """
    if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(path, "the stored weights are not a state dict of tensors")
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong_shape = [
        f"{k} (file {tuple(state[k].shape)}, model {tuple(own[k].shape)})"
        for k in own
        if k in state and state[k].shape != own[k].shape
    ]
    problems = []
    if wrong_shape:
        problems.append(f"shape mismatch for {_listed(wrong_shape)}")
    if strict and missing:
        problems.append(f"missing keys {_listed(missing)}")
    if strict and unexpected:
        problems.append(f"unexpected keys {_listed(unexpected)}")
    if problems:
        raise CheckpointError(path, f"does not match {type(model).__name__}: " + "; ".join(problems))
    return missing, unexpected


def load_weights(
    model: nn.Module, state: Mapping[str, torch.Tensor], path: Path, strict: bool = True
) -> None:
    """Check, then copy ``state`` into ``model`` (all or nothing)."""
    check_state_dict(model, state, path, strict=strict)
    model.load_state_dict(state, strict=strict)


def load_checkpoint(path: Path, model: nn.Module, strict: bool = True) -> dict[str, Any]:
    """Load only the weights of a training checkpoint or a model file into ``model``.

    For inference stages. Returns the file's meta dict (a model file) or its progress dict
    (a training checkpoint: step, epoch, position, completed).
    """
    data = read_archive(path)
    if data["format"] == CHECKPOINT_FORMAT:
        load_weights(model, data["model"], path, strict=strict)
        return dict(data["progress"])
    load_weights(model, data["state_dict"], path, strict=strict)
    return dict(data["meta"])


def save_model(path: Path, model: nn.Module, meta: Mapping[str, Any] | None = None) -> None:
    """Write a final model file: the bare model's weights (on CPU) and a JSON-compatible ``meta`` dict."""
    meta = dict(meta or {})
    try:
        json.dumps(meta)
    except (TypeError, ValueError) as err:
        raise ValueError(f"model meta for {path} must be JSON-compatible: {err}") from err
    bare = model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model
    state = {k: v.detach().cpu() for k, v in bare.state_dict().items()}
    atomic_torch_save(
        {"format": MODEL_FORMAT, "version": FORMAT_VERSION, "state_dict": state, "meta": meta}, path
    )


def read_model_meta(path: Path) -> dict[str, Any]:
    """The meta dict of a model file, e.g. to rebuild the model before :func:`load_model`."""
    return dict(read_archive(path, MODEL_FORMAT)["meta"])


def load_model(path: Path, model: nn.Module, strict: bool = True) -> dict[str, Any]:
    """Load a model file written by :func:`save_model` into ``model``; returns its meta dict."""
    data = read_archive(path, MODEL_FORMAT)
    load_weights(model, data["state_dict"], path, strict=strict)
    return dict(data["meta"])
