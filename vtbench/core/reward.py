"""Staged dense reward terms that every family shares, potential-based so they cannot be farmed.

Every family goes through the stages users of manipulation suites know: bring the working point
(the fingertips, or the held tool's sponge, blade, edge or plug tip) to where the interaction
happens, touch it the right way, hold what has to be held, then make the task's progress. A task
describes where an episode stands in them (:meth:`vtbench.core.task.Task.stages`) as
:class:`Stages`; the env turns them into potentials in [0, 1],

- ``reach``: ``1 - tanh(d / REACH_SCALE_M)`` of the working point's distance ``d`` to its target,
- ``touch``: contact of the kind the task needs (both pads on the object; the tool on the
  workpiece within its force band),
- ``grasp``: holding what must be held (the object between both pads and off the table; the
  tool still in the grasp, without slip),
- ``progress``: the task's own progress (:attr:`Evaluation.progress`),

and adds, every control step, each weighted potential's change since the previous step
(:data:`WEIGHTS`) to ``info["reward_terms"]`` under the stage's name. This is potential-based
shaping (Ng, Harada and Russell, 1999): it leaves the optimal policies of the task's own reward
unchanged, and summed over an episode each term telescopes to ``weight * (potential at the end -
potential at the start)``, bounded by its weight. Holding a state earns nothing; pressing forever,
hovering aligned or re-grasping a dropped tool gives back what reaching them earned. Success (a
bonus from the task) is the only way to earn more than the potentials; the per-step penalties
(overload, slip, gel deformation) are costs. The shaping is undiscounted (gamma = 1), as the
episode return the evaluation records is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SUCCESS_BONUS = 5.0  # the task's bonus in the step that succeeds
FAILURE_PENALTY = 5.0  # the env's cost in the step that fails
DEFORMATION_COST = 0.02  # per control step, times the normalised gel deformation (env's term)
REACH_SCALE_M = 0.05  # distance at which the reach potential has fallen to 1 - tanh(1) = 0.24
WEIGHTS: dict[str, float] = {"reach": 1.0, "touch": 1.0, "grasp": 1.0, "progress": 10.0}
STAGE_TERMS = tuple(WEIGHTS)
# ``reward_mode`` of the envs: "staged" shapes every stage; "progress" keeps only the task's own
# progress term (reach, touch and grasp weighted 0): the reward before the staged terms, kept so a
# learner's curve can be compared with and without them.
REWARD_MODES: dict[str, dict[str, float]] = {
    "staged": WEIGHTS,
    "progress": {**{k: 0.0 for k in WEIGHTS}, "progress": WEIGHTS["progress"]},
}
LIFTED_M = 0.002  # the grasp stage of a picked object: raised this far clear of where it rested


@dataclass(frozen=True)
class Stages:
    """Where an episode stands: ``reach_m`` the working point's distance to its target (m),
    ``touch`` and ``grasp`` in [0, 1] (values outside are clipped)."""

    reach_m: float
    touch: float
    grasp: float

    def potentials(self, progress: float) -> dict[str, float]:
        def unit(v: float) -> float:
            return min(1.0, max(0.0, float(v)))

        return {
            "reach": 1.0 - math.tanh(max(0.0, float(self.reach_m)) / REACH_SCALE_M),
            "touch": unit(self.touch),
            "grasp": unit(self.grasp),
            "progress": unit(progress),
        }


def band_touch(in_contact: bool, force: float, band: tuple[float, float]) -> float:
    """The touch stage of a tool pressed on a workpiece: 1 inside the task's force band, half
    outside it (too light or too hard still beats hovering), 0 off the workpiece."""
    if not in_contact:
        return 0.0
    lo, hi = band
    return 1.0 if lo <= force <= hi else 0.5


class StageShaping:
    """The env's per-episode shaping state: the last potentials, and their weighted changes."""

    def __init__(self, weights: dict[str, float] = WEIGHTS):
        self.weights = dict(weights)
        self._last: dict[str, float] | None = None

    def reset(self, stages: Stages, progress: float) -> None:
        self._last = stages.potentials(progress)

    def step(self, stages: Stages, progress: float) -> dict[str, float]:
        if self._last is None:
            raise RuntimeError("StageShaping.step before reset")
        now = stages.potentials(progress)
        terms = {k: self.weights[k] * (now[k] - self._last[k]) for k in STAGE_TERMS}
        self._last = now
        return terms
