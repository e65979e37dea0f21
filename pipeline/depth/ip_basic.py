"""IP-Basic depth completion (Ku, Harakeh, Waslander, "In Defense of Classical Image Processing", CRV 2018).

Both published variants, step for step with the same OpenCV calls, thresholds and defaults:

* :func:`fill_in_fast` -- invert, dilate with ``custom_kernel``, close (5x5), fill empty pixels from a
  7x7 dilation, optionally extend each column's top value upwards and fill from a 31x31 dilation,
  5x5 median blur, bilateral (5, 1.5, 2.0) or masked gaussian (5x5) blur, invert back.
* :func:`fill_in_multiscale` -- bin the input at 15 m and 30 m, dilate each bin with its own kernel
  (near: ``dilation_kernel_near``, 0.1 < z <= 15; medium: ``dilation_kernel_med``, 15 < z <= 30; far:
  ``dilation_kernel_far``, z > 30) and overlay far -> medium -> near, close (5x5), masked median, fill
  holes below each column's top pixel from a 9x9 dilation, extend the top (optional), six masked 5x5
  dilation fills, masked median, masked gaussian or bilateral (5, 0.5, 2.0) blur, invert back.

Why the inversion: depths are stored as ``max_depth - z`` while filling, so that a dilation (a local
maximum) propagates the *nearest* depth into empty pixels, and 0 stays "empty".

Arrays: every map is (H, W) float32. Input depth in metres, 0 = no measurement; output depth in metres,
>= 0, 0 = nothing could be filled. The published code returns, at pixels it leaves un-inverted (inverted
value <= 0.1: empty pixels, blur residue next to empty ones, inputs at or beyond ``max_depth``), the
inverted-space value itself; those are not depths, so the final map here is 0 there. The published
output is kept unchanged as the ``s8_inverted_depths`` intermediate. Inputs deeper than ``max_depth``
invert to negative values and are lost, exactly as in the published code.

Speed: the published per-column Python loops (top-of-column search and extension) are vectorised,
masked copies use OpenCV's ``copyTo``, and without extrapolation the empty rows above the LiDAR's top
return (about a third of a KITTI image) are not processed; results are bit-identical. Nothing here changes OpenCV's global state
(thread count): callers that time or parallelise set it themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.depth.kernels import KERNEL_NAMES, full_kernel, get_kernel

#: Validity threshold of the published code, applied both to depths and to inverted depths (metres).
VALID_DEPTH = 0.1
#: Upper edges of the near and medium bins of the multiscale variant (metres).
NEAR_MAX_DEPTH = 15.0
MED_MAX_DEPTH = 30.0
#: Accepted ``blur_type`` values. "none" skips the final blur (what the published code does for any
#: other string).
BLUR_TYPES = ("bilateral", "gaussian", "none")


def _check_common(max_depth: float, blur_type: str, extrapolate: bool) -> None:
    if not (np.isfinite(max_depth) and max_depth > VALID_DEPTH):
        raise ValueError(f"max_depth must be a finite number > {VALID_DEPTH} m, got {max_depth!r}")
    if blur_type not in BLUR_TYPES:
        raise ValueError(f"blur_type must be one of {BLUR_TYPES}, got {blur_type!r}")
    if not isinstance(extrapolate, (bool, np.bool_)):
        raise TypeError(f"extrapolate must be a bool, got {extrapolate!r}")


def _check_kernel_name(option: str, name: str) -> None:
    if name not in KERNEL_NAMES:
        raise ValueError(f"{option}: unknown kernel {name!r}; expected one of {', '.join(KERNEL_NAMES)}")


@dataclass(frozen=True)
class FastOptions:
    """Options of :func:`fill_in_fast`, with the published names and defaults."""

    max_depth: float = 100.0
    custom_kernel: str = "DIAMOND_KERNEL_5"
    extrapolate: bool = False
    blur_type: str = "bilateral"

    def __post_init__(self) -> None:
        _check_common(self.max_depth, self.blur_type, self.extrapolate)
        _check_kernel_name("custom_kernel", self.custom_kernel)


@dataclass(frozen=True)
class MultiscaleOptions:
    """Options of :func:`fill_in_multiscale`, with the published names and defaults."""

    max_depth: float = 100.0
    dilation_kernel_far: str = "CROSS_KERNEL_3"
    dilation_kernel_med: str = "CROSS_KERNEL_5"
    dilation_kernel_near: str = "CROSS_KERNEL_7"
    extrapolate: bool = False
    blur_type: str = "bilateral"

    def __post_init__(self) -> None:
        _check_common(self.max_depth, self.blur_type, self.extrapolate)
        for option in ("dilation_kernel_far", "dilation_kernel_med", "dilation_kernel_near"):
            _check_kernel_name(option, getattr(self, option))


class _Steps:
    """Collects copies of intermediate maps when asked to (IP-Basic's ``show_process``)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.maps: dict[str, np.ndarray] = {}

    def keep(self, name: str, array: np.ndarray) -> None:
        if self.enabled:
            self.maps[name] = array.copy()


def as_sparse_depth(sparse: np.ndarray) -> np.ndarray:
    """A validated float32, C-contiguous *copy* of a (H, W) sparse depth map (metres, 0 = empty).

    Raises ValueError for a wrong shape, a non-numeric dtype, non-finite or negative values.
    """
    a = np.asarray(sparse)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"sparse depth must be a non-empty (H, W) map, got shape {a.shape}")
    if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"sparse depth must be numeric (metres), got dtype {a.dtype}")
    depth = np.array(a, dtype=np.float32, order="C", copy=True)
    if not np.isfinite(depth).all():
        n_bad = int(np.count_nonzero(~np.isfinite(depth)))
        raise ValueError(f"sparse depth has {n_bad} non-finite pixels; use 0 for 'no measurement'")
    if depth.min() < 0:
        n_neg = int(np.count_nonzero(depth < 0))
        raise ValueError(f"sparse depth has {n_neg} negative pixels; use 0 for 'no measurement'")
    return depth


def _masked_copy(dst: np.ndarray, src: np.ndarray, mask: np.ndarray) -> None:
    """``dst[mask] = src[mask]`` for (H, W) float32 maps and a bool mask, in place.

    OpenCV's masked copy is several times faster than numpy's boolean assignment and bit-exact.
    """
    if dst.dtype == src.dtype and dst.flags.c_contiguous and src.flags.c_contiguous:
        out = cv2.copyTo(src, mask.view(np.uint8), dst)
        if out is dst:
            return
    # The binding could not write into dst (it would have returned a new, zero-filled array).
    np.copyto(dst, src, where=mask)


def _invert_in_place(depth: np.ndarray, max_depth: float) -> None:
    """``d <- max_depth - d`` where ``d > VALID_DEPTH`` (both directions of the inversion), float32."""
    _masked_copy(depth, np.float32(max_depth) - depth, depth > VALID_DEPTH)


def _final_depth(inverted: np.ndarray, max_depth: float) -> np.ndarray:
    """Metres from the inverted map: ``max_depth - d`` where ``d > VALID_DEPTH``, else 0."""
    out = np.zeros_like(inverted)
    _masked_copy(out, np.float32(max_depth) - inverted, inverted > VALID_DEPTH)
    return out


def _first_valid_rows(depth: np.ndarray) -> np.ndarray:
    """(W,) row index of each column's first pixel > VALID_DEPTH from the top; 0 for an empty column."""
    return np.argmax(depth > VALID_DEPTH, axis=0)


def _above(top_rows: np.ndarray, height: int) -> np.ndarray:
    """(H, W) bool: pixels strictly above their column's ``top_rows`` entry."""
    dtype = np.min_scalar_type(height)  # small integers compare several times faster than int64
    return np.arange(height, dtype=dtype)[:, None] < top_rows.astype(dtype)[None, :]


def _extend_top_in_place(depth: np.ndarray, top_rows: np.ndarray) -> None:
    """Copy each column's value at ``top_rows`` into every pixel above it (the top-row extrapolation)."""
    top_values = depth[top_rows, np.arange(depth.shape[1])]
    np.copyto(depth, np.broadcast_to(top_values, depth.shape), where=_above(top_rows, depth.shape[0]))


def _fill_in_place(depth: np.ndarray, kernel: np.ndarray, where: np.ndarray) -> None:
    """Set the pixels selected by ``where`` to the dilation of ``depth`` by ``kernel``."""
    _masked_copy(depth, cv2.dilate(depth, kernel), where)


def _crop_start(depth: np.ndarray, reach: int, radius: int) -> int:
    """First row that can differ from 0 in any step, less a guard band of ``radius`` zero rows.

    Every neighbourhood operation of the chain maps an all-zero neighbourhood to 0, so a map's
    nonzero rows can move up by at most the operation's radius per step: ``reach`` rows in all. The
    rows above ``first nonzero input row - reach`` stay 0 throughout, and computing only the rows
    below ``that - radius`` (``radius`` = the largest operation radius) gives the same values: at
    the top of the band each OpenCV border rule (ignored for morphology, replicated for the median,
    reflected for the blurs) sees the zero guard rows exactly as the full image sees its zero rows,
    and the bilateral filter's value range (min, max) is unchanged because the band keeps zeros.
    """
    nonzero_rows = depth.any(axis=1)
    if not nonzero_rows.any():
        return 0
    return max(0, int(np.argmax(nonzero_rows)) - reach - radius)


def _pad_top(
    out: np.ndarray, maps: dict[str, np.ndarray], top: int
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Put ``top`` zero rows back above the result and every recorded map."""
    if top == 0:
        return out, maps

    def pad(a: np.ndarray) -> np.ndarray:
        full = np.zeros((a.shape[0] + top, a.shape[1]), dtype=a.dtype)
        full[top:] = a
        return full

    return pad(out), {name: pad(a) for name, a in maps.items()}


def _radius(kernel_name: str) -> int:
    return int(get_kernel(kernel_name).shape[0] // 2)


def fill_in_fast(
    sparse: np.ndarray, options: FastOptions = FastOptions(), record: bool = False
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """IP-Basic's fast completion of a (H, W) sparse depth map (metres, 0 = empty); input untouched.

    Returns the (H, W) float32 dense depth (metres, 0 = unfilled) and, when ``record``, the
    intermediate maps ``s0_depths_in`` .. ``s9_depths_out`` (inverted-space maps from s1 to s8;
    ``s5_extended_depths`` equals s4 without extrapolation; ``s8_inverted_depths`` is the published
    function's return value), else an empty dict.

    Without extrapolation only the rows from a little above the first LiDAR row down are computed
    (see :func:`_crop_start`; the rest is 0 in the published algorithm too).
    """
    depth = as_sparse_depth(sparse)
    r = _radius(options.custom_kernel)
    # Upward reach after the first dilation: closing 2 + 2, 7x7 fill 3, median 2, blur 2.
    top = 0 if options.extrapolate else _crop_start(depth, r + 11, max(r, 3))
    return _pad_top(*_fast_steps(depth[top:], options, record), top)


def _fast_steps(
    d: np.ndarray, options: FastOptions, record: bool
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The steps of :func:`fill_in_fast` on a validated float32 map ``d``, which they overwrite."""
    steps = _Steps(record)
    steps.keep("s0_depths_in", d)
    _invert_in_place(d, options.max_depth)
    steps.keep("s1_inverted_depths", d)
    d = cv2.dilate(d, get_kernel(options.custom_kernel))
    steps.keep("s2_dilated_depths", d)
    d = cv2.morphologyEx(d, cv2.MORPH_CLOSE, full_kernel(5))
    steps.keep("s3_closed_depths", d)
    _fill_in_place(d, full_kernel(7), where=d < VALID_DEPTH)
    steps.keep("s4_filled_depths", d)
    if options.extrapolate:
        _extend_top_in_place(d, _first_valid_rows(d))
        _fill_in_place(d, full_kernel(31), where=d < VALID_DEPTH)
    steps.keep("s5_extended_depths", d)
    d = cv2.medianBlur(d, 5)
    steps.keep("s6_median_depths", d)
    if options.blur_type == "bilateral":
        d = cv2.bilateralFilter(d, 5, 1.5, 2.0)
    elif options.blur_type == "gaussian":
        _masked_copy(d, cv2.GaussianBlur(d, (5, 5), 0), d > VALID_DEPTH)
    steps.keep("s7_blurred_depths", d)
    out = _final_depth(d, options.max_depth)
    if record:
        _invert_in_place(d, options.max_depth)
        steps.keep("s8_inverted_depths", d)
        steps.keep("s9_depths_out", out)
    return out, steps.maps


def _multiscale_dilate(inverted: np.ndarray, depths_in: np.ndarray, options: MultiscaleOptions) -> np.ndarray:
    """Dilate the near/medium/far bins separately and overlay them far -> medium -> near on a copy."""
    bins = (
        (depths_in > MED_MAX_DEPTH, options.dilation_kernel_far),
        ((depths_in > NEAR_MAX_DEPTH) & (depths_in <= MED_MAX_DEPTH), options.dilation_kernel_med),
        ((depths_in > VALID_DEPTH) & (depths_in <= NEAR_MAX_DEPTH), options.dilation_kernel_near),
    )
    dilated = [cv2.dilate(inverted * in_bin, get_kernel(name)) for in_bin, name in bins]
    out = inverted.copy()
    for bin_map in dilated:  # later bins (nearer) overwrite earlier ones
        _masked_copy(out, bin_map, bin_map > VALID_DEPTH)
    return out


def fill_in_multiscale(
    sparse: np.ndarray, options: MultiscaleOptions = MultiscaleOptions(), record: bool = False
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """IP-Basic's multi-scale completion of a (H, W) sparse depth map (metres, 0 = empty); input untouched.

    Returns the (H, W) float32 dense depth (metres, 0 = unfilled) and, when ``record``, the published
    ``process_dict`` maps ``s0_depths_in`` .. ``s9_depths_out`` (s1..s8 in inverted space;
    ``s8_inverted_depths`` is the published return value, ``s9_depths_out`` ours), else an empty dict.

    Without extrapolation only the rows from a little above the first LiDAR row down are computed
    (see :func:`_crop_start`; the rest is 0 in the published algorithm too).
    """
    depth = as_sparse_depth(sparse)
    kernels = (options.dilation_kernel_far, options.dilation_kernel_med, options.dilation_kernel_near)
    r = max(_radius(name) for name in kernels)
    # Upward reach after the bin dilations: closing 4, median 2, 9x9 fill 4, six 5x5 fills 12,
    # median 2, blur 2.
    top = 0 if options.extrapolate else _crop_start(depth, r + 26, max(r, 4))
    return _pad_top(*_multiscale_steps(depth[top:], options, record), top)


def _multiscale_steps(
    depths_in: np.ndarray, options: MultiscaleOptions, record: bool
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The steps of :func:`fill_in_multiscale` on a validated float32 map ``depths_in``."""
    steps = _Steps(record)
    steps.keep("s0_depths_in", depths_in)
    inverted = depths_in.copy()
    _invert_in_place(inverted, options.max_depth)
    steps.keep("s1_inverted_depths", inverted)
    d = _multiscale_dilate(inverted, depths_in, options)
    steps.keep("s2_dilated_depths", d)
    d = cv2.morphologyEx(d, cv2.MORPH_CLOSE, full_kernel(5))
    steps.keep("s3_closed_depths", d)
    # Median only where the closed map is valid, so that empty pixels stay empty.
    _masked_copy(d, cv2.medianBlur(d, 5), d > VALID_DEPTH)
    steps.keep("s4_blurred_depths", d)
    # Fill holes, but never above a column's first valid pixel (the sky has no returns).
    # (``<= VALID_DEPTH`` here but ``< VALID_DEPTH`` in the other fills, as published.)
    hole = (d <= VALID_DEPTH) & ~_above(_first_valid_rows(d), d.shape[0])
    _fill_in_place(d, full_kernel(9), where=hole)
    steps.keep("s5_combined_depths", d)
    top_rows = _first_valid_rows(d)
    if options.extrapolate:
        _extend_top_in_place(d, top_rows)
        top_mask = np.ones(d.shape, dtype=bool)
    else:
        top_mask = ~_above(top_rows, d.shape[0])
    steps.keep("s6_extended_depths", d)
    for _ in range(6):
        _fill_in_place(d, full_kernel(5), where=(d < VALID_DEPTH) & top_mask)
    valid = (d > VALID_DEPTH) & top_mask
    _masked_copy(d, cv2.medianBlur(d, 5), valid)
    if options.blur_type == "gaussian":
        _masked_copy(d, cv2.GaussianBlur(d, (5, 5), 0), (d > VALID_DEPTH) & top_mask)
    elif options.blur_type == "bilateral":
        # The published code reuses the pre-median validity mask here.
        _masked_copy(d, cv2.bilateralFilter(d, 5, 0.5, 2.0), valid)
    steps.keep("s7_blurred_depths", d)
    out = _final_depth(d, options.max_depth)
    if record:
        _invert_in_place(d, options.max_depth)
        steps.keep("s8_inverted_depths", d)
        steps.keep("s9_depths_out", out)
    return out, steps.maps
