"""TactileVAE: a causal spatio-temporal encoder of marker fields and an implicit decoder.

The paper's tactile tokenizer (its section "TactileVAE"), sized for a CPU:

* **Input**: marker-displacement frames, (T, rows, cols, 3) per pad in mm, T a multiple of the
  temporal compression (4: one latent step per 15 Hz chunk step of four 60 Hz frames). Each
  channel is divided by its spread in the training frames (:meth:`TactileVAE.fit`), so a sensor
  whose fields are ten times larger is not ten times louder in the loss.
* **Encoder**: a projection-in causal 3-D convolution, ``downsample`` modules (a spatial
  stride-2 causal convolution and a residual block of causal 3-D convolutions each), then the temporal
  compression: the features of frames 4k..4k+3 are stacked into the channels of latent step k,
  and a projection-out convolution gives the mean and log-variance of a ``latent_dim``-channel
  feature map of about (rows / 2^M) x (cols / 2^M). *Causal*: every convolution pads time only in
  front, and the GroupNorm statistics are taken per frame (over channels and space), so latent
  step k depends on frames up to 4k + 3 and never on later ones, as at deployment.
* **Implicit decoder**: the displacement at a pad point x in [-1, 1]^2 (columns, rows; the corner
  markers at the corners) is an MLP of the positional encoding gamma(x), the latent features
  interpolated bilinearly at x (Phi(z, x)) and which of the latent step's four frames is asked
  for (the paper leaves this implicit: a latent step covers four frames, so the decoder is told
  the frame's phase, one-hot). Being a function of continuous coordinates, it serves any lattice:
  the 35 x 20 Xense, 20 x 20 Tac3D and 9 x 7 GelSight Mini fields go through the same weights.
* **Loss**: squared error at query points drawn uniformly on the pad, against the field
  interpolated bilinearly from the marker lattice there, plus ``kl_weight`` (1e-6) times the KL
  divergence of the latent Gaussian from N(0, I).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from vtbench.omnivta.tactile_vae.configuration import TactileVAEConfig

from vtbench.learning.encoders import group_norm
from vtbench.learning.reconstruction import channel_spread, clip_weighted


class CausalConv3d(nn.Module):
    """3-D convolution over (time, rows, cols) that sees the current and past frames only: time
    is padded with ``k_t - 1`` zeros in front and none behind; space symmetrically."""

    def __init__(self, c_in: int, c_out: int, kernel=(3, 3, 3), spatial_stride: int = 1):
        super().__init__()
        kt, kh, kw = kernel
        self.pad_t = kt - 1
        self.conv = nn.Conv3d(
            c_in, c_out, kernel, (1, spatial_stride, spatial_stride), (0, kh // 2, kw // 2)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, T, H, W)
        return self.conv(F.pad(x, (0, 0, 0, 0, self.pad_t, 0)))


class FrameNorm(nn.Module):
    """GroupNorm of each frame on its own (statistics over channels and space, never time)."""

    def __init__(self, channels: int, groups: int):
        super().__init__()
        self.norm = group_norm(channels, groups)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, t, h, w = x.shape
        y = self.norm(x.transpose(1, 2).reshape(b * t, c, h, w))
        return y.reshape(b, t, c, h, w).transpose(1, 2)


class CausalResBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, groups: int):
        super().__init__()
        self.conv1, self.norm1 = CausalConv3d(c_in, c_out), FrameNorm(c_out, groups)
        self.conv2, self.norm2 = CausalConv3d(c_out, c_out), FrameNorm(c_out, groups)
        self.skip = nn.Identity() if c_in == c_out else nn.Conv3d(c_in, c_out, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.silu(self.norm1(self.conv1(x)))
        return F.silu(self.norm2(self.conv2(y)) + self.skip(x))


class TactileEncoder(nn.Module):
    """Frames (B, T, rows, cols, 3) -> mean and log-variance (B, T / 4, C, h, w)."""

    def __init__(self, cfg: TactileVAEConfig):
        super().__init__()
        w = cfg.width
        self.compression = cfg.temporal_compression
        self.proj_in = CausalConv3d(3, w)
        # Stride first: the residual block then runs at the lower resolution (a 3-D conv at the
        # full 35 x 20 lattice costs 4x one at half of it).
        self.down = nn.ModuleList(
            nn.Sequential(CausalConv3d(w, w, spatial_stride=2), CausalResBlock(w, w, cfg.groups))
            for _ in range(cfg.downsample)
        )
        self.proj_out = CausalConv3d(w * self.compression, 2 * cfg.latent_dim, (1, 3, 3))

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, t = frames.shape[:2]
        if t % self.compression:
            raise ValueError(f"{t} frames: a multiple of {self.compression} is needed")
        x = self.proj_in(frames.permute(0, 4, 1, 2, 3))  # (B, 3, T, H, W)
        for module in self.down:
            x = module(x)
        _, c, _, h, w = x.shape
        k = t // self.compression  # frames 4k..4k+3 -> the channels of latent step k
        x = x.reshape(b, c, k, self.compression, h, w).permute(0, 1, 3, 2, 4, 5)
        stats = self.proj_out(x.reshape(b, c * self.compression, k, h, w))
        mean, logvar = stats.transpose(1, 2).chunk(2, dim=2)
        return mean, logvar.clamp(-20.0, 10.0)


def positional_encoding(xy: torch.Tensor, frequencies: int) -> torch.Tensor:
    """gamma(x): x itself and sin / cos of 2^i * pi * x for i < ``frequencies`` (last axis 2)."""
    scales = (2.0 ** torch.arange(frequencies, dtype=xy.dtype)) * math.pi
    angles = xy[..., None] * scales  # (..., 2, F)
    return torch.cat([xy, angles.sin().flatten(-2), angles.cos().flatten(-2)], dim=-1)


def sample_at(maps: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
    """Bilinear values of maps (N, C, h, w) at points xy (N, Q, 2) in [-1, 1] (x along the
    columns, y along the rows; the corners at the corner cells) -> (N, Q, C)."""
    out = F.grid_sample(maps, xy[:, :, None, :], mode="bilinear", align_corners=True)
    return out[..., 0].transpose(1, 2)


def lattice_points(rows: int, cols: int) -> torch.Tensor:
    """The markers' pad coordinates (rows * cols, 2), row-major, in [-1, 1]."""
    y = torch.linspace(-1.0, 1.0, rows)
    x = torch.linspace(-1.0, 1.0, cols)
    gy, gx = torch.meshgrid(y, x, indexing="ij")
    return torch.stack([gx.flatten(), gy.flatten()], dim=-1)


def field_at(frames: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
    """The marker field (N, rows, cols, 3) interpolated bilinearly at xy (N, Q, 2) -> (N, Q, 3):
    the training targets (at the markers themselves, the markers' own values)."""
    return sample_at(frames.permute(0, 3, 1, 2), xy)


class ImplicitDecoder(nn.Module):
    """d(x) = MLP(gamma(x), Phi(z, x), phase): the displacement at any pad point."""

    def __init__(self, cfg: TactileVAEConfig):
        super().__init__()
        self.cfg = cfg
        width = 2 + 4 * cfg.pe_frequencies + cfg.latent_dim + cfg.temporal_compression
        layers: list[nn.Module] = []
        for hidden in cfg.decoder_hidden:
            layers += [nn.Linear(width, hidden), nn.SiLU()]
            width = hidden
        layers.append(nn.Linear(width, 3))
        self.mlp = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor, xy: torch.Tensor, phase: torch.Tensor) -> torch.Tensor:
        """z (N, C, h, w) latent maps, xy (N, Q, 2) query points, phase (N,) frame index within
        the latent step -> displacements (N, Q, 3) in normalised units."""
        n, q = xy.shape[:2]
        onehot = F.one_hot(phase, self.cfg.temporal_compression).to(xy.dtype)
        feats = [
            positional_encoding(xy, self.cfg.pe_frequencies),
            sample_at(z, xy),
            onehot[:, None, :].expand(n, q, -1),
        ]
        return self.mlp(torch.cat(feats, dim=-1))


DECODERS = ("implicit", "grid", "grid_pe")


class GridDecoder(nn.Module):
    """The ablation without the implicit decoder: no query points; the latent map is upsampled
    bilinearly to the marker lattice and two 3x3 convolutions and a 1x1 decode every marker
    (``pe``: with positional-encoding channels of the markers' pad coordinates)."""

    def __init__(self, cfg: TactileVAEConfig, pe: bool):
        super().__init__()
        self.cfg, self.pe = cfg, pe
        width = cfg.latent_dim + cfg.temporal_compression + (2 + 4 * cfg.pe_frequencies) * pe
        hidden = 2 * cfg.width
        self.net = nn.Sequential(
            nn.Conv2d(width, hidden, 3, padding=1),
            nn.SiLU(),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.SiLU(),
            nn.Conv2d(hidden, 3, 1),
        )

    def forward(self, z: torch.Tensor, rows: int, cols: int, phase: torch.Tensor) -> torch.Tensor:
        """z (N, C, h, w), phase (N,) -> displacements at the markers (N, rows * cols, 3)."""
        n = len(z)
        maps = [F.interpolate(z, size=(rows, cols), mode="bilinear", align_corners=True)]
        onehot = F.one_hot(phase, self.cfg.temporal_compression).to(z.dtype)
        maps.append(onehot[:, :, None, None].expand(-1, -1, rows, cols))
        if self.pe:
            pe = positional_encoding(lattice_points(rows, cols), self.cfg.pe_frequencies)
            maps.append(pe.T.reshape(1, -1, rows, cols).expand(n, -1, -1, -1))
        out = self.net(torch.cat(maps, dim=1))  # (N, 3, rows, cols)
        return out.flatten(2).transpose(1, 2)


class TactileVAE(nn.Module):
    """The TactileVAE (see the module docstring)."""

    def __init__(self, cfg: TactileVAEConfig = TactileVAEConfig()):
        super().__init__()
        if cfg.decoder not in DECODERS:
            raise ValueError(f"TactileVAE decoder {cfg.decoder!r}; valid: {', '.join(DECODERS)}")
        self.cfg = cfg
        self.encoder = TactileEncoder(cfg)
        if cfg.decoder == "implicit":
            self.decoder = ImplicitDecoder(cfg)
        else:
            self.decoder = GridDecoder(cfg, pe=cfg.decoder == "grid_pe")
        self.register_buffer("scale", torch.ones(3))

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def fit(self, frames: np.ndarray) -> None:
        """Sets the per-channel input scale from training frames (N, rows, cols, 3), mm."""
        self.scale.copy_(channel_spread(frames))

    def encode(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Frames (B, T, rows, cols, 3), mm -> latent mean and log-variance (B, T/4, C, h, w);
        (B, T/4, C, 1, 1) without ``spatial_latent``."""
        mean, logvar = self.encoder(frames / self.scale)
        if not self.cfg.spatial_latent:  # the ablation: one token per latent step
            mean = mean.amax(dim=(-2, -1), keepdim=True)
            logvar = logvar.mean(dim=(-2, -1), keepdim=True)
        return mean, logvar

    def decode(self, z: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """Latents (B, K, C, h, w) and pad points xy (Q, 2) -> fields (B, 4K, Q, 3) in mm."""
        if self.cfg.decoder != "implicit":
            raise ValueError(f"a {self.cfg.decoder!r} decoder has no query points: decode_lattice")
        b, k = z.shape[:2]
        maps, phase = self._per_frame(z)
        out = self.decoder(maps, xy.expand(len(maps), -1, -1), phase)
        return out.reshape(b, k * self.cfg.temporal_compression, -1, 3) * self.scale

    def decode_lattice(self, z: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
        """Latents (B, K, C, h, w) -> fields at a rows x cols lattice (B, 4K, rows, cols, 3), mm."""
        if self.cfg.decoder == "implicit":
            out = self.decode(z, lattice_points(rows, cols))
        else:
            maps, phase = self._per_frame(z)
            out = self.decoder(maps, rows, cols, phase) * self.scale
        return out.reshape(z.shape[0], -1, rows, cols, 3)

    def _per_frame(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One latent map per frame (B * 4K, C, h, w) and each frame's phase in its step."""
        r = self.cfg.temporal_compression
        phase = torch.arange(r).repeat(z.shape[0] * z.shape[1])
        return z.repeat_interleave(r, dim=1).flatten(0, 1), phase

    def reconstruct(self, frames: torch.Tensor) -> torch.Tensor:
        """The fields decoded at the markers from the latent means (B, T, rows, cols, 3), mm."""
        mean, _ = self.encode(frames)
        return self.decode_lattice(mean, *frames.shape[2:4])

    def loss(self, batch, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """Reconstruction at uniformly drawn pad points + kl_weight * KL (see the docstring).

        ``batch``: frames (B, T, rows, cols, 3) mm, or a dict of such tensors, one per sensor
        (:meth:`vtbench.data.tactile_clips.TactileClips.collate`), weighted by their clips."""
        recon, kl = clip_weighted(batch, lambda frames: self._terms(frames, generator))
        loss = recon + self.cfg.kl_weight * kl
        return {"loss": loss, "recon": recon.detach(), "kl": kl.detach()}

    def _terms(self, frames: torch.Tensor, generator: torch.Generator):
        cfg = self.cfg
        b, t, rows, cols = frames.shape[:4]
        mean, logvar = self.encode(frames)
        noise = torch.randn(mean.shape, generator=generator)
        maps, phase = self._per_frame(mean + (0.5 * logvar).exp() * noise)  # (B*T, C, h, w)
        scaled = frames.flatten(0, 1) / self.scale
        if cfg.decoder == "implicit":
            xy = torch.rand(b * t, cfg.queries_per_frame, 2, generator=generator) * 2.0 - 1.0
            pred, target = self.decoder(maps, xy, phase), field_at(scaled, xy)
        else:  # no query points: every marker
            pred, target = self.decoder(maps, rows, cols, phase), scaled.reshape(b * t, -1, 3)
        kl = 0.5 * (mean.pow(2) + logvar.exp() - 1.0 - logvar).mean()
        return torch.stack([F.mse_loss(pred, target), kl])
