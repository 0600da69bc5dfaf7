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
from vtbench.baselines.kinedex.configuration import (
    ADMITTANCE,
    INFERENCE_STEPS,
    POLICY,
    TRAIN,
    AdmittanceConfig,
)

from vtbench.learning.force import ActionForceAgent


class KineDexAgent(ActionForceAgent):
    """KineDex (checkpoints: baselines/kinedex/checkpoints/<family>.pt)."""

    name = "kinedex"
    policy_config = POLICY
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    admittance: ClassVar[AdmittanceConfig] = ADMITTANCE

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        inference_steps: int | None = None,
        tactile: str = "observed",
        force_control: bool = True,
    ):
        super().__init__(checkpoint, inference_steps, tactile)
        self.force_control = bool(force_control)
        self._offset = np.zeros(3)

    def on_reset(self, spec, seed: int) -> None:
        super().on_reset(spec, seed)
        self._offset = np.zeros(3)

    def correct(self, obs: dict[str, np.ndarray], slow_action: np.ndarray) -> np.ndarray:
        """The change of the admittance offset this step, in action units (see configuration)."""
        residual = np.zeros(7)
        if not self.force_control:
            return residual
        a = self.admittance
        predicted = self.planned_force[self._since_plan]
        measured = np.asarray(obs["wrench"][:3], np.float64)
        offset_tcp = np.clip(-(predicted - measured) / a.stiffness_n_per_m, -a.limit_m, a.limit_m)
        offset = self.tcp_rotation(obs) @ offset_tcp
        residual[:3] = (offset - self._offset) / self.step_m
        self._offset = offset
        return residual


AGENT = KineDexAgent
