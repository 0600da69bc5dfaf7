"""The visuo-tactile world model (VTWM): two spatio-temporal diffusion transformer streams.

The paper's section "Visuo-Tactile World Model", sized for a CPU:

* **Sequences.** A window is ``K = history + horizon`` latent steps (one per 15 Hz chunk step).
  The tactile stream's step is the TactileVAE latent map of both pads, (2, C, h, w) (2 x 8 x 9 x
  5 for Xense): 2 h w tokens of C channels. The visual stream's step is the visual
  autoencoder's map of that step's wrist frame, (C_v, 6, 6): 36 tokens. Both are standardised
  per channel by their spread in the training latents (:meth:`WorldModel.fit`).
* **Temporal mask.** The first ``history`` steps are conditioning frames (``m_i = 1``): they
  enter clean, marked by a learned embedding, and only the others are noised and denoised.
* **Blocks** (DiT-style with adaLN-Zero): attention among the tokens of one step (space), then
  among the steps of one token position (time), then an MLP; the scale, shift and gate of each
  come from the diffusion step's embedding plus the condition vector.
* **Multimodal observation conditioner** (shared by both streams): the conditioning steps'
  visual latents, tactile latents and the history of end-effector positions (projected onto the
  current wrist image by default, :mod:`omnivta.world_model.data`) each through a linear layer,
  concatenated and fused by one linear projection.
* **Loss** (:meth:`WorldModel.loss`): the masked diffusion loss of each stream (epsilon
  prediction, only on ``1 - m``), plus on the tactile stream ``lambda_dyn`` times the same error
  weighted by the dynamic map ``w_dyn`` (the clipped frame-to-frame change of the raw field,
  pooled to the latent resolution) and ``lambda_amp`` times it weighted by the amplitude map
  ``w_amp`` (the clipped field magnitude), as in the paper's equations.
* **Prediction** (:meth:`WorldModel.predict`): at policy time only the tactile stream runs,
  DDIM from noise over the future steps with the clean conditioning steps in place.

With ``objective="mse"`` the same network is the table's deterministic baseline: it sees the
conditioning steps and zeros in the future positions and regresses the future latents directly.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from vtbench.omnivta.world_model.configuration import WorldModelConfig

from vtbench.learning.diffusion import NoiseSchedule, ddim_sample


def masked_mean(err: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """The mean of ``err`` over the entries ``keep`` selects (``keep`` broadcasts to ``err``):
    the paper's ``(1 - m) * ||eps - eps_theta||^2`` normalised by the entries that count, so the
    conditioning frames contribute nothing, whatever the network returns there."""
    keep = keep.to(err.dtype).expand_as(err)
    return (err * keep).sum() / keep.sum().clamp_min(1.0)


def timestep_embedding(k: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10_000.0) * torch.arange(half, dtype=torch.float32) / half)
    args = k.float()[:, None] * freqs[None]
    return torch.cat([args.sin(), args.cos()], dim=-1)


class Attention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (N, L, D)
        n, length, d = x.shape
        q, k, v = self.qkv(x).reshape(n, length, 3, self.heads, d // self.heads).unbind(2)
        y = F.scaled_dot_product_attention(q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2))
        return self.out(y.transpose(1, 2).reshape(n, length, d))


class SpatioTemporalBlock(nn.Module):
    """Space attention, time attention and an MLP, each modulated by the condition (adaLN-Zero:
    the gates start at zero, so a fresh block is the identity)."""

    def __init__(self, width: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(width, elementwise_affine=False) for _ in range(3))
        self.space = Attention(width, heads)
        self.time = Attention(width, heads)
        self.mlp = nn.Sequential(
            nn.Linear(width, mlp_ratio * width), nn.GELU(), nn.Linear(mlp_ratio * width, width)
        )
        self.modulation = nn.Linear(width, 9 * width)
        nn.init.zeros_(self.modulation.weight)
        nn.init.zeros_(self.modulation.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Tokens (B, K, S, D) and the condition (B, D)."""
        b, k, s, d = x.shape
        mods = self.modulation(F.silu(cond))[:, None, None].chunk(9, dim=-1)

        def modulated(i: int) -> torch.Tensor:
            return self.norms[i](x) * (1 + mods[3 * i + 1]) + mods[3 * i]

        x = x + mods[2] * self.space(modulated(0).reshape(b * k, s, d)).reshape(b, k, s, d)
        t = modulated(1).transpose(1, 2).reshape(b * s, k, d)
        x = x + mods[5] * self.time(t).reshape(b, s, k, d).transpose(1, 2)
        return x + mods[8] * self.mlp(modulated(2))


class Stream(nn.Module):
    """One modality's denoiser over (B, K, S, C) token sequences (S tokens of C channels)."""

    def __init__(self, cfg: WorldModelConfig, tokens: int, channels: int):
        super().__init__()
        steps, w = cfg.history + cfg.horizon, cfg.width
        self.embed = nn.Linear(channels, w)
        self.space_pos = nn.Parameter(torch.randn(tokens, w) * 0.02)
        self.time_pos = nn.Parameter(torch.randn(steps, w) * 0.02)
        self.role = nn.Parameter(torch.zeros(2, w))  # 0: generated step, 1: conditioning step
        self.blocks = nn.ModuleList(
            SpatioTemporalBlock(w, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.depth)
        )
        self.final_norm = nn.LayerNorm(w, elementwise_affine=False)
        self.final_mod = nn.Linear(w, 2 * w)
        self.head = nn.Linear(w, channels)
        for layer in (self.final_mod, self.head):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, x: torch.Tensor, mask: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """``x`` (B, K, S, C), ``mask`` (K,) 1 on conditioning steps, ``cond`` (B, D)."""
        h = (
            self.embed(x)
            + self.space_pos
            + self.time_pos[:, None]
            + self.role[mask.long()][:, None]
        )
        for block in self.blocks:
            h = block(h, cond)
        shift, scale = self.final_mod(F.silu(cond))[:, None, None].chunk(2, dim=-1)
        return self.head(self.final_norm(h) * (1 + scale) + shift)


class WorldModel(nn.Module):
    """The VTWM (see the module docstring).

    ``tactile_shape`` is one step's tactile latent (pads, C, h, w); ``visual_shape`` one step's
    visual latent (C_v, h_v, w_v); ``action_dim`` the size of one end-effector position of the
    condition (2 for the image-plane projection, 3 otherwise).
    """

    def __init__(
        self,
        cfg: WorldModelConfig,
        tactile_shape: tuple[int, int, int, int],
        visual_shape: tuple[int, int, int],
        action_steps: int,
    ):
        super().__init__()
        self.cfg = cfg
        self.tactile_shape, self.visual_shape = tuple(tactile_shape), tuple(visual_shape)
        pads, c, h, w = self.tactile_shape
        cv, hv, wv = self.visual_shape
        action_dim = 2 if cfg.action_encoding == "2d" else 3
        self.action_steps = int(action_steps)
        self.tactile = Stream(cfg, pads * h * w, c)
        self.visual = Stream(cfg, hv * wv, cv) if cfg.joint_generation else None
        width = cfg.width
        self.cond_tactile = nn.Linear(cfg.history * int(np.prod(self.tactile_shape)), width)
        self.cond_visual = nn.Linear(cfg.history * int(np.prod(self.visual_shape)), width)
        self.cond_action = nn.Sequential(
            nn.Linear(self.action_steps * action_dim, width), nn.SiLU(), nn.Linear(width, width)
        )
        self.fuse = nn.Linear(3 * width, width)
        self.time_mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.schedule = NoiseSchedule(cfg.diffusion)
        self.register_buffer("tactile_scale", torch.ones(c))
        self.register_buffer("visual_scale", torch.ones(cv))
        mask = torch.zeros(cfg.history + cfg.horizon)
        mask[: cfg.history] = 1.0
        self.register_buffer("mask", mask)

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    @property
    def noise_shape(self) -> tuple[int, int, int]:
        """One sample's DDIM noise for :meth:`predict`: (horizon, tactile tokens, C)."""
        pads, c, h, w = self.tactile_shape
        return (self.cfg.horizon, pads * h * w, c)

    def fit(self, tactile: np.ndarray, visual: np.ndarray) -> None:
        """Per-channel spreads of training latents: tactile (N, pads, C, h, w), visual (N, C_v,
        h_v, w_v)."""
        t = np.moveaxis(np.asarray(tactile, np.float64), 2, 0).reshape(tactile.shape[2], -1)
        v = np.moveaxis(np.asarray(visual, np.float64), 1, 0).reshape(visual.shape[1], -1)
        self.tactile_scale.copy_(torch.from_numpy(np.maximum(t.std(1), 1e-6)).float())
        self.visual_scale.copy_(torch.from_numpy(np.maximum(v.std(1), 1e-6)).float())

    # -- tokens ---------------------------------------------------------------------------------
    def _tactile_tokens(self, z: torch.Tensor) -> torch.Tensor:
        """(B, K, pads, C, h, w) latents -> standardised (B, K, pads * h * w, C) tokens."""
        b, k, p, c, h, w = z.shape
        z = z / self.tactile_scale[:, None, None]
        return z.permute(0, 1, 2, 4, 5, 3).reshape(b, k, p * h * w, c)

    def _tactile_latents(self, tokens: torch.Tensor) -> torch.Tensor:
        p, c, h, w = self.tactile_shape
        b, k = tokens.shape[:2]
        z = tokens.reshape(b, k, p, h, w, c).permute(0, 1, 2, 5, 3, 4)
        return z * self.tactile_scale[:, None, None]

    def _visual_tokens(self, z: torch.Tensor) -> torch.Tensor:
        b, k, c, h, w = z.shape
        z = z / self.visual_scale[:, None, None]
        return z.permute(0, 1, 3, 4, 2).reshape(b, k, h * w, c)

    def condition(self, batch: dict) -> torch.Tensor:
        """The shared condition vector (B, D) from the conditioning steps and the actions."""
        c = self.cfg.history
        tac = self._tactile_tokens(batch["tactile"][:, :c]).flatten(1)
        vis = self._visual_tokens(batch["visual"][:, :c]).flatten(1)
        act = batch["action"].flatten(1)
        parts = [self.cond_tactile(tac), self.cond_visual(vis), self.cond_action(act)]
        return self.fuse(torch.cat(parts, dim=-1))

    def _denoise(self, stream: Stream, x, k, cond, clean_history):
        """Noise prediction of a stream for future tokens ``x`` at diffusion steps ``k``."""
        seq = torch.cat([clean_history, x], dim=1)
        c = self.cfg.history
        emb = self.time_mlp(timestep_embedding(k, self.cfg.width)) + cond
        return stream(seq, self.mask, emb)[:, c:]

    # -- training -------------------------------------------------------------------------------
    def loss(self, batch: dict, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """The paper's L_VTWM (tactile stream) plus the visual stream's masked diffusion loss.

        ``batch``: ``tactile`` (B, K, pads, C, h, w), ``visual`` (B, K, C_v, h_v, w_v),
        ``action`` (B, steps, 2 | 3), ``dyn`` and ``amp`` (B, K, pads, h, w) weight maps."""
        cfg = self.cfg
        cond = self.condition(batch)
        tac = self._tactile_tokens(batch["tactile"])
        b = tac.shape[0]
        keep = (1.0 - self.mask)[None, :, None, None]  # (1, K, 1, 1): 1 on generated steps
        weights = {
            name: batch[name].flatten(2)[..., None]  # (B, K, pads * h * w, 1), token order
            for name in ("dyn", "amp")
        }
        if cfg.objective == "mse":
            inputs = tac * self.mask[None, :, None, None]
            pred = self.tactile(inputs, self.mask, cond)
            err = (pred - tac) ** 2
            out = {"tactile": masked_mean(err, keep)}
            out["loss"] = out["tactile"]
            return out
        k = torch.randint(0, cfg.diffusion.train_steps, (b,), generator=generator)
        emb = self.time_mlp(timestep_embedding(k, cfg.width)) + cond
        terms = {}
        err = self._stream_error(self.tactile, tac, k, emb, generator)
        terms["tactile"] = masked_mean(err, keep)
        terms["dyn"] = masked_mean(err * weights["dyn"], keep)
        terms["amp"] = masked_mean(err * weights["amp"], keep)
        loss = terms["tactile"] + cfg.dynamic_weight * terms["dyn"]
        loss = loss + cfg.amplitude_weight * terms["amp"]
        if self.visual is not None:
            vis = self._visual_tokens(batch["visual"])
            terms["visual"] = masked_mean(
                self._stream_error(self.visual, vis, k, emb, generator), keep
            )
            loss = loss + terms["visual"]
        return {"loss": loss, **{n: v.detach() for n, v in terms.items()}}

    def _stream_error(self, stream: Stream, x0, k, emb, generator) -> torch.Tensor:
        """Squared error (B, K, S, C) of a stream's noise (or clean-sample) prediction; the
        conditioning steps are clean (the temporal mask), the generated ones noised to step
        ``k``."""
        noise = torch.randn(x0.shape, generator=generator)
        m = self.mask[None, :, None, None]
        noisy = m * x0 + (1 - m) * self.schedule.add_noise(x0, noise, k)
        return (stream(noisy, self.mask, emb) - self.schedule.target(x0, noise)) ** 2

    # -- prediction -----------------------------------------------------------------------------
    @torch.no_grad()
    def predict(
        self,
        batch: dict,
        generator: torch.Generator | None = None,
        steps: int | None = None,
        noise: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Future tactile latents (B, horizon, pads, C, h, w) from the conditioning steps of
        ``batch`` (its future steps, if present, are not read); tactile stream only. ``noise``
        (B, horizon, tokens, C) fixes DDIM's initial sample (else drawn from ``generator``): a
        sample's prediction then does not depend on the batch it is in."""
        cfg = self.cfg
        cond = self.condition(batch)
        history = self._tactile_tokens(batch["tactile"][:, : cfg.history])
        b, _, s, c = history.shape
        shape = (b, cfg.horizon, s, c)
        if cfg.objective == "mse":
            seq = torch.cat([history, torch.zeros(shape)], dim=1)
            pred = self.tactile(seq, self.mask, cond)[:, cfg.history :]
            return self._tactile_latents(pred)

        def denoiser(x, k, _):
            return self._denoise(self.tactile, x, k, cond, history)

        x = ddim_sample(
            denoiser, self.schedule, shape, steps=steps, generator=generator, noise=noise
        )
        return self._tactile_latents(x)
