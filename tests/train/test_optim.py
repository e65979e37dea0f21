"""pipeline.train.optim against torch.optim: bitwise the same weights and LRs, state dicts that cross over."""

from __future__ import annotations

import math

import pytest
import torch

from pipeline.detector.schedule import OneCycleAdamW
from pipeline.train.optim import Adam, LambdaSchedule, MultiStepSchedule, adamw


def _net(seed: int = 0, dtype: torch.dtype = torch.float32) -> torch.nn.Module:
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.ReLU(), torch.nn.Flatten(), torch.nn.Linear(64, 2))
    return net.to(dtype)


def _steps(net: torch.nn.Module, opt: object, schedule: object | None, n: int, start: int = 0) -> None:
    """``n`` steps of a fixed regression: the gradients depend only on the step and the weights."""
    for k in range(start, start + n):
        g = torch.Generator().manual_seed(100 + k)
        x = torch.randn(5, 3, 6, 6, generator=g, dtype=next(net.parameters()).dtype)
        loss = (net(x) - 1.0).pow(2).mean()
        opt.zero_grad(set_to_none=True)  # type: ignore[attr-defined]
        loss.backward()
        if k % 3 == 2:  # a parameter without a gradient this step is left alone (no state update)
            net[3].bias.grad = None
        opt.step()  # type: ignore[attr-defined]
        if schedule is not None:
            schedule.step()  # type: ignore[attr-defined]


def _same_weights(a: torch.nn.Module, b: torch.nn.Module) -> None:
    for (name, p), q in zip(a.named_parameters(), b.parameters(), strict=True):
        assert torch.equal(p, q), name


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(("kwargs", "decoupled"), [
    ({"lr": 1e-2}, False),
    ({"lr": 3e-3, "betas": (0.8, 0.99), "eps": 1e-6, "weight_decay": 0.05}, False),
    ({"lr": 3e-3, "betas": (0.95, 0.99), "weight_decay": 0.01}, True),
])  # fmt: skip
def test_adam_and_adamw_match_torch_bitwise(kwargs: dict, decoupled: bool, dtype: torch.dtype) -> None:
    ours, ref = _net(dtype=dtype), _net(dtype=dtype)
    opt = Adam(ours.parameters(), **kwargs, decoupled_weight_decay=decoupled)
    ref_opt = (torch.optim.AdamW if decoupled else torch.optim.Adam)(ref.parameters(), **kwargs)
    _steps(ours, opt, None, 12)
    _steps(ref, ref_opt, None, 12)
    _same_weights(ours, ref)
    assert not torch.equal(ours[3].weight, _net(dtype=dtype)[3].weight)  # it trained
    for p, q in zip(ours.parameters(), ref.parameters(), strict=True):
        s, r = opt.state[p], ref_opt.state[q]
        assert s["step"].item() == r["step"].item() and s["step"].dtype == r["step"].dtype
        assert torch.equal(s["exp_avg"], r["exp_avg"]) and torch.equal(s["exp_avg_sq"], r["exp_avg_sq"])


def test_adamw_has_torchs_defaults() -> None:
    params = [torch.nn.Parameter(torch.ones(2))]
    ours, ref = adamw(params).param_groups[0], torch.optim.AdamW(params).param_groups[0]
    assert {k: ours[k] for k in ("lr", "betas", "eps", "weight_decay")} == {
        k: ref[k] for k in ("lr", "betas", "eps", "weight_decay")
    }
    assert ours["decoupled_weight_decay"] is True


def test_schedules_give_torchs_lrs_bitwise() -> None:
    def factor(k: int) -> float:
        return min(1.0, (k + 1) / 4) * 0.5 * (1 + math.cos(math.pi * k / 20))

    for make, make_ref in (
        (lambda o: MultiStepSchedule(o, [3, 5, 5, 9], 0.3),
         lambda o: torch.optim.lr_scheduler.MultiStepLR(o, [3, 5, 5, 9], 0.3)),
        (lambda o: LambdaSchedule(o, factor), lambda o: torch.optim.lr_scheduler.LambdaLR(o, factor)),
    ):  # fmt: skip
        ours, ref = _net(), _net()
        opt, ref_opt = Adam(ours.parameters(), lr=7e-3), torch.optim.Adam(ref.parameters(), lr=7e-3)
        schedule, ref_schedule = make(opt), make_ref(ref_opt)
        lrs, ref_lrs = [opt.param_groups[0]["lr"]], [ref_opt.param_groups[0]["lr"]]
        for _ in range(12):
            _steps(ours, opt, schedule, 1)
            _steps(ref, ref_opt, ref_schedule, 1)
            lrs.append(opt.param_groups[0]["lr"])
            ref_lrs.append(ref_opt.param_groups[0]["lr"])
        assert lrs == ref_lrs and len(set(lrs)) > 3
        assert schedule.get_last_lr() == ref_schedule.get_last_lr()
        _same_weights(ours, ref)
        assert opt.param_groups[0]["initial_lr"] == ref_opt.param_groups[0]["initial_lr"] == 7e-3


def test_a_torch_checkpoint_resumes_here_and_ours_resumes_in_torch() -> None:
    """Five steps with one implementation, its state dicts into the other, five more: both ways, the weights
    of ten uninterrupted torch steps."""
    whole = _net()
    whole_opt = torch.optim.Adam(whole.parameters(), lr=5e-3)
    whole_schedule = torch.optim.lr_scheduler.MultiStepLR(whole_opt, [4, 7], 0.5)
    _steps(whole, whole_opt, whole_schedule, 10)
    for first, second in (("torch", "ours"), ("ours", "torch")):
        net = _net()
        built = {}
        for who in (first, second):
            if who == "torch":
                opt: object = torch.optim.Adam(net.parameters(), lr=5e-3)
                built[who] = (opt, torch.optim.lr_scheduler.MultiStepLR(opt, [4, 7], 0.5))
            else:
                opt = Adam(net.parameters(), lr=5e-3)
                built[who] = (opt, MultiStepSchedule(opt, [4, 7], 0.5))
        _steps(net, *built[first], 5)
        opt_state = built[first][0].state_dict()  # type: ignore[attr-defined]
        schedule_state = built[first][1].state_dict()  # type: ignore[attr-defined]
        built[second][0].load_state_dict(opt_state)  # type: ignore[attr-defined]
        built[second][1].load_state_dict(schedule_state)  # type: ignore[attr-defined]
        _steps(net, *built[second], 5, start=5)
        _same_weights(net, whole)


def test_one_cycle_adamw_matches_torch_adamw_driven_by_hand() -> None:
    """PointRCNN's optimiser: the LR and beta1 of each step set on torch's AdamW by hand give the same weights."""
    ours, ref = _net(), _net()
    opt = OneCycleAdamW(ours.parameters(), lr=0.01, total_steps=10, div_factor=10.0, pct_start=0.4,
                        moms=(0.95, 0.85), weight_decay=0.001)  # fmt: skip
    ref_opt = torch.optim.AdamW(ref.parameters(), lr=0.001, betas=(0.95, 0.99), weight_decay=0.001)
    lrs = []
    for k in range(10):
        g = opt.param_groups[0]
        OneCycleAdamW._apply(g)
        ref_opt.param_groups[0]["lr"], ref_opt.param_groups[0]["betas"] = g["lr"], g["betas"]
        lrs.append(g["lr"])
        _steps(ours, opt, None, 1, start=k)
        _steps(ref, ref_opt, None, 1, start=k)
    _same_weights(ours, ref)
    assert max(lrs) == pytest.approx(0.01, rel=0.05) and lrs[0] == pytest.approx(0.001)
    assert opt.state_dict()["param_groups"][0]["oc_step"] == 10


def test_bad_settings_and_misfit_states_are_errors() -> None:
    params = [torch.nn.Parameter(torch.ones(2))]
    with pytest.raises(ValueError, match="invalid Adam settings"):
        Adam(params, lr=-1.0)
    with pytest.raises(ValueError, match="no parameters"):
        Adam([])
    other = torch.optim.Adam([torch.nn.Parameter(torch.ones(2)), torch.nn.Parameter(torch.ones(3))])
    with pytest.raises(ValueError, match="other parameter groups"):
        Adam(params).load_state_dict(other.state_dict())
    amsgrad = torch.optim.Adam([torch.nn.Parameter(torch.ones(2))], amsgrad=True)
    with pytest.raises(ValueError, match="not supported"):
        Adam(params).load_state_dict(amsgrad.state_dict())
