"""kinedex: KineDex, the paper's baseline that predicts contact force with its actions and
tracks it by force control at execution.

The policy is the learning core's :class:`vtbench.learning.force.ActionForcePolicy` (one
diffusion policy over the action chunk and the wrist force each action leads to);
:mod:`.configuration` holds its sizes and the admittance law. Every 4
control steps the agent plans a chunk of 6 actions and 6 forces at 15 Hz; both are interpolated
to 60 Hz, and every control step the admittance offset of the TCP position is updated from the
predicted force of that step and the wrist wrench measured now (``obs["wrench"]``, which the
agent asks the env for). ``force_control=False`` runs the same plans without the offset: the
ablation of the paper's "without force control".
"""

from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from vtbench.baselines.kinedex.configuration import (
    ADMITTANCE,
    INFERENCE_STEPS,
    POLICY,
    TRAIN,
    AdmittanceConfig,
)

from vtbench.core.env import ActionScale
from vtbench.learning.agent import DiffusionPolicyAgent
from vtbench.learning.force import ActionForcePolicy
from vtbench.learning.policy import window_to_batch
from vtbench.sim.camera import rotation_from_columns


def interpolate_linear(chunk: np.ndarray, chunk_hz: float, control_hz: float, n: int) -> np.ndarray:
    """(k, d) values at ``chunk_hz`` -> (n, d) at ``control_hz``, linear, the last one held."""
    times = np.arange(len(chunk)) / chunk_hz
    at = np.arange(n) / control_hz
    return np.stack([np.interp(at, times, chunk[:, d]) for d in range(chunk.shape[1])], axis=1)


class KineDexAgent(DiffusionPolicyAgent):
    """KineDex (checkpoints: baselines/kinedex/checkpoints/<family>.pt)."""

    name = "kinedex"
    policy_config = POLICY
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    policy_class = ActionForcePolicy
    admittance: ClassVar[AdmittanceConfig] = ADMITTANCE

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        inference_steps: int | None = None,
        tactile: str = "observed",
        force_control: bool = True,
    ):
        super().__init__(checkpoint, inference_steps, tactile)
        self.env_kwargs["wrench"] = True  # the measured force of the admittance law
        self.force_control = bool(force_control)
        self.step_m = ActionScale().max_translation_m
        self._offset = np.zeros(3)

    def on_reset(self, spec, seed: int) -> None:
        super().on_reset(spec, seed)
        self._offset = np.zeros(3)
        self._force = None

    def plan(self, window: dict[str, np.ndarray]) -> np.ndarray:
        m = self.active
        batch = window_to_batch(window, m.config.observation, m.normalizer, m.state_columns)
        gen = torch.Generator().manual_seed(int(self.seed) * 10_007 + self.plans)
        actions, forces = m.policy.sample_with_force(batch, gen, self.inference_steps)
        cfg = m.config
        force = m.normalizer.unminmax(cfg.force_key, forces[0].numpy(), cfg.force_columns)
        action = m.normalizer.unnormalize_action(actions[0].numpy())
        return np.concatenate([action, force], axis=1).astype(np.float64)

    def schedule(self, plan: np.ndarray) -> np.ndarray:
        self._force = interpolate_linear(
            plan[:, 7:], self.chunk_hz, self.control_hz, self.replan_every
        )
        return super().schedule(plan[:, :7])

    def correct(self, obs: dict[str, np.ndarray], slow_action: np.ndarray) -> np.ndarray:
        """The change of the admittance offset this step, in action units (see configuration)."""
        residual = np.zeros(7)
        if not self.force_control:
            return residual
        a = self.admittance
        predicted = self._force[self._since_plan]
        measured = np.asarray(obs["wrench"][:3], np.float64)
        offset_tcp = np.clip(-(predicted - measured) / a.stiffness_n_per_m, -a.limit_m, a.limit_m)
        p = np.asarray(obs["proprio"], np.float64)
        offset = rotation_from_columns(p[3:6], p[6:9]) @ offset_tcp
        residual[:3] = (offset - self._offset) / self.step_m
        self._offset = offset
        return residual


AGENT = KineDexAgent
