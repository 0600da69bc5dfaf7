"""A diffusion policy that denoises the action chunk and the force each action leads to.

The force-aware baselines predict contact force with their actions and use it at execution:
KineDex (an admittance offset toward the predicted force) and ForceMimic (hybrid force-position
control when the predicted force is large). Both are this one model: the learning core's
:class:`DiffusionPolicy` with ``action_dim`` 7 + k, the k force components of a recorded stream
(``force_key``, ``force_columns``; the wrist wrench's force part in the TCP frame by default,
:mod:`vtbench.sim.wrench`), labelled with the stream's sample one step after each action
(:class:`vtbench.data.torch_dataset.WindowDataset`'s ``force_key``). The DDPM loss covers both
parts equally (both min-max normalised to [-1, 1]), so the force is an output of the same
denoiser, not a separate head; :meth:`ActionForcePolicy.sample` gives the actions alone, so the
trainer's held-out action error reads it as any policy.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from vtbench.agents.runtime import interpolate_linear
from vtbench.core.env import ActionScale
from vtbench.data.torch_dataset import FORCE_KEY
from vtbench.learning.agent import DiffusionPolicyAgent
from vtbench.learning.policy import (
    DiffusionPolicy,
    DiffusionPolicyConfig,
    ObservationConfig,
    ObservationShapes,
    planning_width,
    window_to_batch,
)
from vtbench.sim.camera import rotation_from_columns


@dataclass(frozen=True)
class ActionForceConfig:
    """A diffusion policy's config, its chunk extended by ``force_columns`` of ``force_key``."""

    policy: DiffusionPolicyConfig = DiffusionPolicyConfig()
    force_key: str = "wrench"
    force_columns: tuple[int, ...] = (0, 1, 2)  # Fx, Fy, Fz in the TCP frame

    @property
    def observation(self) -> ObservationConfig:
        return self.policy.observation


class ActionForcePolicy(nn.Module):
    """Diffusion over (action, force) chunks; :meth:`sample` gives the actions,
    :meth:`sample_with_force` both."""

    config_class = ActionForceConfig

    def __init__(self, config: ActionForceConfig, shapes: ObservationShapes):
        super().__init__()
        self.config = config
        self.action_dim = config.policy.action_dim
        joint = dataclasses.replace(
            config.policy, action_dim=self.action_dim + len(config.force_columns)
        )
        self.policy = DiffusionPolicy(joint, shapes)

    @staticmethod
    def window_kwargs(config: ActionForceConfig, state_columns=None, action_key="action") -> dict:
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


class ActionForceAgent(DiffusionPolicyAgent):
    """Base of the agents running an :class:`ActionForcePolicy` (KineDex, ForceMimic).

    Every plan samples the action and force chunks (un-normalised: env action units and
    newtons); :meth:`schedule` keeps the force of every control step until the next plan
    (``self.planned_force``, interpolated like the actions), and the subclass's ``correct`` uses
    it against the measured wrench (``obs["wrench"]``, which these agents ask the env for).
    ``window_inputs`` adds inputs built from the window (ForceMimic's point clouds).
    """

    policy_class = ActionForcePolicy

    def __init__(self, checkpoint=None, inference_steps=None, tactile: str = "observed"):
        super().__init__(checkpoint, inference_steps, tactile)
        self.env_kwargs["wrench"] = True
        self.step_m = ActionScale().max_translation_m  # metres per unit of translation action
        self.planned_force: np.ndarray | None = None

    def window_inputs(self, window: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return window

    def plan(self, window: dict[str, np.ndarray]) -> np.ndarray:
        """(chunk, 7 + k): the actions, then the force each leads to."""
        m = self.active
        cfg = m.config
        window = self.window_inputs(window)
        batch = window_to_batch(window, cfg.observation, m.normalizer, m.state_columns)
        gen = torch.Generator().manual_seed(int(self.seed) * 10_007 + self.plans)
        actions, forces = m.policy.sample_with_force(batch, gen, self.inference_steps)
        force = m.normalizer.unminmax(cfg.force_key, forces[0].numpy(), cfg.force_columns)
        width = planning_width(window, cfg.observation)
        action = m.normalizer.unnormalize_action(actions[0].numpy(), width)
        return np.concatenate([action, force], axis=1).astype(np.float64)

    def schedule(self, plan: np.ndarray) -> np.ndarray:
        self.planned_force = interpolate_linear(
            plan[:, 7:], self.chunk_hz, self.control_hz, self.replan_every
        )
        return super().schedule(plan[:, :7])

    def tcp_rotation(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The TCP's rotation (world from TCP) from the proprio vector's two columns."""
        p = np.asarray(obs["proprio"], np.float64)
        return rotation_from_columns(p[3:6], p[6:9])
