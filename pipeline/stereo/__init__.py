"""HD3 stereo matching with CG-Stereo's split foreground/background density decoders.

Modules: ``backbone`` (DLA-34 + IDA-up pyramid), ``correlation`` (1-D cost volume, warping),
``decoder`` (HDA density decoder), ``density`` (decoding, confidence, GT densities), ``model``
(:class:`HD3Stereo`, :class:`StereoNetConfig`), ``losses`` (targets, KL and point-cloud losses),
``checkpoint`` (published HD3 weights), ``images`` (normalisation, padding to 64), ``training``
(loss, per-epoch validation, progress lines, the training run), ``run`` (inference over stores, its
shards and their merge, the scores).

Typical use::

    model = HD3Stereo(StereoNetConfig(width=0.25, split=True))
    left, shape = pad_to_multiple(normalize_images(left_rgb), 64)   # (B, 3, H', W')
    right, _ = pad_to_multiple(normalize_images(right_rgb), 64)
    mask, _ = pad_to_multiple(fg_mask, 64, mode="constant")        # (B, 1, H', W')
    out = model(left, right, mask)
    losses = stereo_loss(out, gt_disp, mask, lambda_fg=..., alpha=..., focal_u=fu, baseline=b, P2=P2)
    disparity = crop_to_shape(out["disparity"], shape)              # (B, 1, H, W) px
"""

from pipeline.stereo.checkpoint import (
    HD3CheckpointError,
    load_hd3_checkpoint,
    map_hd3_state_dict,
    read_hd3_checkpoint,
)
from pipeline.stereo.density import density_confidence, density_to_residual, residual_to_density
from pipeline.stereo.images import crop_to_shape, normalize_images, pad_to_multiple, padded_size
from pipeline.stereo.losses import density_targets, point_cloud_loss, stereo_loss
from pipeline.stereo.model import HD3Stereo, StereoNetConfig

__all__ = [
    "HD3CheckpointError",
    "HD3Stereo",
    "StereoNetConfig",
    "crop_to_shape",
    "density_confidence",
    "density_targets",
    "density_to_residual",
    "load_hd3_checkpoint",
    "map_hd3_state_dict",
    "normalize_images",
    "pad_to_multiple",
    "padded_size",
    "point_cloud_loss",
    "read_hd3_checkpoint",
    "residual_to_density",
    "stereo_loss",
]
