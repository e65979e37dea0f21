"""Stereo training on the tiny profile: a few steps lower the validation loss (a broken gradient path
fails this), the per-step LR schedule, and the stage's progress lines."""

from __future__ import annotations

import io
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from pipeline.stereo.config import StereoConfig, StereoTrainConfig
from pipeline.stereo.images import normalize_images
from pipeline.stereo.model import HD3Stereo
from pipeline.stereo.training import EpochReporter, make_loss
from pipeline.train import TrainSchedule, fit, seed_everything
from pipeline.train.loop import StepInfo
from stages.compose_params import compose
from stages.config import load_section

ROOT = Path(__file__).resolve().parents[2]


def _sample(rng: np.random.Generator, h: int = 64, w: int = 128, d: int = 6) -> dict[str, torch.Tensor]:
    """A textured fronto-parallel plane at disparity ``d`` (right[:, x] = left[:, x + d]), car mask left half."""
    coarse = rng.integers(0, 256, (h // 4, (w + d) // 4 + 1, 3)).astype(np.uint8)
    wide = np.repeat(np.repeat(coarse, 4, 0), 4, 1)[:h, : w + d]
    pair = torch.from_numpy(np.ascontiguousarray(np.stack([wide[:, :w], wide[:, d : w + d]]))).permute(0, 3, 1, 2)
    norm = normalize_images(pair)
    fg = torch.zeros(1, h, w)
    fg[:, :, : w // 2] = 1.0
    p2 = np.array([[100.0, 0, w / 2, 0], [0, 100.0, h / 2, 0], [0, 0, 1, 0]])
    return {"left": norm[0], "right": norm[1], "disparity": torch.full((1, h, w), float(d)), "fg": fg,
            "focal_u": torch.tensor(100.0, dtype=torch.float64), "baseline": torch.tensor(0.5, dtype=torch.float64),
            "P2": torch.from_numpy(p2)}  # fmt: skip


def test_a_few_tiny_steps_lower_the_val_loss(tmp_path: Path) -> None:
    params = yaml.safe_load(compose(["profile=tiny"], conf_dir=ROOT / "conf"))
    tcfg = load_section(params, "profile.stereo", StereoTrainConfig)
    stereo = load_section(params, "stereo", StereoConfig)
    seed_everything(0)
    model = HD3Stereo(stereo.net_config(tcfg))
    rng = np.random.default_rng(0)
    train = [_sample(rng) for _ in range(4)]
    val = torch.utils.data.default_collate([_sample(np.random.default_rng(99)) for _ in range(2)])
    loss = stereo.loss
    loss_fn = make_loss(level_weights=loss.level_weights[tcfg.decoded_levels()], lambda_fg=loss.lambda_fg,
                        alpha=loss.alpha, pc_beta=loss.pc_beta, decomposition=loss.decomposition,
                        fg_depth_weight=loss.fg_depth_weight)  # fmt: skip

    def val_loss(m: torch.nn.Module) -> float:
        m.eval()
        with torch.no_grad():
            return float(loss_fn(m, val)["total"])

    before = val_loss(model)
    schedule = TrainSchedule(epochs=6, batch_size=2, lr=1e-3, seed=0, drop_last=True)
    fit(model, train, loss_fn, schedule, tmp_path / "ckpt", resume=False)
    after = val_loss(model)
    assert math.isfinite(before) and after < 0.9 * before, (before, after)


def test_first_level_and_levels_pick_the_decoded_levels_of_the_stereo_group() -> None:
    overrides = ["profile=cpu_small", "profile.stereo.first_level=1", "profile.stereo.levels=3",
                 "stereo.model.corr_range=[1,2,3,4,5,6]"]  # fmt: skip
    params = yaml.safe_load(compose(overrides, conf_dir=ROOT / "conf"))
    tcfg = load_section(params, "profile.stereo", StereoTrainConfig)
    assert [1, 2, 3, 4, 5, 6][tcfg.decoded_levels()] == [2, 3, 4]
    config = load_section(params, "stereo", StereoConfig).net_config(tcfg)
    assert config.first_level == 1 and config.corr_range == (2, 3, 4) and config.output_stride == 8
    params["profile"]["stereo"]["levels"] = None  # down to the finest level
    assert [1, 2, 3, 4, 5, 6][load_section(params, "profile.stereo", StereoTrainConfig).decoded_levels()] == [2, 3, 4, 5, 6]


def test_warmup_and_cosine_lr_factors() -> None:
    s = TrainSchedule(epochs=2, batch_size=1, lr=1.0, warmup_steps=4, lr_schedule="cosine")
    per_epoch = 10  # 20 steps, 16 after the warm-up
    assert [s.lr_factor(k, per_epoch) for k in range(4)] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert s.lr_factor(4 + 8, per_epoch) == pytest.approx(0.5)  # half-way through the cosine
    assert s.lr_factor(19, per_epoch) == pytest.approx(0.5 * (1 + math.cos(math.pi * 15 / 16)))
    step = TrainSchedule(epochs=4, batch_size=1, lr=1.0, milestones=(2, 3), gamma=0.5, warmup_steps=2)
    assert [step.lr_factor(k, 5) for k in (0, 1, 9, 10, 15)] == pytest.approx([0.5, 1.0, 1.0, 0.5, 0.25])
    assert step.per_step_lr and not TrainSchedule(epochs=1, batch_size=1, lr=1.0).per_step_lr
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainSchedule(epochs=1, batch_size=1, lr=1.0, lr_schedule="linear")


def test_per_step_schedule_drives_the_optimizer(tmp_path: Path) -> None:
    model = torch.nn.Linear(1, 1)
    data = [{"x": torch.ones(1), "y": torch.ones(1)} for _ in range(4)]
    lrs: list[float] = []

    def loss_fn(m: torch.nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {"total": ((m(batch["x"]) - batch["y"]) ** 2).mean()}

    schedule = TrainSchedule(epochs=2, batch_size=1, lr=0.1, warmup_steps=2, lr_schedule="cosine")
    fit(model, data, loss_fn, schedule, tmp_path, on_step=lambda info: lrs.append(info.lr), resume=False)
    # the LR an on_step sees is the one for the *next* step: factor(k + 1)
    assert lrs == pytest.approx([0.1 * schedule.lr_factor(k + 1, 4) for k in range(8)])


def test_epoch_lines_reach_a_log_file() -> None:
    log = io.StringIO()  # not a terminal: no bar, a plain line per epoch
    rep = EpochReporter(total_steps=4, epochs=2, stream=log)
    for k in (1, 2):
        rep.on_step(StepInfo(step=k, epoch=0, position=k, losses={"total": 2.0 * k}, lr=1e-3))
    rep.on_epoch(0, {"epe": 1.5, "epe_fg": 2.5, "level0_epe": 9.0, "level1_epe": 3.0})
    rep.close()
    line = log.getvalue().strip()
    assert line.startswith("epoch 1/2  step 2/4  loss 3.0000  val_dense/epe 1.500 px  val_dense/epe_fg 2.500 px")
    assert "left ~" in line and line.endswith("level EPE 9.00/3.00")


def test_per_step_schedule_resumes_exactly(tmp_path: Path) -> None:
    data = [{"x": torch.full((1,), float(i)), "y": torch.full((1,), 2.0 * i + 1)} for i in range(6)]

    def loss_fn(m: torch.nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {"total": ((m(batch["x"]) - batch["y"]) ** 2).mean()}

    schedule = TrainSchedule(epochs=3, batch_size=2, lr=0.05, warmup_steps=3, lr_schedule="cosine",
                             checkpoint_every=1, seed=1)  # fmt: skip

    def fresh() -> torch.nn.Module:
        torch.manual_seed(0)
        return torch.nn.Linear(1, 1)

    whole = fit(fresh(), data, loss_fn, schedule, tmp_path / "a", resume=False).model

    class Killed(Exception):
        pass

    def kill_at_4(info: StepInfo) -> None:
        if info.step == 4:
            raise Killed

    with pytest.raises(Killed):
        fit(fresh(), data, loss_fn, schedule, tmp_path / "b", on_step=kill_at_4)
    resumed = fit(fresh(), data, loss_fn, schedule, tmp_path / "b")
    assert resumed.resumed_from_step == 4
    for a, b in zip(whole.parameters(), resumed.model.parameters(), strict=True):
        assert torch.equal(a, b)


def test_make_loss_reads_the_foreground_depth_weight() -> None:
    params = yaml.safe_load(compose(["profile=tiny"], conf_dir=ROOT / "conf"))
    tcfg = load_section(params, "profile.stereo", StereoTrainConfig)
    stereo = load_section(params, "stereo", StereoConfig)
    assert stereo.loss.fg_depth_weight == 0.5  # the default split group's choice
    seed_everything(0)
    model = HD3Stereo(stereo.net_config(tcfg)).eval()
    batch = torch.utils.data.default_collate([_sample(np.random.default_rng(3)) for _ in range(2)])
    batch["disparity"][..., 32:, :] = 12.0  # two depths inside the foreground
    terms = {}
    for p in (0.0, 0.5):
        variant = replace(stereo, loss=replace(stereo.loss, fg_depth_weight=p))
        with torch.no_grad():
            terms[p] = variant.loss_function(tcfg)(model, batch)  # the stage's loss of the stereo group
    torch.testing.assert_close(terms[0.0]["bg"], terms[0.5]["bg"])
    assert abs(float(terms[0.0]["fg"] - terms[0.5]["fg"])) > 1e-5
