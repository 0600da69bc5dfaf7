"""The adaptive fusion policy's touch pathway: the LTD encoder and the contact-gated fusion.

**Latent Tactile Differential encoder** (:class:`LTDEncoder`). The current tactile latent map of
both pads (the TactileVAE's latents of the newest latent step, (pads, C, h, w)) is aggregated in
space by a 2-D convolution and a max-pool over positions and pads into ``f_c``; the world model's
predicted latents (K steps of the same maps) by another 2-D convolution and max-pool per step,
then in time by a 1-D convolution and a max-pool over the steps into ``f_p``. The representation
is ``f_t = concat(f_c, f_p, f_p - f_c)``: the difference is what the prediction says will change,
zero where the model expects the contact to stay as it is.

**Adaptive fusion** (:class:`AdaptiveFusion`). A contact head (MLP, sigmoid; trained with BCE on
labels of whether contact occurs within the predicted window) reads ``f_t``; a gate of two fully
connected layers reads ``concat(contact logit, f_t)`` and gives per-channel weights ``W_t`` and
``W_v = 1 - W_t`` (a sigmoid: the two always sum to one). ``f_t`` is projected linearly to the
visual feature's width, and ``f_vt = concat(W_v * f_v, W_t * proj(f_t))``. The gate does not read
the image: the tactile representation already carries the predicted contact.
"""

from __future__ import annotations

import torch
from torch import nn
from vtbench.omnivta.policy.configuration import AFPConfig, FusionConfig, LTDConfig
from vtbench.omnivta.policy.touch import CONTACT, CURRENT_LATENT, PREDICTED_LATENTS

from vtbench.learning.diffusion import ddpm_loss
from vtbench.learning.encoders import encode_frames
from vtbench.learning.policy import DiffusionPolicy, ObservationEncoder, ObservationShapes

REPRESENTATIONS = ("ltd", "concat", "current")


class LTDEncoder(nn.Module):
    """(current (B, P, C, h, w), predicted (B, K, P, C, h, w)) -> f_t (B, 3 * width); the
    ablations ``concat`` and ``current`` project their features to the same width."""

    def __init__(self, channels: int, config: LTDConfig = LTDConfig()):
        super().__init__()
        if config.representation not in REPRESENTATIONS:
            raise ValueError(
                f"tactile representation {config.representation!r}; valid: "
                f"{', '.join(REPRESENTATIONS)}"
            )
        w = config.width
        self.config = config
        self.current = nn.Sequential(nn.Conv2d(channels, w, 3, padding=1), nn.ReLU())
        self.predicted = nn.Sequential(nn.Conv2d(channels, w, 3, padding=1), nn.ReLU())
        k = config.temporal_kernel
        self.temporal = nn.Sequential(nn.Conv1d(w, w, k, padding=k // 2), nn.ReLU())
        self.out_dim = 3 * w
        inputs = {"ltd": 0, "concat": 2 * w, "current": w}[config.representation]
        self.project = nn.Linear(inputs, self.out_dim) if inputs else None

    @staticmethod
    def _pool(conv: nn.Module, maps: torch.Tensor) -> torch.Tensor:
        """(N, P, C, h, w) -> (N, width): the conv per pad, max over pads and positions."""
        n, p = maps.shape[:2]
        y = conv(maps.flatten(0, 1))  # (N * P, width, h, w)
        return y.reshape(n, p, y.shape[1], -1).amax(dim=(1, 3))

    def forward(self, current: torch.Tensor, predicted: torch.Tensor) -> torch.Tensor:
        return self.combine(self.current_features(current), self.predicted_features(predicted))

    def current_features(self, current: torch.Tensor) -> torch.Tensor:
        """f_c (B, width) of the current latent maps (B, P, C, h, w)."""
        return self._pool(self.current, current)

    def predicted_features(self, predicted: torch.Tensor) -> torch.Tensor:
        """f_p (B, width) of the predicted latent maps (B, K, P, C, h, w)."""
        b, k = predicted.shape[:2]
        per_step = self._pool(self.predicted, predicted.flatten(0, 1)).reshape(b, k, -1)
        return self.temporal(per_step.transpose(1, 2)).amax(dim=-1)

    def combine(self, f_c: torch.Tensor, f_p: torch.Tensor) -> torch.Tensor:
        representation = self.config.representation
        if representation == "ltd":
            return torch.cat([f_c, f_p, f_p - f_c], dim=-1)
        if representation == "concat":
            return self.project(torch.cat([f_c, f_p], dim=-1))
        return self.project(f_c)


class AdaptiveFusion(nn.Module):
    """(f_t, f_v) -> (f_vt, contact logit, W_t); see the module docstring."""

    def __init__(self, tactile_dim: int, visual_dim: int, config: FusionConfig = FusionConfig()):
        super().__init__()
        self.config = config
        self.contact = nn.Sequential(
            nn.Linear(tactile_dim, config.contact_hidden),
            nn.ReLU(),
            nn.Linear(config.contact_hidden, 1),
        )
        self.gate = nn.Sequential(
            nn.Linear(tactile_dim + 1, config.gate_hidden),
            nn.ReLU(),
            nn.Linear(config.gate_hidden, visual_dim),
        )
        self.project = nn.Linear(tactile_dim, visual_dim)
        self.out_dim = 2 * visual_dim

    def forward(
        self, f_t: torch.Tensor, f_v: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        logit = self.contact(f_t)[:, 0]
        if not self.config.gating:  # the ablation: direct concatenation, equal weights
            w_t = torch.full_like(f_v, 0.5)
            return torch.cat([f_v, self.project(f_t)], dim=-1), logit, w_t
        w_t = torch.sigmoid(self.gate(torch.cat([logit[:, None], f_t], dim=-1)))
        fused = torch.cat([(1.0 - w_t) * f_v, w_t * self.project(f_t)], dim=-1)
        return fused, logit, w_t

    def contact_loss(self, logit: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
        return nn.functional.binary_cross_entropy_with_logits(logit, label.to(logit.dtype))


class AFPEncoder(nn.Module):
    """A window -> the AFP's condition ``concat(f_vt, proprio features)`` (B, out_dim).

    The image and proprio encoders are the core's (:class:`ObservationEncoder` built without
    touch); the touch is the LTD encoder's ``f_t`` of the batch's current and predicted latents,
    fused with the visual feature by :class:`AdaptiveFusion`. The latest contact logit and
    tactile weights are kept (``last_contact_logit``, ``last_tactile_weight``) for the loss and
    the gating figure."""

    def __init__(self, config: AFPConfig, shapes: ObservationShapes):
        super().__init__()
        obs = config.policy.observation
        if obs.tactile_keys:
            raise ValueError("the AFP reads touch as TactileVAE latents, not raw tactile_keys")
        self.base = ObservationEncoder(config.policy, shapes)
        self.ltd = LTDEncoder(config.latent_channels, config.ltd)
        visual_dim = obs.visual_frames * sum(e.out_dim for e in self.base.images.values())
        self.fusion = AdaptiveFusion(self.ltd.out_dim, visual_dim, config.fusion)
        self.out_dim = self.fusion.out_dim + obs.proprio_samples * self.base.proprio.out_dim
        self.last_contact_logit: torch.Tensor | None = None
        self.last_tactile_weight: torch.Tensor | None = None

    def fit(self, tactile_frames) -> None:  # nothing fitted: the latents come standardised
        del tactile_frames

    def hold_tactile_at_mean(self, hold: bool = True) -> None:
        if hold:
            raise ValueError(
                "the AFP reads touch as TactileVAE latents and predictions, not tactile features: "
                "the held-at-mean diagnostic applies to the tactile-feature policies"
            )

    def forward(self, batch, generator=None) -> torch.Tensor:
        return self.encode(batch, generator)[0]

    def encode(self, batch, generator=None):
        base = self.base
        images = base.image_features(batch, generator)
        f_v = torch.cat([f.flatten(1) for f in images.values()], dim=-1)
        f_t = self.ltd(batch[CURRENT_LATENT], batch[PREDICTED_LATENTS])
        fused, logit, w_t = self.fusion(f_t, f_v)
        self.last_contact_logit, self.last_tactile_weight = logit, w_t
        proprio = encode_frames(base.proprio, batch[base.obs.proprio_key], 1)
        return torch.cat([fused, proprio], dim=-1), images


class AFPPolicy(DiffusionPolicy):
    """The adaptive fusion policy: the core's diffusion head on :class:`AFPEncoder`'s condition,
    trained with ``L_act + lambda_ct * L_bce`` (the contact head's BCE on ``batch["contact"]``),
    and beside it the reflexive controller (``reflex``) that a second stage trains."""

    config_class = AFPConfig

    def __init__(self, config: AFPConfig, shapes: ObservationShapes):
        from vtbench.omnivta.policy.reflex import RLTC

        super().__init__(config.policy, shapes, encoder=AFPEncoder(config, shapes))
        self.afp_config = config
        self.reflex = RLTC(config.latent_channels, config.reflex)
        self.stage = "policy"

    def set_stage(self, stage: str) -> None:
        """``"policy"``: the slow policy trains (the RLTC is not in its loss); ``"reflex"``: the
        RLTC trains on :class:`vtbench.omnivta.policy.reflex.RecoverySamples`, the rest frozen."""
        if stage not in ("policy", "reflex"):
            raise ValueError(f"AFP stage {stage!r}; valid: policy, reflex")
        self.stage = stage
        for name, p in self.named_parameters():
            p.requires_grad_(stage == "policy" or name.startswith("reflex."))

    @staticmethod
    def window_kwargs(config: AFPConfig, state_columns=None, action_key: str = "action"):
        """The camera and proprio windows of the slow policy's inner config (the touch is added
        by :class:`vtbench.omnivta.policy.touch.AFPWindows`)."""
        return DiffusionPolicy.window_kwargs(config.policy, state_columns, action_key)

    def loss(self, batch, generator):
        if self.stage == "reflex":
            return self.reflex.loss(batch)
        cond, _ = self.encoder.encode(batch, generator)
        mask = ~batch["action_is_pad"] if "action_is_pad" in batch else None
        act = ddpm_loss(self.unet, self.schedule, batch["action"], cond, mask, generator)
        bce = self.encoder.fusion.contact_loss(self.encoder.last_contact_logit, batch[CONTACT])
        weight = self.afp_config.fusion.contact_weight
        return {"loss": act + weight * bce, "action": act, "contact": bce}
