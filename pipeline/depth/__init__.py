"""Depth ground truth: LiDAR projection into sparse depth maps, IP-Basic completion, GT disparity.

Public API:

* :func:`project_to_depth_map` / :func:`project_points` -- (M, 3) rect-frame points -> (H, W) sparse
  depth (metres, 0 = empty), nearest point per pixel;
* :func:`complete` -- IP-Basic ``"fast"`` or ``"multiscale"`` completion with the published options
  (:class:`FastOptions`, :class:`MultiscaleOptions` list their names and defaults);
* :func:`disparity_from_depth` -- ``f_u * b / z`` with f_u and b from the frame's P2/P3.

Maps are (H, W) float32: depth in metres, disparity in pixels, 0 = invalid.
"""

from pipeline.depth.completion import METHODS, Method, complete, make_options
from pipeline.depth.disparity import disparity_from_depth
from pipeline.depth.ip_basic import (
    BLUR_TYPES,
    MED_MAX_DEPTH,
    NEAR_MAX_DEPTH,
    VALID_DEPTH,
    FastOptions,
    MultiscaleOptions,
    fill_in_fast,
    fill_in_multiscale,
)
from pipeline.depth.kernels import KERNEL_NAMES, get_kernel
from pipeline.depth.projection import MIN_DEPTH, ProjectionCounts, project_points, project_to_depth_map

__all__ = [
    "BLUR_TYPES",
    "KERNEL_NAMES",
    "MED_MAX_DEPTH",
    "METHODS",
    "MIN_DEPTH",
    "NEAR_MAX_DEPTH",
    "VALID_DEPTH",
    "FastOptions",
    "Method",
    "MultiscaleOptions",
    "ProjectionCounts",
    "complete",
    "disparity_from_depth",
    "fill_in_fast",
    "fill_in_multiscale",
    "get_kernel",
    "make_options",
    "project_points",
    "project_to_depth_map",
]
