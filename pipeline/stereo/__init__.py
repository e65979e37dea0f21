"""HD3 stereo matching with CG-Stereo's split foreground/background density decoders.

Modules: ``backbone`` (DLA-34 + IDA-up pyramid), ``correlation`` (1-D cost volume, warping),
``decoder`` (HDA density decoder), ``density`` (decoding, confidence, GT densities), ``model``
(:class:`~pipeline.stereo.model.HD3Stereo`, :class:`~pipeline.stereo.model.StereoNetConfig`), ``losses``
(targets, KL and point-cloud losses), ``checkpoint`` (published HD3 weights), ``images`` (normalisation,
padding to 64), ``training`` (loss, per-epoch validation, progress lines, the training run), ``run``
(the network over stores, one shard of them), ``score`` (the scores of a written store, the baselines,
the shards' merge).

The package imports none of them itself: a stage that only reads and scores stores (the merge of
``infer_stereo``) does not load torch. Typical use::

    from pipeline.stereo.images import crop_to_shape, normalize_images, pad_to_multiple
    from pipeline.stereo.losses import stereo_loss
    from pipeline.stereo.model import HD3Stereo, StereoNetConfig

    model = HD3Stereo(StereoNetConfig(width=0.25, split=True))
    left, shape = pad_to_multiple(normalize_images(left_rgb), 64)   # (B, 3, H', W')
    right, _ = pad_to_multiple(normalize_images(right_rgb), 64)
    mask, _ = pad_to_multiple(fg_mask, 64, mode="constant")        # (B, 1, H', W')
    out = model(left, right, mask)
    losses = stereo_loss(out, gt_disp, mask, lambda_fg=..., alpha=..., focal_u=fu, baseline=b, P2=P2)
    disparity = crop_to_shape(out["disparity"], shape)              # (B, 1, H, W) px
"""
