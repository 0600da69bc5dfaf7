"""AdamW with linear warm-up and cosine decay, the optimiser of Diffusion Policy.

A trainer builds both once and steps the scheduler after every optimiser step::

    opt = build_optimizer([policy], OptimConfig(total_steps=n))
    sched = build_scheduler(opt, OptimConfig(total_steps=n))
    for batch in batches:
        loss = ...; opt.zero_grad(); loss.backward(); opt.step(); sched.step(); ema.update(policy)

Weight decay applies to weight matrices and conv kernels only: decaying biases and the scale of
the normalisation layers towards zero only fights the normalisation.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from torch import nn

from vtbench.learning.config import OptimConfig


def build_optimizer(modules: Iterable[nn.Module], config: OptimConfig = OptimConfig()):
    """AdamW over the trainable parameters of ``modules`` (each parameter once)."""
    decay, no_decay, seen = [], [], set()
    for module in modules:
        for p in module.parameters():
            if not p.requires_grad or id(p) in seen:
                continue
            seen.add(id(p))
            (decay if p.ndim >= 2 else no_decay).append(p)
    if not seen:
        raise ValueError("no trainable parameters to optimise")
    groups = [
        {"params": decay, "weight_decay": config.weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]
    return torch.optim.AdamW(groups, lr=config.lr, betas=tuple(config.betas))


def lr_factor(step: int, config: OptimConfig) -> float:
    """The learning-rate multiplier at ``step``: linear 0 -> 1 warm-up, then cosine to the floor."""
    if step < config.warmup_steps:
        return (step + 1) / config.warmup_steps
    span = max(1, config.total_steps - config.warmup_steps)
    progress = min(1.0, (step - config.warmup_steps) / span)
    floor = config.min_lr_ratio
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def build_scheduler(optimizer: torch.optim.Optimizer, config: OptimConfig = OptimConfig()):
    """``LambdaLR`` applying :func:`lr_factor` (step it once per optimiser step)."""
    if config.total_steps < 1 or config.warmup_steps < 0:
        raise ValueError(
            f"total_steps={config.total_steps!r} must be positive and warmup_steps="
            f"{config.warmup_steps!r} non-negative"
        )
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: lr_factor(step, config))
