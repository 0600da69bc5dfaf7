"""DDPM / DDIM: the schedule, exact sampling of a known two-mode law, and learning it."""

from __future__ import annotations

import math

import pytest
import torch

from vtbench.learning.config import DiffusionConfig, OptimConfig, UNetConfig
from vtbench.learning.diffusion import NoiseSchedule, ddim_sample, ddpm_loss
from vtbench.learning.optim import build_optimizer, build_scheduler
from vtbench.learning.unet import ConditionalUnet1D

MODES = torch.tensor([-0.6, 0.6])
WEIGHTS = torch.tensor([0.3, 0.7])
SPREAD = 0.05


def draw(n: int, g: torch.Generator) -> torch.Tensor:
    mode = torch.where(torch.rand(n, generator=g) < WEIGHTS[0], MODES[0], MODES[1])
    return (mode + SPREAD * torch.randn(n, generator=g)).reshape(n, 1, 1)


def check_two_modes(
    samples: torch.Tensor, weight_tol: float, mean_tol: float, outlier_max: float
) -> None:
    """Both modes present with their weights and places; few samples far from either."""
    s = samples.flatten()
    assert float((s > 0).float().mean()) == pytest.approx(float(WEIGHTS[1]), abs=weight_tol)
    assert float(s[s > 0].mean()) == pytest.approx(0.6, abs=mean_tol)
    assert float(s[s < 0].mean()) == pytest.approx(-0.6, abs=mean_tol)
    assert float(((s.abs() - 0.6).abs() > 0.2).float().mean()) < outlier_max


def test_squared_cosine_schedule():
    schedule = NoiseSchedule()
    abar = schedule.alphas_cumprod
    assert abar.shape == (100,) and torch.all(abar[1:] < abar[:-1])
    # abar follows cos^2((t + s) / (1 + s) * pi / 2) relative to t = 0
    f = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
    assert float(abar[49]) == pytest.approx(f(0.5) / f(0.0), rel=1e-9)
    assert float(abar[-1]) < 1e-5
    assert schedule.inference_timesteps() == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
    with pytest.raises(ValueError, match="inference_steps"):
        NoiseSchedule(DiffusionConfig(inference_steps=101))
    with pytest.raises(ValueError, match="valid noise schedules: squared_cosine"):
        NoiseSchedule(DiffusionConfig(schedule="cosine"))


def exact_denoiser(schedule: NoiseSchedule):
    """The optimal epsilon predictor of the two-mode law: -sqrt(1 - abar) * score(x_k)."""
    abar = schedule.alphas_cumprod.float()

    def eps(x, k, cond):
        a = abar[k].reshape(-1, 1, 1, 1)
        mean, var = a.sqrt() * MODES, a * SPREAD**2 + 1 - a
        logp = torch.log(WEIGHTS) - 0.5 * (x[..., None] - mean) ** 2 / var - 0.5 * var.log()
        score = (torch.softmax(logp, -1) * (mean - x[..., None]) / var).sum(-1)
        return -(1 - a[..., 0]).sqrt() * score

    return eps


@pytest.mark.parametrize(("steps", "mean_tol", "outliers"), [(10, 0.04, 0.03), (100, 0.01, 0.005)])
def test_ddim_with_the_exact_denoiser_recovers_both_modes(steps, mean_tol, outliers):
    """Sampler alone. 10 DDIM steps pull the lighter mode's mean in by about 0.02 and leave about
    2% of the samples 4 spreads off a mode; 100 steps are within 0.003 and leave none."""
    schedule = NoiseSchedule()
    g = torch.Generator().manual_seed(0)
    samples = ddim_sample(
        exact_denoiser(schedule), schedule, (4000, 1, 1), steps=steps, generator=g
    )
    check_two_modes(samples, weight_tol=0.03, mean_tol=mean_tol, outlier_max=outliers)


def test_ddim_is_deterministic_given_the_noise_and_eta_adds_noise():
    schedule = NoiseSchedule()
    noise = torch.randn(64, 1, 1, generator=torch.Generator().manual_seed(1))
    a = ddim_sample(exact_denoiser(schedule), schedule, noise.shape, noise=noise)
    b = ddim_sample(exact_denoiser(schedule), schedule, noise.shape, noise=noise)
    assert torch.equal(a, b)
    stochastic = NoiseSchedule(DiffusionConfig(eta=1.0))
    c = ddim_sample(exact_denoiser(stochastic), stochastic, noise.shape, noise=noise)
    assert not torch.allclose(a, c)


def test_a_trained_unet_recovers_a_two_mode_law():
    """DDPM training then DDIM sampling, end to end, on a law an untrained net does not match.

    Tolerances: over training seeds 0-2 the weight of the +0.6 mode came out 0.71-0.74, the
    mode means within 0.05 of +-0.6, 3-8% of the samples more than 0.2 from both modes."""
    g = torch.Generator().manual_seed(0)
    net = ConditionalUnet1D(1, 0, UNetConfig(down_dims=(32,), step_embed_dim=32))
    schedule = NoiseSchedule()
    untrained = ddim_sample(net, schedule, (2000, 1, 1), generator=torch.Generator().manual_seed(5))
    with pytest.raises(AssertionError):
        check_two_modes(untrained, weight_tol=0.1, mean_tol=0.08, outlier_max=0.15)
    cfg = OptimConfig(lr=3e-3, warmup_steps=20, total_steps=250, weight_decay=0.0)
    opt = build_optimizer([net], cfg)
    sched = build_scheduler(opt, cfg)
    for _ in range(cfg.total_steps):
        loss = ddpm_loss(net, schedule, draw(256, g), generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    samples = ddim_sample(net, schedule, (2000, 1, 1), generator=torch.Generator().manual_seed(5))
    check_two_modes(samples, weight_tol=0.1, mean_tol=0.08, outlier_max=0.15)


def test_masked_loss_ignores_padding():
    schedule = NoiseSchedule()
    x0 = torch.zeros(2, 4, 1)
    mask = torch.tensor([[True, True, False, False]] * 2)

    def model(x, k, cond):  # perfect on the first two steps, garbage on the padding
        noise = (x - schedule.alphas_cumprod[k].float().sqrt().reshape(-1, 1, 1) * x0) / (
            1 - schedule.alphas_cumprod[k].float()
        ).sqrt().reshape(-1, 1, 1)
        return torch.cat([noise[:, :2], noise[:, 2:] + 10.0], dim=1)

    g = torch.Generator().manual_seed(0)
    assert float(ddpm_loss(model, schedule, x0, mask=mask, generator=g)) < 1e-8
    assert float(ddpm_loss(model, schedule, x0, generator=g)) > 10.0


def test_the_clean_sample_parametrisation_samples_the_same_law():
    """prediction="sample": the network outputs x0. The exact x0 predictor (derived from the
    exact epsilon one) walked by DDIM gives the epsilon sampler's chunks to float rounding, and
    the loss's target is the clean chunk."""
    eps_schedule = NoiseSchedule()
    x0_schedule = NoiseSchedule(DiffusionConfig(prediction="sample"))
    abar = eps_schedule.alphas_cumprod.float()
    eps = exact_denoiser(eps_schedule)

    def x0_model(x, k, cond):
        a = abar[k].reshape(-1, 1, 1)
        return (x - (1 - a).sqrt() * eps(x, k, cond)) / a.sqrt()

    noise = torch.randn(500, 1, 1, generator=torch.Generator().manual_seed(1))
    a = ddim_sample(eps, eps_schedule, (500, 1, 1), noise=noise)
    b = ddim_sample(x0_model, x0_schedule, (500, 1, 1), noise=noise)
    torch.testing.assert_close(a, b, atol=1e-4, rtol=0)
    x0 = torch.full((2, 3, 1), 0.5)

    def zeros(x, k, cond):
        return torch.zeros_like(x)

    loss = ddpm_loss(zeros, x0_schedule, x0, generator=torch.Generator().manual_seed(0))
    assert float(loss) == pytest.approx(0.25)  # (0 - x0)^2, not the noise's
    with pytest.raises(ValueError, match="valid diffusion prediction types: epsilon, sample"):
        NoiseSchedule(DiffusionConfig(prediction="v"))
