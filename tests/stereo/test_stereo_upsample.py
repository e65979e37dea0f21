"""Convex upsampling (profile.stereo.upsample convex): the combination by hand, the model's outputs,
training the upsampler alone on a frozen network, the split start from a single model, L_up by hand,
and HD3 weights beside a learned upsampler."""

from __future__ import annotations

import pytest
import torch
from hd3_layout import published_hd3_stereo_shapes

from pipeline.stereo.checkpoint import load_hd3_checkpoint
from pipeline.stereo.losses import upsample_loss
from pipeline.stereo.model import HD3Stereo, StereoNetConfig, convex_upsample, neighbourhood

TINY = {"width": 0.125, "tree_levels": (1, 1, 1, 1, 1, 1, 1), "corr_range": (4, 4, 4), "first_level": 1}
H, W = 64, 128


def _one_hot_weights(k: int, s: int, h: int, w: int) -> torch.Tensor:
    weights = torch.zeros(1, 9, s, s, h, w)
    weights[:, k] = 1.0
    return weights


def test_neighbourhood_is_row_major_with_replicated_borders() -> None:
    x = torch.arange(6.0).view(1, 1, 2, 3)  # [[0, 1, 2], [3, 4, 5]]
    n = neighbourhood(x)
    assert n.shape == (1, 1, 9, 2, 3)
    assert n[0, 0, :, 0, 0].tolist() == [0, 0, 1, 0, 0, 1, 3, 3, 4]  # top-left: the border replicated
    assert n[0, 0, :, 1, 1].tolist() == [0, 1, 2, 3, 4, 5, 3, 4, 5]


def test_convex_upsample_by_hand() -> None:
    x = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]]])
    centre = convex_upsample(x, _one_hot_weights(4, 2, 2, 2))  # the cell itself: nearest upsampling
    assert centre[0, 0].tolist() == [[1, 1, 2, 2], [1, 1, 2, 2], [3, 3, 4, 4], [3, 3, 4, 4]]
    right = convex_upsample(x, _one_hot_weights(5, 2, 2, 2))  # every pixel from its right neighbour
    assert right[0, 0].tolist() == [[2, 2, 2, 2], [2, 2, 2, 2], [4, 4, 4, 4], [4, 4, 4, 4]]
    box = convex_upsample(x, torch.full((1, 9, 2, 2, 2, 2), 1.0 / 9.0))  # 3x3 mean, borders replicated
    assert box[0, 0, 0, 0].item() == pytest.approx((1 * 4 + 2 * 2 + 3 * 2 + 4) / 9.0)
    # per sub-pixel weights: the top-left pixel of each cell from the cell, the others from below
    mixed = _one_hot_weights(7, 2, 2, 2)
    mixed[:, :, 0, 0] = 0.0
    mixed[:, 4, 0, 0] = 1.0
    assert convex_upsample(x, mixed)[0, 0].tolist() == [[1, 3, 2, 4], [3, 3, 4, 4], [3, 3, 4, 4], [3, 3, 4, 4]]
    with pytest.raises(ValueError, match="weights must be"):
        convex_upsample(x, torch.ones(1, 9, 2, 2, 3, 2))


@pytest.mark.parametrize("split", [False, True])
def test_convex_model_outputs_and_training_the_upsampler_alone(split: bool) -> None:
    torch.manual_seed(0)
    trained = HD3Stereo(StereoNetConfig(split=split, **TINY))
    model = HD3Stereo(StereoNetConfig(split=split, upsample="convex", **TINY))
    model.load_matching_network(trained)
    for key, value in trained.state_dict().items():
        assert torch.equal(model.state_dict()[key], value), key
    assert model.config.output_stride == 8
    model.freeze_all_but_upsampler()
    model.train()
    assert model.upsampler is not None and model.upsampler.training
    assert not model.backbone.training and not model.decoders.training and not model.cost_bn.training
    left, right = torch.randn(2, 3, H, W), torch.randn(2, 3, H, W)
    fg = torch.zeros(2, 1, H, W)
    fg[..., 10:40, 20:70] = 1.0
    stats = {k: v.clone() for k, v in model.state_dict().items() if "running" in k}
    out = model(left, right, fg)
    assert out["disparity"].shape == out["confidence"].shape == (2, 1, H, W)
    disp, conf = out["disparity"].detach(), out["confidence"].detach()
    assert float(disp.min()) >= 0.0
    assert 0.0 <= float(conf.min()) and float(conf.max()) <= 1.0
    upsample_loss(out["disparity"], torch.full((2, 1, H, W), 12.0), fg, 0.7).backward()
    assert all(p.grad is not None and p.grad.any() for p in model.upsampler.parameters())
    others = [p for n, p in model.named_parameters() if not n.startswith("upsampler.")]
    assert all(not p.requires_grad and p.grad is None for p in others)
    for k, v in stats.items():  # BN statistics stay frozen in train mode
        assert torch.equal(model.state_dict()[k], v), k
    with pytest.raises(ValueError, match="structures differ"):
        model.load_matching_network(HD3Stereo(StereoNetConfig(split=not split, **TINY)))
    with pytest.raises(ValueError, match="no convex upsampler"):
        trained.freeze_all_but_upsampler()


def test_bilinear_model_has_no_upsampler_and_the_mode_is_checked() -> None:
    assert HD3Stereo(StereoNetConfig(**TINY)).upsampler is None
    with pytest.raises(ValueError, match="upsample"):
        StereoNetConfig(upsample="bicubic", **TINY)  # type: ignore[arg-type]


def test_split_convex_model_from_a_single_one_gives_its_outputs_for_any_mask() -> None:
    """The split upsampler also reads the mask; started from a single model, its mask inputs weigh 0."""
    torch.manual_seed(1)
    single = HD3Stereo(StereoNetConfig(split=False, upsample="convex", **TINY)).eval()
    with torch.no_grad():
        for p in single.parameters():
            p.add_(torch.randn(p.shape) * 0.2)
    split = HD3Stereo(StereoNetConfig(split=True, upsample="convex", **TINY)).eval()
    split.load_shared_decoder(single)
    assert split.upsampler is not None and single.upsampler is not None
    w_split, w_single = split.upsampler.net[0].weight, single.upsampler.net[0].weight
    assert w_split.shape[1] == w_single.shape[1] + 8 * 8  # one more guide channel, unshuffled by 8
    assert torch.equal(w_split[:, : w_single.shape[1]], w_single) and not w_split[:, w_single.shape[1]:].any()
    left, right = torch.randn(2, 3, H, W), torch.randn(2, 3, H, W)
    mask = (torch.rand(2, 1, H, W) > 0.5).float()
    with torch.no_grad():
        a, b = split(left, right, mask), single(left, right)
    torch.testing.assert_close(a["disparity"], b["disparity"], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(a["confidence"], b["confidence"], atol=1e-4, rtol=1e-4)


def test_upsample_loss_by_hand() -> None:
    """L_up: smooth L1 (1 px) of the full-resolution disparity, fg and bg means weighted by lambda_fg."""
    pred = torch.full((1, 1, H, W), 10.0)
    gt = torch.full((1, 1, H, W), 10.5)  # background: error 0.5 px -> 0.5 * 0.5^2 = 0.125
    fg = torch.zeros(1, 1, H, W)
    fg[..., :, : W // 2] = 1.0
    gt[..., :, : W // 2] = 13.0  # foreground: error 3 px -> 3 - 0.5 = 2.5
    gt[..., :8, :] = 0.0  # invalid rows count nowhere
    pred[..., :8, :] = 99.0
    assert upsample_loss(pred, gt, fg, 0.6).item() == pytest.approx(0.6 * 2.5 + 0.4 * 0.125)
    assert upsample_loss(pred, gt, fg, 1.0).item() == pytest.approx(2.5)
    with pytest.raises(ValueError, match="lambda_fg"):
        upsample_loss(pred, gt, fg, 1.5)
    with pytest.raises(ValueError, match="must match"):
        upsample_loss(pred[..., :32, :], gt, fg, 0.5)


def test_hd3_weights_load_beside_a_convex_upsampler_which_keeps_its_own() -> None:
    model = HD3Stereo(StereoNetConfig(width=1.0, split=True, upsample="convex"))
    assert model.upsampler is not None
    before = {k: v.clone() for k, v in model.upsampler.state_dict().items()}
    published = {k: torch.zeros(shape, dtype=torch.long if k.endswith("num_batches_tracked") else torch.float32)
                 for k, shape in published_hd3_stereo_shapes().items()}
    load_hd3_checkpoint(model, published)
    for k, v in model.upsampler.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert all(not v.any() for v in model.decoders.state_dict().values())  # the rest did come from the file
