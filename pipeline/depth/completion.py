"""``complete``: the one entry point to depth completion, choosing the IP-Basic variant by name.

Options are passed by their published IP-Basic names (see :class:`FastOptions` and
:class:`MultiscaleOptions` for the names and defaults); an option the chosen variant does not have is
a TypeError naming it, a bad value a ValueError.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, overload

import numpy as np

from pipeline.depth.ip_basic import FastOptions, MultiscaleOptions, fill_in_fast, fill_in_multiscale

Method = Literal["fast", "multiscale"]
METHODS: tuple[str, ...] = ("fast", "multiscale")


def make_options(method: str, **options: Any) -> FastOptions | MultiscaleOptions:
    """The validated options record of ``method`` with ``options`` overriding the published defaults."""
    if method not in METHODS:
        raise ValueError(f"unknown completion method {method!r}; expected one of {METHODS}")
    cls: type[FastOptions | MultiscaleOptions] = FastOptions if method == "fast" else MultiscaleOptions
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise TypeError(
            f"unknown option(s) {', '.join(map(repr, unknown))} for method {method!r}; "
            f"valid options: {', '.join(sorted(known))}"
        )
    return cls(**options)


@overload
def complete(
    sparse: np.ndarray,
    method: Method | str = ...,
    return_intermediates: Literal[False] = ...,
    **options: Any,
) -> np.ndarray: ...


@overload
def complete(
    sparse: np.ndarray,
    method: Method | str = ...,
    *,
    return_intermediates: Literal[True],
    **options: Any,
) -> tuple[np.ndarray, dict[str, np.ndarray]]: ...


def complete(
    sparse: np.ndarray,
    method: Method | str = "multiscale",
    return_intermediates: bool = False,
    **options: Any,
) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]:
    """Dense depth from a (H, W) sparse depth map (metres, 0 = no measurement) with IP-Basic.

    ``method``: "fast" or "multiscale" (the published ``fill_in_fast`` / ``fill_in_multiscale``);
    a plain ``str`` from a config is accepted and checked here (ValueError otherwise).
    ``options``: published option names, e.g. ``max_depth=100.0``, ``extrapolate=True``,
    ``blur_type="gaussian"``, ``custom_kernel="FULL_KERNEL_5"`` (fast) or
    ``dilation_kernel_near="CROSS_KERNEL_7"`` (multiscale).

    Returns the (H, W) float32 dense depth in metres (>= 0, 0 where nothing could be filled); with
    ``return_intermediates=True`` also an ordered dict of every step's (H, W) float32 map. The input is
    never modified.
    """
    opts = make_options(method, **options)
    if isinstance(opts, FastOptions):
        dense, steps = fill_in_fast(sparse, opts, record=return_intermediates)
    else:
        dense, steps = fill_in_multiscale(sparse, opts, record=return_intermediates)
    return (dense, steps) if return_intermediates else dense
