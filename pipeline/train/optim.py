"""Adam / AdamW and the two LR schedules of :func:`pipeline.train.fit`, outside ``torch.optim``.

``torch.optim.Optimizer`` imports ``torch._dynamo`` the first time an optimizer is built (its methods are
wrapped to be skipped by the compiler), which costs every training process 1.3-2.6 s on a 2-core CPU
machine, and DDP aside nothing else of a training run needs it. These classes do the same arithmetic
as torch's single-tensor Adam (what ``torch.optim.Adam`` and ``AdamW`` run on CPU), op for op, so a
run ends with bitwise the same weights (``tests/train/test_optim.py`` checks it against torch); on
CUDA torch would default to its multi-tensor kernels instead, which round differently.

The state dicts have torch's layout, so a training checkpoint written with ``torch.optim.Adam`` and
``MultiStepLR`` / ``LambdaLR`` resumes here, and the other way round:

- optimizer: ``{"state": {index: {"step": float tensor, "exp_avg", "exp_avg_sq"}}, "param_groups":
  [{"lr", "betas", "eps", "weight_decay", "decoupled_weight_decay", ..., "params": [index, ...]}]}``;
  indices count the parameters in group order; a group's extra keys (a schedule's) travel with it.
- schedules: ``{"base_lrs", "last_epoch", "_step_count", "_last_lr", ...}``.

Amsgrad, maximize, sparse and complex parameters are not supported (nothing here uses them).
"""

from __future__ import annotations

import copy
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol

import torch

_UNSUPPORTED = ("amsgrad", "maximize", "capturable", "differentiable", "fused")


class Optimizer(Protocol):
    """What :func:`pipeline.train.fit` and the schedules use of an optimizer (torch.optim's have it too)."""

    param_groups: list[dict[str, Any]]

    def zero_grad(self, set_to_none: bool = True) -> None: ...

    def step(self) -> Any: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state_dict: dict[str, Any]) -> None: ...


class Adam:
    """Adam (Kingma and Ba), or AdamW with ``decoupled_weight_decay`` (Loshchilov and Hutter).

    ``params``: the parameters (one group) or a list of group dicts with ``"params"`` and any
    hyperparameter to override. Per step and parameter with a gradient ``g`` (step count ``t``)::

        p *= 1 - lr * weight_decay               (AdamW; Adam adds weight_decay * p to g instead)
        m = lerp(m, g, 1 - beta1);  v = beta2 * v + (1 - beta2) * g * g
        p -= lr / (1 - beta1**t) * m / (sqrt(v) / sqrt(1 - beta2**t) + eps)
    """

    def __init__(self, params: Iterable[torch.Tensor] | Iterable[dict[str, Any]], lr: float = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8, weight_decay: float = 0.0,
                 decoupled_weight_decay: bool = False) -> None:  # fmt: skip
        if lr < 0 or eps < 0 or weight_decay < 0 or not all(0.0 <= b < 1.0 for b in betas):
            raise ValueError(f"invalid Adam settings: lr={lr}, betas={betas}, eps={eps}, weight_decay={weight_decay}")
        defaults = {"lr": lr, "betas": tuple(betas), "eps": eps, "weight_decay": weight_decay,
                    "decoupled_weight_decay": decoupled_weight_decay}  # fmt: skip
        items: list[Any] = list(params)
        groups: list[dict[str, Any]] = items if items and isinstance(items[0], dict) else [{"params": items}]
        self.param_groups: list[dict[str, Any]] = []
        for group in groups:
            g = {**defaults, **group, "params": list(group["params"])}
            if not g["params"]:
                raise ValueError("an optimizer group with no parameters")
            self.param_groups.append(g)
        self.state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}

    def zero_grad(self, set_to_none: bool = True) -> None:
        for g in self.param_groups:
            for p in g["params"]:
                if p.grad is None:
                    continue
                if set_to_none:
                    p.grad = None
                else:
                    p.grad.detach_().zero_()

    @torch.no_grad()
    def step(self) -> None:
        for g in self.param_groups:
            lr, (beta1, beta2), eps, wd = float(g["lr"]), g["betas"], g["eps"], g["weight_decay"]
            for p in g["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse or torch.is_complex(p):
                    raise ValueError("Adam here takes dense real parameters only")
                grad = p.grad
                state = self.state.get(p)
                if state is None:
                    state = self.state[p] = {
                        "step": torch.tensor(0.0, dtype=_scalar_dtype()),
                        "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                        "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
                    }
                step_t, exp_avg, exp_avg_sq = state["step"], state["exp_avg"], state["exp_avg_sq"]
                step_t += 1
                if wd != 0:
                    if g["decoupled_weight_decay"]:
                        p.mul_(1 - lr * wd)
                    else:
                        grad = grad.add(p, alpha=wd)
                exp_avg.lerp_(grad, 1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                step = step_t.item()
                bias_correction1 = 1 - beta1**step
                bias_correction2 = 1 - beta2**step
                step_size = lr / bias_correction1
                denom = (exp_avg_sq.sqrt() / bias_correction2**0.5).add_(eps)
                p.addcdiv_(exp_avg, denom, value=-step_size)

    def state_dict(self) -> dict[str, Any]:
        index: dict[int, int] = {}
        groups = []
        for g in self.param_groups:
            for p in g["params"]:
                index.setdefault(id(p), len(index))
            hyper = {k: v for k, v in g.items() if k != "params"}
            groups.append({**hyper, "params": [index[id(p)] for p in g["params"]]})
        return {"state": {index[id(p)]: s for p, s in self.state.items()}, "param_groups": groups}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        saved = copy.deepcopy(state_dict["param_groups"])
        if len(saved) != len(self.param_groups) or any(
            len(s["params"]) != len(g["params"]) for s, g in zip(saved, self.param_groups, strict=True)
        ):
            raise ValueError("the saved optimizer state has other parameter groups than this optimizer")
        if any(s.get(k) for s in saved for k in _UNSUPPORTED):
            unsupported = ", ".join(_UNSUPPORTED)
            raise ValueError(f"the saved optimizer state uses an option not supported here: {unsupported}")
        params: dict[int, torch.Tensor] = {}
        for s, g in zip(saved, self.param_groups, strict=True):
            params.update(zip(s["params"], g["params"], strict=True))
        state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}
        for i, entry in state_dict["state"].items():
            p = params[int(i)]
            # like torch: the moments follow the parameter's dtype and device, the step count stays as saved
            state[p] = {k: v if k == "step" else v.to(dtype=p.dtype, device=p.device) for k, v in entry.items()}
        for s, g in zip(saved, self.param_groups, strict=True):
            g.update({k: v for k, v in s.items() if k != "params"})
            g["betas"] = tuple(g["betas"])
        self.state = state


def adamw(params: Iterable[torch.Tensor] | Iterable[dict[str, Any]], lr: float = 1e-3,
          betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
          weight_decay: float = 1e-2) -> Adam:  # fmt: skip
    """AdamW with ``torch.optim.AdamW``'s defaults (weight decay 0.01)."""
    return Adam(params, lr, betas, eps, weight_decay, decoupled_weight_decay=True)


def _scalar_dtype() -> torch.dtype:
    return torch.float64 if torch.get_default_dtype() == torch.float64 else torch.float32


class _Schedule:
    """An LR schedule over an optimizer's groups, stepped by the caller (per epoch or per step)."""

    def __init__(self, optimizer: Optimizer) -> None:
        self.optimizer = optimizer
        for g in optimizer.param_groups:
            g.setdefault("initial_lr", g["lr"])
        self.base_lrs: list[float] = [g["initial_lr"] for g in optimizer.param_groups]
        self.last_epoch = -1
        self._step_count = 0
        self._last_lr: list[float] = []
        self.step()

    def _lrs(self) -> list[float]:
        raise NotImplementedError

    def step(self) -> None:
        self._step_count += 1
        self.last_epoch += 1
        for g, lr in zip(self.optimizer.param_groups, self._lrs(), strict=True):
            g["lr"] = lr
        self._last_lr = [g["lr"] for g in self.optimizer.param_groups]

    def get_last_lr(self) -> list[float]:
        return list(self._last_lr)

    def state_dict(self) -> dict[str, Any]:
        return {"base_lrs": list(self.base_lrs), "last_epoch": self.last_epoch, "_step_count": self._step_count,
                "_last_lr": list(self._last_lr)}  # fmt: skip

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """The position of a saved schedule (this one's or torch's); its shape is this object's own."""
        self.base_lrs = list(state_dict["base_lrs"])
        self.last_epoch = int(state_dict["last_epoch"])
        self._step_count = int(state_dict.get("_step_count", self.last_epoch + 1))
        self._last_lr = list(state_dict.get("_last_lr", []))


class MultiStepSchedule(_Schedule):
    """``torch.optim.lr_scheduler.MultiStepLR``: each group's LR times ``gamma`` at every milestone (a
    milestone listed n times: ``gamma**n``), applied to the group's current LR."""

    def __init__(self, optimizer: Optimizer, milestones: Sequence[int], gamma: float = 0.1) -> None:
        self.milestones = Counter(int(m) for m in milestones)
        self.gamma = gamma
        super().__init__(optimizer)

    def _lrs(self) -> list[float]:
        groups = self.optimizer.param_groups
        if self.last_epoch not in self.milestones:
            return [g["lr"] for g in groups]
        return [g["lr"] * self.gamma ** self.milestones[self.last_epoch] for g in groups]


class LambdaSchedule(_Schedule):
    """``torch.optim.lr_scheduler.LambdaLR``: each group's LR is its initial LR times ``factor(k)`` after k steps."""

    def __init__(self, optimizer: Optimizer, factor: Callable[[int], float]) -> None:
        self.factor = factor
        super().__init__(optimizer)

    def _lrs(self) -> list[float]:
        return [base * self.factor(self.last_epoch) for base in self.base_lrs]


Schedule = MultiStepSchedule | LambdaSchedule
