"""forcemimic: ForceMimic (HybridIL), the paper's point-cloud baseline with hybrid
force-position control.

The policy is the learning core's :class:`vtbench.learning.force.ActionForcePolicy` reading the
wrist depth camera's point cloud and the TCP pose; :mod:`.configuration` holds its sizes, the
hybrid controller and why its force threshold is set per family. Every 40 control steps the
agent builds the cloud of the newest depth frame exactly as the training windows were built
(:func:`vtbench.sim.pointcloud.episode_cloud` with the episode's calibration and seed), plans 20
actions and forces, executes the first 10 (interpolated to 60 Hz), and decides once per chunk
between position control and hybrid control. ``hybrid=False`` runs the plans in position
control only (the ablation of the switch).
"""

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from vtbench.baselines.forcemimic.configuration import (
    EXECUTED_ACTIONS,
    HYBRID,
    INFERENCE_STEPS,
    POLICY,
    TRAIN,
    HybridConfig,
)

from vtbench.learning.agent import TrainingRun
from vtbench.learning.force import ActionForceAgent
from vtbench.sim.pointcloud import episode_cloud


def force_threshold(train_set, config: HybridConfig, force_key: str, columns) -> float:
    """Half (``threshold_fraction``) the 90th percentile of the demonstrations' wrist-force
    magnitude over the steps in contact (see the configuration's docstring)."""
    forces = np.concatenate(
        [ep.streams[force_key].data[:, list(columns)] for ep in train_set.episodes]
    )
    magnitude = np.linalg.norm(forces.astype(np.float64), axis=1)
    contact = magnitude[magnitude > config.contact_force_n]
    if contact.size == 0:
        raise ValueError(
            f"no demonstration step has a wrist force above {config.contact_force_n} N; "
            f"ForceMimic's threshold is set from the contact forces"
        )
    return float(config.threshold_fraction * np.percentile(contact, 90))


class ForceMimicAgent(ActionForceAgent):
    """ForceMimic (checkpoints: baselines/forcemimic/checkpoints/<family>.pt)."""

    name = "forcemimic"
    policy_config = POLICY
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    hybrid_config: ClassVar[HybridConfig] = HYBRID

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        inference_steps: int | None = None,
        tactile: str = "observed",
        hybrid: bool = True,
    ):
        super().__init__(checkpoint, inference_steps, tactile)
        self.replan_every = int(EXECUTED_ACTIONS * round(self.control_hz / self.chunk_hz))
        self.hybrid = bool(hybrid)
        self.direction: np.ndarray | None = None  # the hybrid axis of this chunk (TCP frame)

    def window_clouds(self, window: dict[str, np.ndarray]) -> np.ndarray:
        """The clouds (frames, points, 3) of the window's depth frames, built as the training
        windows were: the frame's episode step and the episode seed fix the sampling."""
        frames = np.maximum(self.history.steps("visual"), 0)  # before the start: step 0 repeated
        cloud = self.active.config.policy.cloud
        return np.stack(
            [
                episode_cloud(
                    window["depth_wrist"][k],
                    window["proprio"][k],
                    self.spec.wrist_camera,
                    self.seed,
                    int(step),
                    cloud,
                )
                for k, step in enumerate(frames)
            ]
        )

    def window_inputs(self, window: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        key = self.active.config.observation.point_cloud_key
        return {**window, key: self.window_clouds(window)}

    def schedule(self, plan: np.ndarray) -> np.ndarray:
        """Decides the chunk's mode from its predicted forces (configuration's docstring)."""
        forces = plan[:, 7:]
        threshold = float(self.active.checkpoint.extra["force_threshold_n"])
        strong = np.linalg.norm(forces, axis=1) > threshold
        self.direction = None
        if self.hybrid and strong.mean() > self.hybrid_config.share:
            mean = forces[strong].mean(0)
            self.direction = mean / max(np.linalg.norm(mean), 1e-9)
        return super().schedule(plan)

    def correct(self, obs: dict[str, np.ndarray], slow_action: np.ndarray) -> np.ndarray:
        """Hybrid mode: the planned motion along the force axis replaced by force tracking."""
        residual = np.zeros(7)
        if self.direction is None:
            return residual
        h = self.hybrid_config
        d = self.direction
        measured = np.asarray(obs["wrench"][:3], np.float64)
        error = float(self.planned_force[self._since_plan] @ d - measured @ d)
        speed = np.clip(-error / h.damping_n_s_per_m, -h.max_speed_m_s, h.max_speed_m_s)
        axis = self.tcp_rotation(obs) @ d
        planned = np.asarray(slow_action[:3], np.float64) * self.step_m
        move = -(planned @ axis) * axis + speed / self.control_hz * axis
        residual[:3] = move / self.step_m
        return residual

    # -- training --------------------------------------------------------------------------------
    @classmethod
    def prepare_training(cls, family, data, steps=None, seed=None, overrides=None) -> TrainingRun:
        run = super().prepare_training(family, data, steps, seed, overrides)
        cfg = run.policy
        threshold = force_threshold(
            run.train_set, cls.hybrid_config, cfg.force_key, cfg.force_columns
        )
        extra: dict[str, Any] = {**run.extra, "force_threshold_n": threshold}
        return dataclasses.replace(run, extra=extra)


AGENT = ForceMimicAgent
