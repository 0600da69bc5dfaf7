"""The scripted expert of VT-Adjust-v0: lift clear of the stand, ease until it turns, re-squeeze."""

from __future__ import annotations

import math

import numpy as np
from vtbench.tasks.adjust.task import PRIVILEGED

from vtbench.agents.scripted import ScriptedExpert


class AdjustExpert(ScriptedExpert):
    """Controlled slip: the grip is eased in small steps while the object turns.

    Phases:
      * ``lift``: keep the starting squeeze and raise the TCP until the object, swung to vertical,
        would clear the support below it (support height from the privileged vector);
      * ``loosen``: open the fingers a little each step while the object's rotation rate relative
        to the gripper stays below a band, close them again when it turns too fast, and close
        them as well when the tactile normal load says the grip is about to be lost;
      * ``hold``: once the rotation (extrapolated over a few steps) reaches the goal, squeeze and
        hold still until the env reports success.

    Seeded noise: the goal angle, the rate band, the loosening step and the lift margin are
    drawn per episode, and the base class adds translation noise.
    """

    hold_squeeze = 0.03  # re-squeeze past the width at which the object turned: ~0.8 N more
    lift_speed_m = 0.003  # per control step
    min_load_fraction = 0.08  # summed normal displacement below this share of the start's:
    # the grip is nearly lost (the sum is proportional to the pad's normal force, ~8 mm per N on
    # the default sensor, whatever the contact's shape)

    def reset(self, spec, seed):
        super().reset(spec, seed)
        rng = self.rng
        self.goal_deg = rng.uniform(66.0, 72.0)
        self.rate_lo = math.radians(rng.uniform(12.0, 20.0))
        self.rate_hi = math.radians(rng.uniform(45.0, 60.0))
        self.loosen_step = rng.uniform(0.0006, 0.0010)
        self.lift_margin = rng.uniform(0.012, 0.02)
        self.width = None
        self.lift_z = None
        self.cmd = None

    def act(self, obs):
        p = PRIVILEGED.read(obs["privileged"])
        pos = obs["proprio"][:3].astype(float)
        angle, rate = float(p["angle"]), float(p["rate"])
        loads = min(_normal_sum(obs["tactile_left"]), _normal_sum(obs["tactile_right"]))
        if self.width is None:
            self.load0 = max(loads, 1e-6)
            self.width = float(p["start_width"])  # keep the start squeeze while lifting
            # Lowest point of the swung object: free length plus its half width below the TCP.
            need = float(p["stand_below_tcp"] + p["free_length"] + p["half_width"])
            need += self.lift_margin
            self.lift_z = float(pos[2]) + max(0.0, need)
            self.cmd = pos.copy()  # the TCP target the env integrates from our deltas
            self.set_phase("lift")
        goal = np.array([self.cmd[0], self.cmd[1], self.lift_z])
        move = self.toward(self.cmd, goal, self.lift_speed_m)
        self.cmd = self.cmd + move
        if self.phase == "lift":
            if np.linalg.norm(goal - pos) < 0.002:
                self.set_phase("settle")
            return self.action(move, self.width)
        if self.phase == "settle":  # let the arm come to rest before easing the grip
            if self.phase_steps >= 8:
                self.set_phase("loosen")
            return self.action(move, self.width)
        if self.phase == "loosen":
            lead = angle + rate * 0.1  # where it will be in 0.1 s
            if math.degrees(lead) >= self.goal_deg:
                self.width -= self.hold_squeeze
                self.set_phase("hold")
                return self.action(move, self.width, noise=False)
            if loads < self.min_load_fraction * self.load0:
                self.width -= 2 * self.loosen_step  # about to lose it: firmer
            elif rate > self.rate_hi:
                self.width -= 3 * self.loosen_step
            elif rate < self.rate_lo:
                self.width += self.loosen_step
            return self.action(move, self.width, noise=False)
        return self.action(move, self.width, noise=False)


def _normal_sum(field_mm: np.ndarray) -> float:
    """Sum of the normal (z) marker displacement over the pad (mm), proportional to the grip force.

    No noise floor: the tracking noise has zero mean, so it averages out of the sum, while a
    floor would drop the many small displacements of a light, spread-out contact.
    """
    return float(field_mm[..., 2].sum())
