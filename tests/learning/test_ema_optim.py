"""EMA warm-up and averaging; AdamW groups; the warm-up + cosine learning-rate schedule."""

from __future__ import annotations

import itertools

import pytest
import torch
from torch import nn

from vtbench.learning.config import EMAConfig, OptimConfig, config_from_dict, config_to_dict
from vtbench.learning.ema import EMA
from vtbench.learning.optim import build_optimizer, build_scheduler, lr_factor


def test_ema_decay_warms_up_and_averages():
    net = nn.Linear(2, 1)
    ema = EMA(net, EMAConfig(power=0.75, max_decay=0.9999))
    assert ema.decay_at(1) == 0.0
    assert ema.decay_at(21) == pytest.approx(1 - 21**-0.75)
    assert ema.decay_at(10**9) == 0.9999
    with torch.no_grad():
        net.weight.fill_(1.0)
    ema.update(net)  # decay 0: the average jumps to the weights
    assert torch.equal(ema.model.weight, net.weight)
    for _ in range(20):
        ema.update(net)
    with torch.no_grad():
        net.weight.fill_(3.0)
    ema.update(net)
    d = ema.decay
    torch.testing.assert_close(ema.model.weight, torch.full((1, 2), d * 1.0 + (1 - d) * 3.0))
    assert not ema.model.weight.requires_grad and not ema.model.training


def test_optimizer_decays_only_matrices():
    net = nn.Sequential(nn.Linear(3, 4), nn.GroupNorm(2, 4))
    opt = build_optimizer([net, net], OptimConfig(weight_decay=0.1))
    decay, no_decay = opt.param_groups
    assert [p.shape for p in decay["params"]] == [torch.Size([4, 3])]
    assert len(no_decay["params"]) == 3 and no_decay["weight_decay"] == 0.0
    assert decay["weight_decay"] == 0.1 and opt.defaults["betas"] == (0.95, 0.999)


def test_warmup_then_cosine():
    cfg = OptimConfig(lr=1.0, warmup_steps=10, total_steps=110, min_lr_ratio=0.1)
    assert lr_factor(0, cfg) == pytest.approx(0.1)
    assert lr_factor(9, cfg) == pytest.approx(1.0)
    assert lr_factor(60, cfg) == pytest.approx(0.55)  # half-way down the cosine
    assert lr_factor(110, cfg) == pytest.approx(0.1) == lr_factor(500, cfg)
    opt = build_optimizer([nn.Linear(1, 1)], cfg)
    sched = build_scheduler(opt, cfg)
    lrs = []
    for _ in range(110):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[:10] == pytest.approx([(i + 1) / 10 for i in range(10)])
    assert all(a >= b for a, b in itertools.pairwise(lrs[9:]))


def test_config_dict_round_trip_and_unknown_fields():
    cfg = OptimConfig(betas=(0.9, 0.99))
    assert config_from_dict(OptimConfig, config_to_dict(cfg)) == cfg
    with pytest.raises(ValueError, match=r"unknown OptimConfig field 'lrr'; valid .*: betas"):
        config_from_dict(OptimConfig, {"lrr": 1.0})
