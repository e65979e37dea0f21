"""Loading original HD3 stereo checkpoints (ucbdrive/hd3 ``hd3s_*.pth``) into :class:`HD3Stereo`.

The published training script saves ``{"state_dict": DataParallel(HD3Model).state_dict(), ...}``,
so keys read ``module.hd3net.<part>``. The parts and where they go here:

=============================================  =============================================
published                                      this package
=============================================  =============================================
``encoder.base.base_layer.*``                  ``backbone.dla.stem.*``
``encoder.base.level{i}.*``                    ``backbone.dla.level{i}.*`` (same tree names)
``encoder.dla_up.ida_{i}.proj_{j}.*``          ``backbone.up.stages.{i}.proj.{j}.*``
``encoder.dla_up.ida_{i}.up_{j}.*``            ``backbone.up.stages.{i}.up.{j}.*``
``encoder.dla_up.ida_{i}.node_{j}.*``          ``backbone.up.stages.{i}.nodes.{j-1}.*``
``cost_bn_{l}.*``                              ``cost_bn.{l}.*``
``Decoder_{l}.mapping.*`` / ``.cls.*`` /       ``decoders.{b}.{l}.body.*`` / ``.density_head.*`` /
``.up.*`` (``shortcut.0`` -> ``shortcut``)     ``.embed_head.*``, for every chain b
=============================================  =============================================

Every published decoder tensor is copied into each decoder chain, so both split decoders start
from the same weights (as the paper trains them). The 1x1 projections of depth-2 DLA trees, which
the published network builds but never uses (see :mod:`pipeline.stereo.backbone`), are dropped by
name. Anything else that does not line up -- a key with no place, a model tensor left unfilled, a
shape that differs -- raises :class:`HD3CheckpointError` listing all of them; there is no partial
load. Only the plain HDA-decoder model matches (not the ``hd3sc_*`` context variant), at width 1.0
with the published depth and corr_range.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from pipeline.stereo.backbone import Tree

_MAX_LISTED = 25


class HD3CheckpointError(ValueError):
    """A checkpoint that does not match the model; the message lists every mismatching key."""


def _node_rule(m: re.Match[str]) -> str:
    return f"backbone.up.stages.{m[1]}.nodes.{int(m[2]) - 1}.{m[3]}"


_BACKBONE_RULES: list[tuple[re.Pattern[str], str | Callable[[re.Match[str]], str]]] = [
    (re.compile(r"^encoder\.base\.base_layer\.(.+)$"), r"backbone.dla.stem.\1"),
    (re.compile(r"^encoder\.base\.(level\d+\..+)$"), r"backbone.dla.\1"),
    (re.compile(r"^encoder\.dla_up\.ida_(\d+)\.proj_(\d+)\.(.+)$"), r"backbone.up.stages.\1.proj.\2.\3"),
    (re.compile(r"^encoder\.dla_up\.ida_(\d+)\.up_(\d+)\.(.+)$"), r"backbone.up.stages.\1.up.\2.\3"),
    (re.compile(r"^encoder\.dla_up\.ida_(\d+)\.node_(\d+)\.(.+)$"), _node_rule),
    (re.compile(r"^cost_bn_(\d+)\.(.+)$"), r"cost_bn.\1.\2"),
]
_DECODER = re.compile(r"^Decoder_(\d+)\.(mapping|cls|up)\.(.+)$")
_DECODER_PARTS = {"mapping": "body", "cls": "density_head", "up": "embed_head"}


def _strip_prefixes(key: str) -> str:
    for prefix in ("module.", "hd3net."):
        key = key.removeprefix(prefix)
    return key


def published_to_local(key: str, num_chains: int) -> list[str]:
    """Names in this package's model of one published key (several for split decoders; [] = none)."""
    k = _strip_prefixes(key)
    for pattern, repl in _BACKBONE_RULES:
        if pattern.match(k):
            return [pattern.sub(repl, k)]
    m = _DECODER.match(k)
    if m is None:
        return []
    rest = m[3].replace("shortcut.0.", "shortcut.")
    return [f"decoders.{b}.{m[1]}.{_DECODER_PARTS[m[2]]}.{rest}" for b in range(num_chains)]


def _is_unused_tree_projection(local_key: str, model: nn.Module) -> bool:
    """True for the published ``project`` of a DLA tree deeper than 1 (built there, never used)."""
    head, sep, _ = local_key.partition(".project.")
    if not sep:
        return False
    try:
        module = model.get_submodule(head)
    except AttributeError:
        return False
    return isinstance(module, Tree) and module.depth > 1


def _listing(title: str, items: list[str]) -> str:
    shown = "\n    ".join(items[:_MAX_LISTED])
    more = f"\n    ... and {len(items) - _MAX_LISTED} more" if len(items) > _MAX_LISTED else ""
    return f"  {title} ({len(items)}):\n    {shown}{more}"


def map_hd3_state_dict(state_dict: Mapping[str, torch.Tensor], model: nn.Module, source: str = "checkpoint"
                       ) -> dict[str, torch.Tensor]:
    """Translate a published HD3 stereo state dict to a complete state dict of ``model``.

    ``model``: an :class:`~pipeline.stereo.model.HD3Stereo` (its ``decoders`` attribute tells how
    many chains to fill). Raises :class:`HD3CheckpointError` naming ``source`` and listing unmatched,
    unfilled and shape-mismatched keys.
    """
    own = model.state_dict()
    num_chains = len(getattr(model, "decoders", [None]))
    mapped: dict[str, torch.Tensor] = {}
    unexpected, mismatched = [], []
    for key, tensor in state_dict.items():
        targets = published_to_local(key, num_chains)
        if not targets:
            unexpected.append(key)
        for t in targets:
            if t not in own:
                if not _is_unused_tree_projection(t, model):
                    unexpected.append(f"{key} (-> {t})")
            elif tuple(own[t].shape) != tuple(tensor.shape):
                shapes = f"checkpoint {tuple(tensor.shape)}, model {tuple(own[t].shape)}"
                mismatched.append(f"{key} -> {t}: {shapes}")
            else:
                mapped[t] = tensor
    has_counters = any(k.endswith("num_batches_tracked") for k in state_dict)
    missing = [k for k in own if k not in mapped and (has_counters or not k.endswith("num_batches_tracked"))]
    if unexpected or missing or mismatched:
        parts = [f"{source} does not match the HD3 stereo model:"]
        if unexpected:
            parts.append(_listing("unexpected keys", unexpected))
        if missing:
            parts.append(_listing("model tensors the checkpoint does not fill", missing))
        if mismatched:
            parts.append(_listing("shape mismatches", mismatched))
        if any("dc_conv" in k for k in state_dict):
            parts.append("  hint: context-module checkpoints (hd3sc_*) are not supported; use hd3s_*")
        if mismatched:
            parts.append("  hint: only width 1.0, the DLA-34 depth and corr_range (4,)*6 from stride 64 match HD3")
        raise HD3CheckpointError("\n".join(parts))
    for k in own:  # BN counters absent from very old checkpoints: start them at zero
        mapped.setdefault(k, torch.zeros_like(own[k]))
    return mapped


def load_hd3_checkpoint(model: nn.Module, checkpoint: Mapping[str, Any], source: str = "checkpoint") -> None:
    """Load a published HD3 stereo checkpoint (``{"state_dict": ...}`` or the state dict itself).

    Both split decoder chains receive the published decoder weights. Raises
    :class:`HD3CheckpointError` on any mismatch; on success every model tensor was replaced.
    """
    state = checkpoint.get("state_dict", checkpoint)
    if not isinstance(state, Mapping) or not all(torch.is_tensor(v) for v in state.values()):
        raise HD3CheckpointError(f"{source}: expected a state dict of tensors (or a dict with 'state_dict')")
    first_level = getattr(getattr(model, "config", None), "first_level", 0)
    if first_level:
        raise HD3CheckpointError(f"{source}: HD3's decoders start at stride 64; this model skips {first_level} "
                                 f"coarse level(s) (profile.stereo.first_level must be 0 to load it)")  # fmt: skip
    model.load_state_dict(map_hd3_state_dict(state, model, source), strict=True)


def read_hd3_checkpoint(path: str | Path) -> Mapping[str, Any]:
    """Read a ``.pth`` checkpoint on the CPU (tensors and plain containers only)."""
    p = Path(path)
    if not p.is_file():
        raise HD3CheckpointError(f"{p}: checkpoint file not found")
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated or foreign file: say which one
        raise HD3CheckpointError(f"{p}: cannot read checkpoint ({err})") from err
    if not isinstance(obj, Mapping):
        raise HD3CheckpointError(f"{p}: checkpoint is a {type(obj).__name__}, expected a dict")
    return obj
