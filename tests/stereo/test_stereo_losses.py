"""GT densities per level (and their decode round trip), KL terms, point-cloud loss, loss assembly."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from pipeline.stereo.correlation import upsample_disparity
from pipeline.stereo.density import density_to_residual
from pipeline.stereo.losses import (
    density_targets,
    depth_weights,
    downsample_disparity,
    kl_per_pixel,
    point_cloud_loss,
    stereo_loss,
)
from pipeline.stereo.model import HD3Stereo, StereoNetConfig, mask_to_level

STRIDES = [64, 32, 16, 8, 4, 2]
BINS = [9] * 6
H, W = 128, 256


def _smooth_gt(b: int = 2) -> torch.Tensor:
    y, x = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32),
                          indexing="ij")
    d = 15.0 + 40.0 * x / W + 6.0 * torch.sin(y / 11.0) + 3.0 * torch.cos(x / 17.0)
    return d.expand(b, 1, H, W).clone()


def test_downsample_disparity_is_a_masked_mean() -> None:
    gt = torch.tensor([[[[10.0, 0.0, 0.0, 0.0], [20.0, 0.0, 0.0, 0.0]]]])
    d, valid = downsample_disparity(gt, 2)
    assert d.shape == (1, 1, 1, 2)
    assert d[0, 0, 0, 0] == 15.0 and d[0, 0, 0, 1] == 0.0
    assert valid.flatten().tolist() == [True, False]


def test_gt_densities_decode_back_to_gt_at_every_level() -> None:
    gt = _smooth_gt()
    targets, valids = density_targets(gt, STRIDES, BINS, priors=None)
    composed = None
    for lvl, (t, ok, s) in enumerate(zip(targets, valids, STRIDES, strict=True)):
        assert t.shape == (2, 9, H // s, W // s) and ok.all()
        torch.testing.assert_close(t.sum(1), torch.ones(2, H // s, W // s))
        prior = upsample_disparity(composed) if composed is not None else torch.zeros_like(t[:, :1])
        composed = (density_to_residual(t) + prior).clamp(min=0)
        expected, _ = downsample_disparity(gt, s)
        torch.testing.assert_close(composed * s, expected, atol=1e-4, rtol=1e-5, msg=f"level {lvl}")


def test_predicted_priors_shift_the_targets() -> None:
    gt = _smooth_gt(1)
    priors = [torch.full((1, 1, H // s, W // s), 0.0 if lvl == 0 else 1.5) for lvl, s in enumerate(STRIDES)]
    targets, _ = density_targets(gt, STRIDES, BINS, priors=priors)
    for lvl, s in enumerate(STRIDES):
        g, _ = downsample_disparity(gt, s)
        residual = (g / s - priors[lvl]).clamp(-4, 4)
        torch.testing.assert_close(density_to_residual(targets[lvl]), residual, atol=1e-5, rtol=0)


def test_invalid_gt_gives_empty_targets() -> None:
    gt = _smooth_gt(1)
    gt[..., :, :32] = 0.0
    targets, valids = density_targets(gt, STRIDES, BINS)
    assert not valids[-1][..., :16].any() and valids[-1][..., 16:].all()
    assert (targets[-1][..., :16] == 0).all()


def test_kl_matches_torch_kl_div_and_published_level_scaling() -> None:
    # HD3 sums 4**(6-l) / (H W) * KLDivLoss(batchmean) over levels: the per-pixel mean at each level.
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 9, 4, 8, generator=g)
    target = torch.softmax(torch.randn(2, 9, 4, 8, generator=g) * 3, 1)
    target[0, :, 0, 0] = 0.0  # an invalid pixel
    log_q = F.log_softmax(logits, 1)
    published = 4**3 / (32 * 64) * F.kl_div(log_q, target, reduction="batchmean")
    torch.testing.assert_close(kl_per_pixel(target, log_q).mean(), published)


def _calib(b: int) -> dict[str, object]:
    p2 = np.array([[100.0, 0.0, 64.0, 0.0], [0.0, 100.0, 32.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return {"focal_u": torch.full((b,), 100.0), "baseline": np.full(b, 0.5), "P2": np.stack([p2] * b)}


def test_point_cloud_loss_by_hand() -> None:
    # One foreground pixel (u=74, v=32): GT disparity 10 -> z 5 m, x 0.5 m; predicted 20 -> z 2.5, x 0.25.
    disp = torch.zeros(1, 1, 40, 80)
    gt = torch.zeros(1, 1, 40, 80)
    fg = torch.zeros(1, 1, 40, 80)
    disp[0, 0, 32, 74], gt[0, 0, 32, 74], fg[0, 0, 32, 74] = 20.0, 10.0, 1.0
    c = _calib(1)
    loss = point_cloud_loss(disp, gt, fg, gt > 0, c["focal_u"], torch.tensor([0.5]),  # type: ignore[arg-type]
                            c["P2"])  # type: ignore[arg-type]
    expected = (0.5 * 0.25**2 + 0.0 + (2.5 - 0.5)) / 3  # smooth L1, beta 1, over x, y, z
    assert float(loss) == pytest.approx(expected, rel=1e-6)
    same = point_cloud_loss(gt, gt, fg, gt > 0, c["focal_u"], torch.tensor([0.5]), c["P2"])  # type: ignore[arg-type]
    assert float(same) == 0.0


@pytest.fixture(scope="module")
def outputs_and_gt() -> tuple[dict, torch.Tensor, torch.Tensor]:  # type: ignore[type-arg]
    torch.manual_seed(0)
    model = HD3Stereo(StereoNetConfig(width=0.125, split=True, tree_levels=(1,) * 7))
    left = torch.randn(2, 3, 64, 128)
    fg = torch.zeros(2, 1, 64, 128)
    fg[..., 20:50, 30:90] = 1.0
    gt = torch.full((2, 1, 64, 128), 8.0)
    gt[..., :4, :] = 0.0  # invalid rows
    return model(left, torch.roll(left, -8, -1), fg), gt, fg


def test_loss_terms_finite_and_alpha_zero_removes_pc(outputs_and_gt) -> None:  # type: ignore[no-untyped-def]
    out, gt, fg = outputs_and_gt
    with_pc = stereo_loss(out, gt, fg, lambda_fg=0.8, alpha=0.5, **_calib(2))  # type: ignore[arg-type]
    without = stereo_loss(out, gt, fg, lambda_fg=0.8, alpha=0.0)
    for v in with_pc.values():
        assert torch.isfinite(v)
    assert {f"fg_level{i}" for i in range(6)} <= set(with_pc)
    assert float(without["pc"].detach()) == 0.0 and float(with_pc["pc"].detach()) > 0.0
    torch.testing.assert_close(without["total"], 0.8 * without["fg"] + 0.2 * without["bg"])
    torch.testing.assert_close(with_pc["total"], without["total"] + 0.5 * with_pc["pc"])
    torch.testing.assert_close(without["fg"], sum(without[f"fg_level{i}"] for i in range(6)))


def test_level_weights_and_decomposition_options(outputs_and_gt) -> None:  # type: ignore[no-untyped-def]
    out, gt, fg = outputs_and_gt
    w = [0.0, 0.0, 0.0, 0.0, 0.0, 2.0]
    loss = stereo_loss(out, gt, fg, lambda_fg=0.5, alpha=0.0, level_weights=w)
    torch.testing.assert_close(loss["bg"], 2.0 * loss["bg_level5"])
    gt_based = stereo_loss(out, gt, fg, lambda_fg=0.5, alpha=0.0, decomposition="gt")
    assert gt_based["fg_level0"].item() == pytest.approx(loss["fg_level0"].item())  # no prior at level 0
    with pytest.raises(ValueError, match="level_weights"):
        stereo_loss(out, gt, fg, lambda_fg=0.5, alpha=0.0, level_weights=[1.0])
    with pytest.raises(ValueError, match="needs focal_u"):
        stereo_loss(out, gt, fg, lambda_fg=0.5, alpha=1.0)
    with pytest.raises(ValueError, match="must match"):
        stereo_loss(out, gt[..., :32, :], fg, lambda_fg=0.5, alpha=0.0)


def test_depth_weights_by_hand() -> None:
    g = torch.tensor([[[[10.0, 40.0], [0.0, 20.0]]]])
    ok = g > 0
    assert depth_weights(g, ok, 1.0).flatten().tolist() == pytest.approx([0.1, 0.025, 0.0, 0.05])
    assert depth_weights(g, ok, 2.0).flatten().tolist() == pytest.approx([0.01, 0.000625, 0.0, 0.0025])
    assert depth_weights(g, ok, 0.0).flatten().tolist() == [1.0, 1.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="power"):
        depth_weights(g, ok, -0.5)


def test_fg_depth_weight_reweights_only_the_foreground_term(outputs_and_gt) -> None:  # type: ignore[no-untyped-def]
    out, gt, fg = outputs_and_gt
    gt = gt.clone()
    gt[..., 64:] = torch.where(gt[..., 64:] > 0, 24.0, 0.0)  # two depths inside the foreground box
    plain = stereo_loss(out, gt, fg, lambda_fg=0.6, alpha=0.0)
    p0 = stereo_loss(out, gt, fg, lambda_fg=0.6, alpha=0.0, fg_depth_weight=0.0)
    p1 = stereo_loss(out, gt, fg, lambda_fg=0.6, alpha=0.0, fg_depth_weight=1.0)
    for key in plain:
        assert torch.equal(plain[key], p0[key]), key
    torch.testing.assert_close(p1["bg"], plain["bg"])
    assert abs(float((p1["fg"] - plain["fg"]).detach())) > 1e-4
    # the finest level by hand: KL averaged with weights mask * valid / GT disparity
    s = out["strides"][-1]
    targets, valids = density_targets(gt, out["strides"], [t.shape[1] for t in out["log_density"]],
                                      out["prior_levels"])
    kl = kl_per_pixel(targets[-1], out["log_density"][-1])
    g, _ = downsample_disparity(gt, s)
    w = mask_to_level(fg, s) * valids[-1] / g.clamp_min(1e-3)
    expected = (kl * w).sum() / w.sum()
    torch.testing.assert_close(p1[f"fg_level{len(targets) - 1}"], expected)
    with pytest.raises(ValueError, match="fg_depth_weight"):
        stereo_loss(out, gt, fg, lambda_fg=0.6, alpha=0.0, fg_depth_weight=-1.0)
