"""DDPM training and DDIM sampling of action chunks (Diffusion Policy's recipe).

Forward process: ``x_k = sqrt(abar_k) x_0 + sqrt(1 - abar_k) eps`` for a step ``k`` of
``train_steps`` (100) with ``eps ~ N(0, I)``. The noise schedule is the squared cosine of Nichol &
Dhariwal: ``abar(t) = cos^2((t + s) / (1 + s) * pi / 2)``, s = 0.008, discretised into betas
capped at 0.999 so the last step stays invertible. Unlike DDPM's linear schedule it does not
destroy most of the signal within the first third of the steps.

Training (:func:`ddpm_loss`): the network predicts ``eps`` from ``(x_k, k, condition)``
(``prediction="epsilon"``), or the clean sample ``x0`` itself (``prediction="sample"``, which
Diffusion Policy's reference also offers: its errors do not grow by ``1 / sqrt(abar_k)`` at the
noisiest steps); the loss is the mean squared error against that target, optionally masked
(padded chunk entries past an episode's end).

Inference (:func:`ddim_sample`): DDIM (Song et al.) walks a subsequence of the training steps
(``inference_steps``, 10 by default: 90, 80, .., 0 of 100) from pure noise. At each step the
clean-sample estimate ``x0 = (x_k - sqrt(1 - abar_k) eps) / sqrt(abar_k)`` is clipped to
``[-clip, clip]`` (the data lie in [-1, 1] after min-max normalisation), the noise estimate is made
consistent with the clipped ``x0``, and the sample moves to the previous step's noise level
``x_prev = sqrt(abar_prev) x0 + sqrt(1 - abar_prev - sigma^2) eps + sigma z``, with ``sigma``
set by ``eta`` (0: deterministic). After the last step ``abar_prev`` is 1, i.e. the output is
the clean estimate itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from vtbench.core.errors import unknown_name
from vtbench.learning.config import DiffusionConfig

Denoiser = Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor]


def squared_cosine_betas(steps: int, max_beta: float = 0.999, s: float = 0.008) -> torch.Tensor:
    """Betas whose cumulative product follows ``cos^2((t + s) / (1 + s) * pi / 2)``."""

    def abar(t: float) -> float:
        return math.cos((t + s) / (1 + s) * math.pi / 2) ** 2

    betas = [min(1 - abar((i + 1) / steps) / abar(i / steps), max_beta) for i in range(steps)]
    return torch.tensor(betas, dtype=torch.float64)


SCHEDULES = {"squared_cosine": squared_cosine_betas}
PREDICTIONS = ("epsilon", "sample")


class NoiseSchedule:
    """The cumulative signal fractions ``abar_k`` of a :class:`DiffusionConfig`."""

    def __init__(self, config: DiffusionConfig = DiffusionConfig()):
        if config.schedule not in SCHEDULES:
            raise unknown_name("noise schedule", config.schedule, SCHEDULES)
        if config.prediction not in PREDICTIONS:
            raise unknown_name("diffusion prediction type", config.prediction, PREDICTIONS)
        if config.train_steps < 1:
            raise ValueError(f"train_steps={config.train_steps!r} must be a positive integer")
        if not 1 <= config.inference_steps <= config.train_steps:
            raise ValueError(
                f"inference_steps={config.inference_steps!r} must lie in [1, "
                f"train_steps={config.train_steps}]"
            )
        self.config = config
        betas = SCHEDULES[config.schedule](config.train_steps)
        self.alphas_cumprod = torch.cumprod(1.0 - betas, dim=0)  # float64

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """``x_k`` of clean samples ``x0`` (B, ...) at steps ``k`` (B,)."""
        a = self.alphas_cumprod.to(x0.device)[k].to(x0.dtype)
        a = a.reshape(-1, *([1] * (x0.ndim - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def target(self, x0: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """What the network is trained to output: the noise or the clean sample."""
        return x0 if self.config.prediction == "sample" else noise

    def split(self, x: torch.Tensor, out: torch.Tensor, a: float):
        """(x0, eps) of a network output at a noisy sample ``x`` with signal fraction ``a``."""
        if self.config.prediction == "sample":
            return out, (x - math.sqrt(a) * out) / math.sqrt(1 - a)
        return (x - math.sqrt(1 - a) * out) / math.sqrt(a), out

    def inference_timesteps(self, steps: int | None = None) -> list[int]:
        """DDIM's steps, evenly spaced from 0: e.g. 90, 80, .., 0 for 10 of 100."""
        n = self.config.inference_steps if steps is None else int(steps)
        total = self.config.train_steps
        if not 1 <= n <= total:
            raise ValueError(f"DDIM steps={n!r} must lie in [1, train_steps={total}]")
        ratio = total // n
        return [i * ratio for i in reversed(range(n))]


def ddpm_loss(
    model: Denoiser,
    schedule: NoiseSchedule,
    x0: torch.Tensor,
    cond: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """The denoising loss of ``model`` on clean chunks ``x0`` (B, T, A) (its target per
    ``prediction``: the noise or the clean chunk).

    Draws one step per sample uniformly from the training steps and one noise tensor;
    ``mask`` (B, T) marks the entries that count (False: padding past the episode's end).
    """
    b = x0.shape[0]
    k = torch.randint(0, schedule.config.train_steps, (b,), generator=generator)
    noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype).to(x0.device)
    k = k.to(x0.device)
    pred = model(schedule.add_noise(x0, noise, k), k, cond)
    err = (pred - schedule.target(x0, noise)) ** 2
    if mask is None:
        return err.mean()
    m = mask.to(err.dtype)[..., None].expand_as(err)
    return (err * m).sum() / m.sum().clamp_min(1.0)


@torch.no_grad()
def ddim_sample(
    model: Denoiser,
    schedule: NoiseSchedule,
    shape: tuple[int, ...],
    cond: torch.Tensor | None = None,
    steps: int | None = None,
    generator: torch.Generator | None = None,
    noise: torch.Tensor | None = None,
) -> torch.Tensor:
    """Samples clean chunks of ``shape`` (B, T, A) from noise; see the module docstring.

    ``noise`` fixes the initial sample (else it is drawn from ``generator``); ``steps``
    overrides the config's ``inference_steps``.
    """
    cfg = schedule.config
    x = noise if noise is not None else torch.randn(shape, generator=generator)
    device = cond.device if cond is not None else x.device
    x = x.to(device=device, dtype=torch.float32)
    abar = schedule.alphas_cumprod
    ks = schedule.inference_timesteps(steps)
    for i, k in enumerate(ks):
        a = float(abar[k])
        a_prev = float(abar[ks[i + 1]]) if i + 1 < len(ks) else 1.0
        x0, eps = schedule.split(x, model(x, torch.full((shape[0],), k, device=device), cond), a)
        if cfg.clip_sample > 0:
            x0 = x0.clamp(-cfg.clip_sample, cfg.clip_sample)
            eps = (x - math.sqrt(a) * x0) / math.sqrt(1 - a)
        sigma = cfg.eta * math.sqrt(max((1 - a_prev) / (1 - a) * (1 - a / a_prev), 0.0))
        x = math.sqrt(a_prev) * x0 + math.sqrt(max(1 - a_prev - sigma**2, 0.0)) * eps
        if sigma > 0:
            z = torch.randn(x.shape, generator=generator).to(device)
            x = x + sigma * z
    return x
