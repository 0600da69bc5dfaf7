"""KineDex's policy: one diffusion policy denoising the action chunk and the force it leads to.

KineDex (2025) trains a visuo-tactile diffusion policy on kinesthetic demonstrations that jointly
predicts, per step of the chunk, the action and the contact force, and uses the predicted force
at execution through force control (its paper: 74.4% mean success with force control, 57.7%
better than without). Here the force is the wrist wrench's force part, three components in the
TCP frame (:mod:`vtbench.sim.wrench`), not the pads' normal force: on a parallel gripper holding a
sponge, a peeler or a knife, the force the task is about (sponge on the surface, blade on the
skin) reaches the hand as the wrench, while the pads' normal force is the grip, which the width
command already sets. The label of action ``t`` is the force measured after it (step ``t + 1``).

:class:`KineDexPolicy` is the learning core's :class:`DiffusionPolicy` with ``action_dim`` 7 + 3:
the DDPM loss covers both parts equally (both min-max normalised to [-1, 1]), so the force is a
learned output of the same denoiser, not a separate head.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import nn

from vtbench.data.torch_dataset import FORCE_KEY
from vtbench.learning.policy import (
    DiffusionPolicy,
    DiffusionPolicyConfig,
    ObservationConfig,
    ObservationShapes,
)


@dataclass(frozen=True)
class KineDexConfig:
    """DP+tactile's policy, its chunk extended by the force of ``force_columns`` of ``force_key``."""

    policy: DiffusionPolicyConfig = DiffusionPolicyConfig()
    force_key: str = "wrench"
    force_columns: tuple[int, ...] = (0, 1, 2)  # Fx, Fy, Fz in the TCP frame

    @property
    def observation(self) -> ObservationConfig:
        return self.policy.observation


class KineDexPolicy(nn.Module):
    """Diffusion over (action, force) chunks; :meth:`sample` gives the actions,
    :meth:`sample_with_force` both."""

    config_class = KineDexConfig

    def __init__(self, config: KineDexConfig, shapes: ObservationShapes):
        super().__init__()
        self.config = config
        self.action_dim = config.policy.action_dim
        joint = dataclasses.replace(
            config.policy, action_dim=self.action_dim + len(config.force_columns)
        )
        self.policy = DiffusionPolicy(joint, shapes)

    @staticmethod
    def window_kwargs(config: KineDexConfig, state_columns=None, action_key="action") -> dict:
        return {
            **DiffusionPolicy.window_kwargs(config.policy, state_columns, action_key),
            "force_key": config.force_key,
        }

    @property
    def encoder(self):
        return self.policy.encoder

    def fit(self, tactile_frames) -> None:
        self.policy.fit(tactile_frames)

    def loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator):
        force = batch[FORCE_KEY][..., list(self.config.force_columns)]
        return self.policy.loss(
            {**batch, "action": torch.cat([batch["action"], force], -1)}, generator
        )

    @torch.no_grad()
    def sample_with_force(
        self,
        batch: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        steps: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised action chunks (B, chunk, 7) and force chunks (B, chunk, 3)."""
        joint = self.policy.sample(batch, generator, steps)
        return joint[..., : self.action_dim], joint[..., self.action_dim :]

    @torch.no_grad()
    def sample(self, batch, generator=None, steps=None) -> torch.Tensor:
        return self.sample_with_force(batch, generator, steps)[0]
