"""The conditional U-Net: shapes for any horizon, the reference size, and overfitting one batch."""

from __future__ import annotations

import pytest
import torch

from vtbench.learning.config import DiffusionConfig, OptimConfig, UNetConfig
from vtbench.learning.diffusion import NoiseSchedule, ddim_sample, ddpm_loss
from vtbench.learning.optim import build_optimizer, build_scheduler
from vtbench.learning.unet import ConditionalUnet1D

TINY = UNetConfig(down_dims=(32, 64), step_embed_dim=32)


@pytest.mark.parametrize("horizon", [1, 5, 6, 16])
def test_any_horizon_keeps_its_shape_and_padding_stays_out(horizon):
    net = ConditionalUnet1D(7, 12, UNetConfig(down_dims=(8, 16, 32), step_embed_dim=8))
    x = torch.randn(2, horizon, 7)
    out = net(x, torch.tensor([3, 70]), torch.randn(2, 12))
    assert out.shape == (2, horizon, 7)
    with pytest.raises(ValueError, match="condition of shape"):
        net(x, torch.tensor([3, 70]))


def test_condition_and_step_change_the_output():
    net = ConditionalUnet1D(2, 4, TINY).eval()
    x, c = torch.randn(1, 6, 2), torch.randn(1, 4)
    base = net(x, torch.tensor([10]), c)
    assert not torch.allclose(base, net(x, torch.tensor([60]), c))
    assert not torch.allclose(base, net(x, torch.tensor([10]), c + 1.0))


def test_reference_size():
    """Diffusion Policy's low-dim U-Net (256, 512, 1024, step embedding 256) has about 66M."""
    net = ConditionalUnet1D(2, 20, UNetConfig(down_dims=(256, 512, 1024), step_embed_dim=256))
    assert 64e6 < sum(p.numel() for p in net.parameters()) < 68e6


def fixed_loss(net, schedule, x0, cond) -> float:
    """The loss at a fixed set of steps and noises (comparable before and after training)."""
    g = torch.Generator().manual_seed(123)
    with torch.no_grad():
        return float(ddpm_loss(net, schedule, x0.repeat(16, 1, 1), cond.repeat(16, 1), generator=g))


def sample_error(net, schedule, x0, cond) -> float:
    errs = [
        (
            (
                ddim_sample(
                    net, schedule, x0.shape, cond, generator=torch.Generator().manual_seed(s)
                )
                - x0
            )
            ** 2
        ).mean()
        for s in range(3)
    ]
    return float(torch.stack(errs).mean())


def test_overfits_one_batch():
    """Four chunks, one per one-hot condition: the loss falls far below an untrained net's and
    DDIM samples land near the chunk of their condition (the data's variance is about 0.33)."""
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(4, 5, 2, generator=g) * 2 - 1  # horizon 5: padded to 6 inside
    cond = torch.eye(4)
    net = ConditionalUnet1D(2, 4, TINY)
    schedule = NoiseSchedule(DiffusionConfig(inference_steps=10))
    before, before_err = fixed_loss(net, schedule, x0, cond), sample_error(net, schedule, x0, cond)
    cfg = OptimConfig(lr=3e-3, warmup_steps=20, total_steps=200, weight_decay=0.0)
    opt = build_optimizer([net], cfg)
    sched = build_scheduler(opt, cfg)
    for _ in range(cfg.total_steps):
        loss = ddpm_loss(net, schedule, x0.repeat(4, 1, 1), cond.repeat(4, 1), generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    after, after_err = fixed_loss(net, schedule, x0, cond), sample_error(net, schedule, x0, cond)
    assert before > 0.8 and before_err > 0.3
    assert after < 0.2, (before, after)
    assert after_err < 0.15, (before_err, after_err)
