"""TactileVAE settings (frozen, saved in its checkpoints).

The paper's TactileVAE has about 2M parameters (its table of component sizes) and trains on 8
GPUs; the default here is CPU-sized (0.09M, ``TactileVAE.num_parameters``; one loss and gradient
of 16 windows of 8 Xense frames took 0.29 s on one shared core) with
the same structure: projection-in, ``downsample`` modules (spatial factor ``2 ** downsample``),
temporal compression 4 (one latent step per four 60 Hz frames, one 15 Hz chunk step),
projection-out to a ``latent_dim``-channel Gaussian, and an implicit decoder. ``decoder`` and
``spatial_latent`` select the paper's ablation variants (``modeling.py``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TactileVAEConfig:
    width: int = 16  # channels of the encoder (the 3-D convolutions dominate its cost)
    downsample: int = 2  # M: spatial downsampling modules, each halving rows and columns
    latent_dim: int = 8  # C: channels of the latent feature map
    temporal_compression: int = 4  # frames per latent step
    groups: int = 8  # GroupNorm groups (normalised per frame, so the encoder stays causal)
    pe_frequencies: int = 6  # positional encoding: sin / cos of 2^i * pi * x, i < this
    decoder_hidden: tuple[int, ...] = (128, 128, 128)
    kl_weight: float = 1e-6  # the paper's lambda_KL
    queries_per_frame: int = 64  # uniformly sampled decoder queries per frame in training
    # The paper's ablations (its TactileVAE ablation table): "implicit" (the full decoder),
    # "grid" (no query points: the latent map upsampled to the lattice, convolutions decode it,
    # trained at the markers only), "grid_pe" (the same with positional-encoding channels).
    decoder: str = "implicit"
    spatial_latent: bool = True  # False: one latent token per step (the map max-pooled)
