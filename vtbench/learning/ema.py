"""Exponential moving average of a model's weights (Diffusion Policy evaluates the EMA model).

The decay warms up as a power law of the optimisation step,
``decay = 1 - (1 + step / inv_gamma) ** -power``, clamped to ``[min_decay, max_decay]``: early on
the average follows the fast-changing weights closely (decay 0 at step 0, about 0.9 after 20
steps and 0.99 after 460 at power 0.75), later it averages over thousands of steps. Floating
parameters and buffers are averaged (an entry equal to its average, e.g. a part frozen in a later
training stage, is left bit-equal rather than re-rounded); integer buffers are copied. The average lives in a separate
copy of the model (:attr:`EMA.model`), in eval mode, which is what a checkpoint saves for
inference.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from vtbench.learning.config import EMAConfig


class EMA:
    """Keeps ``self.model``, the running average of ``source``'s weights; call :meth:`update`."""

    def __init__(self, source: nn.Module, config: EMAConfig = EMAConfig()):
        self.config = config
        self.model = copy.deepcopy(source).eval().requires_grad_(False)
        self.steps = 0
        self.decay = 0.0

    def decay_at(self, step: int) -> float:
        c = self.config
        k = step - c.update_after_step - 1
        if k <= 0:
            return 0.0
        value = 1.0 - (1.0 + k / c.inv_gamma) ** -c.power
        return max(c.min_decay, min(value, c.max_decay))

    @torch.no_grad()
    def update(self, source: nn.Module) -> None:
        """One optimisation step's worth of averaging towards ``source``'s current weights."""
        self.steps += 1
        self.decay = self.decay_at(self.steps)
        src = source.state_dict()
        for name, avg in self.model.state_dict().items():
            new = src[name]
            if not avg.is_floating_point():
                avg.copy_(new)
            elif not torch.equal(avg, new):  # equal (a frozen part): the average is exact
                avg.mul_(self.decay).add_(new.detach(), alpha=1.0 - self.decay)
