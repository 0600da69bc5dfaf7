"""RDP's asymmetric tokenizer: a slow latent code of an action chunk, decoded fast with touch.

Reactive Diffusion Policy (Xue et al., RSS 2025) splits a policy in two rates. A *slow* latent
diffusion policy plans, from vision and touch, a short sequence of latent codes; a *fast* decoder
turns the current code into the current action at the control rate, reading that control step's
tactile embedding, so the executed action reacts to a contact change within one control step
while the plan is a chunk old. The tokenizer is asymmetric because only the decoder sees touch:

* **Encoder** (training only): the chunk of ``T`` control-rate actions (B, T, A) ->
  ``Conv1d(A, hidden, k, stride 2) -> ReLU -> Conv1d(hidden, 2 * latent_dim, k, stride 2)``, i.e.
  ``T / 4`` latent steps, each the mean and log-variance of a Gaussian (a KL bottleneck toward
  N(0, I) of weight ``kl_weight``, 1e-6 in RDP: nearly an autoencoder, kept smooth).
* **Decoder**: a one-layer GRU (hidden ``gru_hidden``) over the control steps; step ``j`` takes the
  latent code of its latent step ``j // 4`` (each code covers the 4 control steps of one 15 Hz
  period) concatenated with that step's tactile embedding, and a linear head gives the action.
  At run time :meth:`AsymmetricTokenizer.decode_step` advances it one control step.

Loss: L1 between decoded and demonstrated actions (padded entries past an episode's end masked),
plus ``kl_weight`` times the KL of the codes.

:class:`RDPPolicy` joins the tokenizer to the slow policy, the learning core's
:class:`vtbench.learning.policy.DiffusionPolicy` predicting codes instead of actions.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import nn

from vtbench.data.torch_dataset import AT_ACTIONS
from vtbench.learning.encoders import encode_frames
from vtbench.learning.policy import (
    DiffusionPolicy,
    DiffusionPolicyConfig,
    ObservationConfig,
    ObservationShapes,
)


@dataclass(frozen=True)
class TokenizerConfig:
    """RDP's tokenizer sizes (its public configuration: latent 4 for peeling, 8 for wiping)."""

    latent_dim: int = 8
    hidden: int = 32  # channels of the encoder's first conv
    kernel: int = 5
    gru_hidden: int = 32
    kl_weight: float = 1e-6
    steps_per_latent: int = 4  # two stride-2 convs: one code per 4 control steps


class AsymmetricTokenizer(nn.Module):
    """Action chunk -> latent codes (encoder); codes + per-step touch -> actions (GRU decoder)."""

    def __init__(self, action_dim: int, tactile_dim: int, config: TokenizerConfig):
        super().__init__()
        if config.steps_per_latent != 4:
            raise ValueError("the encoder's two stride-2 convolutions give one code per 4 steps")
        self.config = config
        self.action_dim, self.tactile_dim = int(action_dim), int(tactile_dim)
        k, pad = config.kernel, config.kernel // 2
        self.encoder = nn.Sequential(
            nn.Conv1d(action_dim, config.hidden, k, stride=2, padding=pad),
            nn.ReLU(),
            nn.Conv1d(config.hidden, 2 * config.latent_dim, k, stride=2, padding=pad),
        )
        self.gru = nn.GRU(config.latent_dim + tactile_dim, config.gru_hidden, batch_first=True)
        self.head = nn.Linear(config.gru_hidden, action_dim)

    def encode(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, A) normalised actions, T a multiple of 4 -> mean, log-variance (B, T / 4, L)."""
        if actions.shape[1] % self.config.steps_per_latent:
            raise ValueError(
                f"a chunk of {actions.shape[1]} steps is not a whole number of latent steps "
                f"({self.config.steps_per_latent} control steps each)"
            )
        stats = self.encoder(actions.transpose(1, 2)).transpose(1, 2)
        mean, logvar = stats.chunk(2, dim=-1)
        return mean, logvar.clamp(-20.0, 10.0)

    def decode(
        self, latents: torch.Tensor, tactile: torch.Tensor, hidden: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Codes (B, T / 4, L) and per-step tactile embeddings (B, T, D) -> actions (B, T, A) and
        the GRU's last hidden state."""
        codes = latents.repeat_interleave(self.config.steps_per_latent, dim=1)
        if codes.shape[1] != tactile.shape[1]:
            raise ValueError(
                f"{latents.shape[1]} codes cover {codes.shape[1]} control steps; the tactile "
                f"embeddings cover {tactile.shape[1]}"
            )
        out, hidden = self.gru(torch.cat([codes, tactile], dim=-1), hidden)
        return self.head(out), hidden

    def decode_step(
        self, code: torch.Tensor, tactile: torch.Tensor, hidden: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One control step at run time: code (B, L), tactile embedding (B, D) -> action (B, A)."""
        out, hidden = self.gru(torch.cat([code, tactile], dim=-1)[:, None], hidden)
        return self.head(out[:, 0]), hidden

    def loss(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """L1 reconstruction through a sampled code + ``kl_weight`` KL. ``batch``: ``action``
        (B, T, A), ``tactile`` (B, T, D) and optionally ``action_is_pad`` (B, T)."""
        actions, tactile = batch["action"], batch["tactile"]
        mean, logvar = self.encode(actions)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        codes = mean + torch.exp(0.5 * logvar) * noise
        recon, _ = self.decode(codes, tactile)
        err = (recon - actions).abs().mean(-1)
        if "action_is_pad" in batch:
            keep = (~batch["action_is_pad"]).to(err.dtype)
            l1 = (err * keep).sum() / keep.sum().clamp_min(1.0)
        else:
            l1 = err.mean()
        kl = 0.5 * (mean**2 + logvar.exp() - 1.0 - logvar).sum(-1).mean()
        return {"loss": l1 + self.config.kl_weight * kl, "l1": l1, "kl": kl}


@dataclass(frozen=True)
class RDPConfig:
    """The whole policy: the slow latent diffusion policy (DP+tactile's observation window and
    networks, predicting ``control_chunk / 4`` codes), the tokenizer, and the chunk length."""

    policy: DiffusionPolicyConfig = DiffusionPolicyConfig()
    tokenizer: TokenizerConfig = TokenizerConfig()
    control_chunk: int = 24  # control-rate actions per plan (DP's 6 at 15 Hz)

    @property
    def observation(self) -> ObservationConfig:
        """The slow policy's observation window (what the agent asks the env for)."""
        return self.policy.observation


class RDPPolicy(nn.Module):
    """Tokenizer + latent diffusion policy, trained in two stages and saved as one module.

    ``stage = "tokenizer"``: :meth:`loss` trains the tokenizer on the chunk's control-rate
    actions and the touch observed at each (``<tactile key>_at_actions``), embedded by the slow
    policy's own PCA encoders (RDP: PCA of the marker field, 15 components per pad). Then
    :meth:`fit_latent_range` maps the codes' range to [-1, 1] (the diffusion samples are clipped
    there) and ``stage = "policy"`` trains the latent diffusion policy on the frozen tokenizer's
    codes (posterior means) of the same chunks. :meth:`sample` decodes the codes (stage
    "policy": sampled from the window; "tokenizer": encoded from the demonstrated chunk, the
    reconstruction) with the recorded touch, so the trainer's held-out action error measures
    either stage.
    """

    STAGES = ("tokenizer", "policy")
    config_class = RDPConfig

    def __init__(self, config: RDPConfig, shapes: ObservationShapes, action_dim: int = 7):
        super().__init__()
        tok = config.tokenizer
        if config.control_chunk % tok.steps_per_latent:
            raise ValueError(
                f"control_chunk={config.control_chunk} is not a whole number of latent steps "
                f"({tok.steps_per_latent} control steps each)"
            )
        if not config.policy.observation.tactile_keys:
            raise ValueError("RDP's decoder reads touch: the policy needs tactile_keys")
        self.config = config
        latent = dataclasses.replace(
            config.policy,
            action_dim=tok.latent_dim,
            chunk=config.control_chunk // tok.steps_per_latent,
        )
        self.policy = DiffusionPolicy(latent, shapes)
        touch_dim = sum(e.out_dim for e in self.policy.encoder.tactile.values())
        self.tokenizer = AsymmetricTokenizer(action_dim, touch_dim, tok)
        self.register_buffer("latent_lo", -torch.ones(tok.latent_dim))
        self.register_buffer("latent_hi", torch.ones(tok.latent_dim))
        # The training stage, saved with the weights: a checkpoint of either stage samples as
        # that stage does (reconstruction, or codes sampled from the window).
        self.register_buffer("stage_index", torch.tensor(0))

    @staticmethod
    def window_kwargs(config: RDPConfig, state_columns=None, action_key: str = "action") -> dict:
        """The slow policy's window with a control-rate chunk and the touch at each of its
        steps (the decoder's input)."""
        return {
            **DiffusionPolicy.window_kwargs(config.policy, state_columns, action_key),
            "action_chunk": config.control_chunk,
            "chunk_hz": 60.0,
            "tactile_at_actions": True,
        }

    @property
    def stage(self) -> str:
        return self.STAGES[int(self.stage_index)]

    @property
    def encoder(self):
        """The slow policy's observation encoder (its PCA encoders also embed the decoder's touch)."""
        return self.policy.encoder

    @property
    def tactile_keys(self) -> tuple[str, ...]:
        return tuple(self.policy.encoder.tactile)

    def fit(self, tactile_frames) -> None:
        """Fits the PCA tactile encoders (shared by the window and the decoder's touch)."""
        self.policy.fit(tactile_frames)

    def set_stage(self, stage: str) -> None:
        if stage not in self.STAGES:
            from vtbench.core.errors import unknown_name

            raise unknown_name("RDP training stage", stage, self.STAGES)
        self.stage_index.fill_(self.STAGES.index(stage))
        self.tokenizer.requires_grad_(stage == "tokenizer")
        self.policy.requires_grad_(stage == "policy")

    def touch(self, fields: dict[str, torch.Tensor]) -> torch.Tensor:
        """Per control step, both pads' PCA embedding: {key: (B, T, rows, cols, 3)} -> (B, T, D)."""
        parts = [
            encode_frames(enc, fields[key], 3).reshape(*fields[key].shape[:2], -1)
            for key, enc in self.policy.encoder.tactile.items()
        ]
        return torch.cat(parts, dim=-1)

    def chunk_touch(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.touch({k: batch[f"{k}{AT_ACTIONS}"] for k in self.tactile_keys})

    @torch.no_grad()
    def fit_latent_range(self, chunks: torch.Tensor) -> None:
        """The per-dimension range of the codes of (N, T, A) normalised training chunks."""
        mean, _ = self.tokenizer.encode(chunks)
        flat = mean.reshape(-1, mean.shape[-1])
        lo, hi = flat.min(0).values, flat.max(0).values
        self.latent_lo.copy_(lo)
        self.latent_hi.copy_(torch.where(hi - lo < 1e-6, lo + 1e-6, hi))

    def codes(self, actions: torch.Tensor) -> torch.Tensor:
        """Normalised codes (B, T / 4, L) in [-1, 1] of demonstrated chunks (B, T, A)."""
        mean, _ = self.tokenizer.encode(actions)
        return 2 * (mean - self.latent_lo) / (self.latent_hi - self.latent_lo) - 1

    def latents(self, codes: torch.Tensor) -> torch.Tensor:
        """Normalised codes back to the tokenizer's latent space."""
        return (codes + 1) / 2 * (self.latent_hi - self.latent_lo) + self.latent_lo

    def loss(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator
    ) -> dict[str, torch.Tensor] | torch.Tensor:
        if self.stage == "tokenizer":
            chunk = {"action": batch["action"], "tactile": self.chunk_touch(batch)}
            if "action_is_pad" in batch:
                chunk["action_is_pad"] = batch["action_is_pad"]
            return self.tokenizer.loss(chunk, generator)
        with torch.no_grad():
            codes = self.codes(batch["action"])
        latent_batch = {**batch, "action": codes}
        if "action_is_pad" in batch:  # a code is padding when its first control step is
            per_code = self.config.tokenizer.steps_per_latent
            latent_batch["action_is_pad"] = batch["action_is_pad"][:, ::per_code]
        return self.policy.loss(latent_batch, generator)

    @torch.no_grad()
    def plan_latents(
        self,
        batch: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        steps: int | None = None,
    ) -> torch.Tensor:
        """The slow plan: latent codes (B, control_chunk / 4, L) sampled from the window."""
        return self.latents(self.policy.sample(batch, generator, steps))

    @torch.no_grad()
    def sample(
        self,
        batch: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        steps: int | None = None,
    ) -> torch.Tensor:
        """Normalised control-rate chunks (B, T, A) decoded with the recorded touch."""
        if self.stage == "tokenizer":
            latents, _ = self.tokenizer.encode(batch["action"])
        else:
            latents = self.plan_latents(batch, generator, steps)
        actions, _ = self.tokenizer.decode(latents, self.chunk_touch(batch))
        return actions
