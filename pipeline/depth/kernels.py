"""Morphology kernels of IP-Basic (Ku, Harakeh, Waslander, CRV 2018), looked up by their published names.

Config files name kernels by string (``"DIAMOND_KERNEL_5"``); :func:`get_kernel` turns a name into the
(k, k) uint8 0/1 array that OpenCV's morphology functions take. The set of names is the published one:

* ``FULL_KERNEL_{3,5,7,9,31}`` -- all ones (a square);
* ``CROSS_KERNEL_{3,5,7}`` -- the centre row and column (a plus sign);
* ``DIAMOND_KERNEL_{5,7}`` -- the L1 ball, ``|dr| + |dc| <= k // 2`` (``DIAMOND_KERNEL_5`` is the
  "custom" 5x5 diamond that the fast variant dilates with first). A 3x3 diamond is ``CROSS_KERNEL_3``.

Kernels are rebuilt on each call (a few bytes), so no caller can mutate a shared array.
"""

from __future__ import annotations

import numpy as np


def full_kernel(size: int) -> np.ndarray:
    """(size, size) uint8 square of ones."""
    return np.ones((size, size), dtype=np.uint8)


def cross_kernel(size: int) -> np.ndarray:
    """(size, size) uint8 plus sign: ones on the centre row and the centre column."""
    k = np.zeros((size, size), dtype=np.uint8)
    k[size // 2, :] = 1
    k[:, size // 2] = 1
    return k


def diamond_kernel(size: int) -> np.ndarray:
    """(size, size) uint8 L1 ball of radius ``size // 2`` about the centre."""
    r = size // 2
    offsets = np.abs(np.arange(size) - r)
    return (offsets[:, None] + offsets[None, :] <= r).astype(np.uint8)


_BUILDERS = {"FULL": full_kernel, "CROSS": cross_kernel, "DIAMOND": diamond_kernel}
_SIZES = {"FULL": (3, 5, 7, 9, 31), "CROSS": (3, 5, 7), "DIAMOND": (5, 7)}

#: Every kernel name accepted in configs, in the published naming scheme ``<SHAPE>_KERNEL_<size>``.
KERNEL_NAMES: tuple[str, ...] = tuple(
    f"{shape}_KERNEL_{size}" for shape, sizes in _SIZES.items() for size in sizes
)


def get_kernel(name: str) -> np.ndarray:
    """The (k, k) uint8 kernel called ``name`` (one of :data:`KERNEL_NAMES`); ValueError otherwise."""
    if name not in KERNEL_NAMES:
        raise ValueError(f"unknown kernel name {name!r}; expected one of {', '.join(KERNEL_NAMES)}")
    shape, _, size = name.split("_")
    return _BUILDERS[shape](int(size))
