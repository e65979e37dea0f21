"""PointRCNN's optimiser: Adam with true weight decay on fastai's one-cycle schedule, stepped every step.

The LR rises from ``lr_max / div_factor`` to ``lr_max`` over the first ``pct_start`` of the steps
and falls to ``lr_max / div_factor / 1e4`` over the rest (cosine annealing both ways); Adam's beta1
moves the other way, ``moms[0] -> moms[1] -> moms[0]``. The step counter lives in the param group,
so it is part of the optimizer's state dict: a resumed run continues the schedule exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch

from pipeline.train.optim import Adam, Optimizer


def _cos(start: float, end: float, pct: float) -> float:
    return end + (start - end) / 2 * (math.cos(math.pi * pct) + 1)


def one_cycle(step: int, total: int, lr_max: float, div_factor: float, pct_start: float,
              moms: tuple[float, float]) -> tuple[float, float]:  # fmt: skip
    """(LR, beta1) of optimizer step ``step`` (0-based) of ``total``."""
    low = lr_max / div_factor
    n1 = max(1, int(total * pct_start))
    n2 = max(1, total - n1)
    if step < n1:
        pct = step / n1
        return _cos(low, lr_max, pct), _cos(moms[0], moms[1], pct)
    pct = min(1.0, (step - n1) / n2)
    return _cos(lr_max, low / 1e4, pct), _cos(moms[1], moms[0], pct)


class OneCycleAdamW(Adam):
    """AdamW whose LR and beta1 follow :func:`one_cycle` over ``total_steps`` steps."""

    def __init__(self, params: Any, lr: float, total_steps: int, div_factor: float = 10.0,
                 pct_start: float = 0.4, moms: tuple[float, float] = (0.95, 0.85),
                 weight_decay: float = 0.001) -> None:  # fmt: skip
        super().__init__(params, lr=lr / div_factor, betas=(moms[0], 0.99), weight_decay=weight_decay,
                         decoupled_weight_decay=True)
        for g in self.param_groups:
            g.update(oc_step=0, oc_total=int(total_steps), oc_lr_max=float(lr), oc_div=float(div_factor),
                     oc_pct=float(pct_start), oc_moms=list(moms))  # fmt: skip
            self._apply(g)

    @staticmethod
    def _apply(g: dict[str, Any]) -> None:
        lr, mom = one_cycle(g["oc_step"], g["oc_total"], g["oc_lr_max"], g["oc_div"], g["oc_pct"], tuple(g["oc_moms"]))
        g["lr"] = lr
        g["betas"] = (mom, g["betas"][1])

    def step(self) -> None:
        for g in self.param_groups:
            self._apply(g)
        super().step()
        for g in self.param_groups:
            g["oc_step"] += 1


def one_cycle_factory(total_steps: int, div_factor: float, pct_start: float, moms: tuple[float, float],
                      weight_decay: float) -> Callable[[list[torch.nn.Parameter], float], Optimizer]:  # fmt: skip
    """An ``optimizer_factory`` for :func:`pipeline.train.fit`."""

    def make(params: list[torch.nn.Parameter], lr: float) -> Optimizer:
        return OneCycleAdamW(params, lr, total_steps, div_factor, pct_start, moms, weight_decay)

    return make
