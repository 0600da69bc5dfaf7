"""A small KL-regularised convolutional image autoencoder (the world model's visual latents).

Encoder: per stage a stride-2 3x3 convolution, GroupNorm and SiLU, then a residual 3x3
convolution; a 1x1 convolution to the mean and log-variance of a ``latent_dim``-channel map.
Decoder: the mirror, nearest-neighbour upsampling and convolutions, a sigmoid to [0, 1] RGB.
Loss: mean squared pixel error + ``kl_weight`` times the KL divergence from N(0, I) (the
SD-VAE's recipe without its perceptual and adversarial terms, which need pretrained networks).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from vtbench.omnivta.visual_ae.configuration import VisualAEConfig

from vtbench.learning.encoders import group_norm


class _Stage(nn.Module):
    """A resampling convolution (stride 2 down, or 2x nearest upsampling first) and a residual
    convolution, each with GroupNorm and SiLU."""

    def __init__(self, c_in: int, c_out: int, groups: int, up: bool):
        super().__init__()
        self.up = up
        self.resample = nn.Conv2d(c_in, c_out, 3, stride=1 if up else 2, padding=1)
        self.norm1 = group_norm(c_out, groups)
        self.conv = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.norm2 = group_norm(c_out, groups)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.up:
            x = F.interpolate(x, scale_factor=2.0, mode="nearest")
        x = F.silu(self.norm1(self.resample(x)))
        return x + F.silu(self.norm2(self.conv(x)))


class VisualAE(nn.Module):
    """Images (B, H, W, 3) uint8 or [0, 1] floats <-> latent maps (B, C, H / 16, W / 16)."""

    def __init__(self, cfg: VisualAEConfig = VisualAEConfig()):
        super().__init__()
        self.cfg = cfg
        w = cfg.widths
        chans = (3, *w)
        self.down = nn.Sequential(
            *(_Stage(chans[i], chans[i + 1], cfg.groups, up=False) for i in range(len(w)))
        )
        self.to_stats = nn.Conv2d(w[-1], 2 * cfg.latent_dim, 1)
        self.from_latent = nn.Conv2d(cfg.latent_dim, w[-1], 3, padding=1)
        back = (*reversed(w), w[0])
        self.up = nn.Sequential(
            *(_Stage(back[i], back[i + 1], cfg.groups, up=True) for i in range(len(w)))
        )
        self.to_rgb = nn.Conv2d(w[0], 3, 3, padding=1)

    @property
    def factor(self) -> int:
        return 2 ** len(self.cfg.widths)

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    @staticmethod
    def _pixels(images: torch.Tensor) -> torch.Tensor:
        x = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
        return x.permute(0, 3, 1, 2)

    def encode(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-variance (B, C, h, w) of images (B, H, W, 3)."""
        h, w = images.shape[1:3]
        if h % self.factor or w % self.factor:
            raise ValueError(f"image {h}x{w}: both sides must be multiples of {self.factor}")
        mean, logvar = self.to_stats(self.down(self._pixels(images))).chunk(2, dim=1)
        return mean, logvar.clamp(-20.0, 10.0)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latent maps (B, C, h, w) -> images (B, H, W, 3) in [0, 1]."""
        x = self.up(F.silu(self.from_latent(z)))
        return torch.sigmoid(self.to_rgb(x)).permute(0, 2, 3, 1)

    def loss(self, batch, generator: torch.Generator) -> dict[str, torch.Tensor]:
        images = batch["image"]
        mean, logvar = self.encode(images)
        z = mean + (0.5 * logvar).exp() * torch.randn(mean.shape, generator=generator)
        recon = F.mse_loss(self.decode(z), self._pixels(images).permute(0, 2, 3, 1))
        kl = 0.5 * (mean.pow(2) + logvar.exp() - 1.0 - logvar).mean()
        return {"loss": recon + self.cfg.kl_weight * kl, "recon": recon.detach(), "kl": kl.detach()}
