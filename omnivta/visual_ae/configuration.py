"""Visual autoencoder settings (frozen, saved in its checkpoints).

The paper's world model takes image latents from a pretrained SD-VAE (8x spatial compression, 4
channels). Nothing can be downloaded here, so vtbench trains a small KL-regularised convolutional
autoencoder on the standard datasets' wrist frames instead: 96 x 96 RGB to a 6 x 6 x 8 latent
map (16x spatial compression, 288 numbers for 27,648), small enough that the world model's visual
stream is 36 tokens per frame on a CPU.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VisualAEConfig:
    widths: tuple[int, ...] = (8, 24, 48, 64)  # channels of the stride-2 stages (96 -> 6)
    latent_dim: int = 8  # channels of the latent map
    groups: int = 8  # GroupNorm groups
    kl_weight: float = 1e-6  # as the SD-VAE's KL term: a small pull towards N(0, I)
