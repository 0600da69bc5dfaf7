"""The scripted expert of VT-Adjust-v0: lift clear of the stand, ease to the turning grip, re-squeeze."""

from __future__ import annotations

import math

import numpy as np
from vtbench.tasks.adjust.task import PRIVILEGED

from vtbench.agents.scripted import ScriptedExpert


class AdjustExpert(ScriptedExpert):
    """Controlled slip as a grip-force law of the observed state.

    Phases:
      * ``lift``: keep the starting squeeze and raise the TCP until the object, swung to vertical,
        would clear the support below it (support height from the privileged vector);
      * ``loosen``: command the per-pad grip at which gravity just turns the object at its
        present tilt, scaled by the rotation rate's error from a target rate (looser while it
        turns too slowly, firmer while too fast);
      * ``hold``: once the rotation (extrapolated over a few steps) reaches the goal, squeeze
        firmly and hold still until the env reports success.

    Why a force law and not an integrator. The finger servo pushes with a force proportional to
    its position error, so a grip force F is the command ``measured width - F / k``: the command
    is a function of what a policy observes (the finger width in proprio, the tilt and the rate
    of the object, which object it is) and not of the expert's own history. Gravity's moment
    about the pads falls with the tilt as cos(tilt), and the torsional friction that resists it
    is proportional to the grip, so the turning grip is ``turn_squeeze * cos(tilt)`` (the task's
    threshold for the horizontal object). An earlier expert opened the command by 0.06-0.1% of
    the width per step while the object did not turn: every label was the last command plus a
    small step, which a policy reading the grip force through touch can only copy (it stalled
    holding the object).

    Seeded noise: the goal angle, the target rate and the rate gain, and the lift margin are
    drawn per episode, and the base class adds translation noise.
    """

    hold_grip = 1.5  # hold at this many times the horizontal object's turning grip
    grip_range = (0.7, 1.5)  # the rate law's scale of the turning grip, clipped
    lift_speed_m = 0.003  # per control step

    def reset(self, spec, seed):
        super().reset(spec, seed)
        rng = self.rng
        self.goal_deg = rng.uniform(66.0, 72.0)
        self.target_rate = math.radians(rng.uniform(25.0, 40.0))
        self.rate_gain = rng.uniform(0.25, 0.4)  # grip scale per rad/s of rate error
        self.lift_margin = rng.uniform(0.012, 0.02)
        self.lift_z = None
        self.cmd = None

    def act(self, obs):
        p = PRIVILEGED.read(obs["privileged"])
        pos = obs["proprio"][:3].astype(float)
        width = float(obs["proprio"][9])  # measured finger width, normalised
        angle, rate = float(p["angle"]), float(p["rate"])
        if self.lift_z is None:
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
            return self.action(move, float(p["start_width"]))
        if self.phase == "settle":  # let the arm come to rest before easing the grip
            if self.phase_steps >= 8:
                self.set_phase("loosen")
            return self.action(move, float(p["start_width"]))
        turn = float(p["turn_squeeze"])
        if self.phase == "loosen":
            lead = angle + rate * 0.1  # where it will be in 0.1 s
            if math.degrees(lead) >= self.goal_deg:
                self.set_phase("hold")
            else:
                tilt = float(p["start_angle"]) + angle
                scale = 1.0 + self.rate_gain * (rate - self.target_rate)
                scale = float(np.clip(scale, *self.grip_range))
                squeeze = scale * turn * max(math.cos(tilt), 0.2)
                return self.action(move, width - squeeze, noise=False)
        return self.action(move, width - self.hold_grip * turn, noise=False)
