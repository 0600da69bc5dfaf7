"""The TactileVAE's baselines in the paper's reconstruction table: PCA and a PointNet autoencoder.

Both reconstruct a field frame by frame and are given the TactileVAE's latent size per frame on
each lattice (:func:`latent_size_per_frame`: C x h x w numbers per latent step of four frames,
divided by four; 90 on the 35 x 20 Xense lattice, 50 on the 20 x 20 Tac3D, 12 on the 9 x 7
GelSight Mini), so the comparison is at equal compression.

- :class:`PCAReconstruction`: per lattice, the principal axes of the training frames (the
  learning core's :class:`vtbench.learning.encoders.PCAEncoder`), projected and back.
- :class:`PointNetAE`: markers as points (pad coordinates and displacement), a shared point MLP
  and a max-pool to one global code, then a fully connected head per lattice back to every
  marker's displacement (the classic point-cloud autoencoder; its code has the largest lattice's
  latent size, so it is never smaller than the TactileVAE's). Trained with the same trainer and
  clips as the TactileVAE, on two frames of each clip per step (the model sees one frame at a
  time, and its per-point MLP over every marker of every frame of a batch would cost 1-3 s a
  step on one core).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from vtbench.omnivta.tactile_vae.configuration import TactileVAEConfig
from vtbench.omnivta.tactile_vae.modeling import lattice_points

from vtbench.learning.config import PCAConfig
from vtbench.learning.encoders import PCAEncoder
from vtbench.learning.reconstruction import channel_spread, clip_weighted

PCA_FIT_FRAMES = 20_000  # per lattice, drawn from the training clips


def latent_size_per_frame(cfg: TactileVAEConfig, rows: int, cols: int) -> int:
    """The TactileVAE's latent numbers per frame on a rows x cols lattice."""
    h, w = rows, cols
    for _ in range(cfg.downsample):
        h, w = math.ceil(h / 2), math.ceil(w / 2)
    return max(1, cfg.latent_dim * h * w // cfg.temporal_compression)


def lattice_key(rows: int, cols: int) -> str:
    return f"{rows}x{cols}"


class PCAReconstruction:
    """Per lattice, a PCA of the training frames with the TactileVAE's latent size, or with
    ``components`` per frame on every lattice (15: the PCA tactile features of RDP and of
    DP+tactile)."""

    def __init__(
        self,
        clips,
        cfg: TactileVAEConfig = TactileVAEConfig(),
        seed: int = 0,
        components: int | None = None,
    ):
        self.pcas: dict[str, PCAEncoder] = {}
        rng = np.random.default_rng([int(seed), 0x9CA])
        by_lattice: dict[str, list[np.ndarray]] = {}
        for src in clips.sources:
            by_lattice.setdefault(lattice_key(*src.fields.shape[1:3]), []).append(src.fields)
        for key, parts in sorted(by_lattice.items()):
            frames = np.concatenate(parts)
            if len(frames) > PCA_FIT_FRAMES:
                frames = frames[np.sort(rng.choice(len(frames), PCA_FIT_FRAMES, replace=False))]
            rows, cols = frames.shape[1:3]
            k = components or latent_size_per_frame(cfg, rows, cols)
            self.pcas[key] = PCAEncoder(rows * cols * 3, PCAConfig(components=k)).fit(frames)

    @torch.no_grad()
    def reconstruct(self, frames: torch.Tensor) -> torch.Tensor:
        pca = self.pcas[lattice_key(*frames.shape[-3:-1])]
        flat = frames.reshape(-1, frames.shape[-3:].numel()).float()
        coords = (flat - pca.mean) @ pca.axes.T
        return (coords @ pca.axes + pca.mean).reshape(frames.shape)


@dataclass(frozen=True)
class PointNetConfig:
    point_hidden: tuple[int, ...] = (32, 64, 128)  # the shared per-point MLP
    code_dim: int = 90  # the largest lattice's latent size per frame (Xense, 35 x 20)
    head_hidden: int = 128
    frames_per_clip: int = 2  # frames of each clip drawn per training step (it is per frame)
    lattices: tuple[tuple[int, int], ...] = ((35, 20), (9, 7), (20, 20))


class PointNetAE(nn.Module):
    """Markers as points -> one global code -> every marker's displacement (see the module doc)."""

    def __init__(self, cfg: PointNetConfig = PointNetConfig()):
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        width = 5  # pad x, y in [-1, 1] and the displacement, scaled
        for hidden in cfg.point_hidden:
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        self.point_mlp = nn.Sequential(*layers)
        self.to_code = nn.Linear(width, cfg.code_dim)
        self.heads = nn.ModuleDict(
            {
                lattice_key(r, c): nn.Sequential(
                    nn.Linear(cfg.code_dim, cfg.head_hidden),
                    nn.ReLU(),
                    nn.Linear(cfg.head_hidden, r * c * 3),
                )
                for r, c in cfg.lattices
            }
        )
        self.register_buffer("scale", torch.ones(3))

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def fit(self, fields: np.ndarray) -> None:
        """Per-channel input scale from training displacements (..., 3), as the TactileVAE's."""
        self.scale.copy_(channel_spread(fields))

    def _forward(self, frames: torch.Tensor) -> torch.Tensor:
        """Frames (..., rows, cols, 3) mm -> reconstructions in scaled units (N, rows*cols, 3)."""
        rows, cols = frames.shape[-3:-1]
        key = lattice_key(rows, cols)
        if key not in self.heads:
            raise ValueError(
                f"no decoder head for a {key} lattice (heads: {', '.join(self.heads)})"
            )
        x = frames.reshape(-1, rows * cols, 3) / self.scale
        xy = lattice_points(rows, cols).expand(len(x), -1, -1)
        code = self.to_code(self.point_mlp(torch.cat([xy, x], dim=-1)).amax(dim=1))
        return self.heads[key](code).reshape(len(x), rows * cols, 3)

    def loss(self, batch, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Mean squared error of every marker of every frame, in scaled units; ``batch`` as the
        TactileVAE's (one tensor, or one per sensor), weighted by clips."""

        def term(frames):
            if generator is not None and frames.ndim == 5:  # a few frames of each clip
                k = self.cfg.frames_per_clip
                frames = frames[:, torch.randint(frames.shape[1], (k,), generator=generator)]
            rows, cols = frames.shape[-3:-1]
            target = frames.reshape(-1, rows * cols, 3) / self.scale
            return F.mse_loss(self._forward(frames), target)

        return {"loss": clip_weighted(batch, term)}

    @torch.no_grad()
    def reconstruct(self, frames: torch.Tensor) -> torch.Tensor:
        return (self._forward(frames) * self.scale).reshape(frames.shape)
