"""Diffusion Policy's conditional 1-D U-Net over the action chunk's time axis.

The network maps a noisy action chunk (B, T, A), the diffusion step k and a global condition
(the flattened observation features) to the predicted noise (B, T, A). Its structure follows the
published ConditionalUnet1D:

* the condition of every residual block is ``[step embedding, observation features]``; the step
  embedding is sinusoidal -> Linear(d, 4d) -> Mish -> Linear(4d, d);
* a residual block is Conv1d -> GroupNorm -> Mish twice; between the two, FiLM: a Mish + Linear
  of the condition gives a per-channel scale and bias applied to the first conv's output; a 1x1
  conv on the shortcut where the widths differ;
* the encoder has one level per ``down_dims`` entry (two residual blocks each) with a stride-2
  conv downsampling after every level but the last, two residual blocks in the middle, and a
  decoder that concatenates the matching encoder output, applies two residual blocks and
  upsamples (transposed conv), followed by a conv block and a 1x1 conv back to A channels. As
  in the reference, the decoder has one level fewer than the encoder, so the first level's
  output is not concatenated.

Chunks whose length is not a multiple of ``2 ** (levels - 1)`` (6 actions at 15 Hz, the paper's
chunk) are padded at the end by repeating the last step and cropped back after the network, so
any horizon works; only the first T outputs are returned, so the padding never reaches the loss.
"""

from __future__ import annotations

import itertools
import math

import torch
import torch.nn.functional as F
from torch import nn

from vtbench.learning.config import UNetConfig
from vtbench.learning.encoders import group_norm


class SinusoidalEmbedding(nn.Module):
    """Step k -> [sin(k w_i), cos(k w_i)], w_i geometric from 1 to 1/10000 (Transformer's)."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2:
            raise ValueError(f"step embedding dimension {dim} must be even")
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half) / max(half - 1, 1))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        arg = k.float()[:, None] * self.freqs[None]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class ConvBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish, length preserving."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2),
            group_norm(c_out, groups),
            nn.Mish(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class FiLMResidualBlock(nn.Module):
    """Two conv blocks with FiLM (per-channel scale, bias from the condition) between them."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.block1 = ConvBlock(c_in, c_out, kernel, groups)
        self.block2 = ConvBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.shortcut = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond)[:, :, None].chunk(2, dim=1)
        y = self.block2(scale * self.block1(x) + bias)
        return y + self.shortcut(x)


class ConditionalUnet1D(nn.Module):
    """Predicts the noise of a noisy action chunk; see the module docstring for the structure."""

    def __init__(self, action_dim: int, cond_dim: int, config: UNetConfig = UNetConfig()):
        super().__init__()
        if not config.down_dims:
            raise ValueError("down_dims needs at least one level")
        self.config = config
        self.action_dim, self.cond_dim = int(action_dim), int(cond_dim)
        d, k, g = config.step_embed_dim, config.kernel_size, config.groups
        self.step_encoder = nn.Sequential(
            SinusoidalEmbedding(d), nn.Linear(d, 4 * d), nn.Mish(), nn.Linear(4 * d, d)
        )
        film_dim = d + self.cond_dim
        dims = [self.action_dim, *config.down_dims]
        levels = len(config.down_dims)
        self.down = nn.ModuleList()
        for i, (c_in, c_out) in enumerate(itertools.pairwise(dims)):
            last = i == levels - 1
            self.down.append(
                nn.ModuleList(
                    [
                        FiLMResidualBlock(c_in, c_out, film_dim, k, g),
                        FiLMResidualBlock(c_out, c_out, film_dim, k, g),
                        nn.Identity() if last else nn.Conv1d(c_out, c_out, 3, 2, 1),
                    ]
                )
            )
        mid = dims[-1]
        self.mid = nn.ModuleList([FiLMResidualBlock(mid, mid, film_dim, k, g) for _ in range(2)])
        self.up = nn.ModuleList()
        for c_in, c_out in reversed(list(itertools.pairwise(dims[1:]))):
            self.up.append(
                nn.ModuleList(
                    [
                        FiLMResidualBlock(2 * c_out, c_in, film_dim, k, g),
                        FiLMResidualBlock(c_in, c_in, film_dim, k, g),
                        nn.ConvTranspose1d(c_in, c_in, 4, 2, 1),
                    ]
                )
            )
        first = config.down_dims[0]
        self.final = nn.Sequential(
            ConvBlock(first, first, k, g), nn.Conv1d(first, self.action_dim, 1)
        )
        self.multiple = 2 ** (levels - 1)

    def forward(
        self, sample: torch.Tensor, step: torch.Tensor, cond: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``sample`` (B, T, A), ``step`` (B,) or scalar, ``cond`` (B, cond_dim) -> (B, T, A)."""
        b, horizon, a = sample.shape
        if a != self.action_dim:
            raise ValueError(
                f"expected {self.action_dim} action dims, got shape {tuple(sample.shape)}"
            )
        step = torch.as_tensor(step, device=sample.device).reshape(-1).expand(b)
        c = self.step_encoder(step)
        if self.cond_dim:
            if cond is None or cond.shape != (b, self.cond_dim):
                got = None if cond is None else tuple(cond.shape)
                raise ValueError(f"expected a condition of shape {(b, self.cond_dim)}, got {got}")
            c = torch.cat([c, cond], dim=-1)
        pad = -horizon % self.multiple
        x = sample.transpose(1, 2)  # (B, A, T): convolve over time
        if pad:
            x = F.pad(x, (0, pad), mode="replicate")
        skips = []
        for block1, block2, downsample in self.down:
            x = block2(block1(x, c), c)
            skips.append(x)
            x = downsample(x)
        skips.pop(0)  # the first level's output has no decoder level
        for block in self.mid:
            x = block(x, c)
        for block1, block2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(block2(block1(x, c), c))
        return self.final(x)[:, :, :horizon].transpose(1, 2)
