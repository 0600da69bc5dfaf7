"""The scripted peeling expert: plans on the privileged ridge, regulates force from the tactile shear.

Force sensing. The pads carry the peeler by friction, so the blade's vertical load reaches them as
shear along the fingers (pad x). The expert calibrates that shear against the peeler's own weight:
holding still for the first 14 control steps, the summed mean shear of both pads, ``s_free``,
carries the weight ``m g``; in contact the blade load relieves it,
``F = m g (s_free - s) / s_free``. The estimate needs no sensor-specific constant (it works for
every sensor spec) and saturates when the handle slips in the grip, at about 9 N.

Stroke. Blade target = ridge point at the stroke parameter ``s`` plus a height correction ``dz``
from a force loop (integral plus proportional, one step of lag compensation) on top of the ridge
feedforward; a sudden vertical motion of the vegetable is fed forward too. ``s`` advances only
while the force is inside the skin band (with margins). Above the band the expert backs off at
once and stops the hand where the blade is, so a vegetable driven up into the blade is not
gouged; when contact is lost (the vegetable dropped away) it touches down again from where the
blade is. After the strip it lifts and, if rows were skipped, goes back to the first unpeeled
part and strokes again.
"""

from __future__ import annotations

import numpy as np
from vtbench.tasks.peel.task import (
    BLADE_RADIUS,
    PEELER_MASS_KG,
    PRIVILEGED,
    RIDGE_SAMPLES,
    SQUEEZE_WIDTH,
)

from vtbench.agents.scripted import ScriptedExpert, axial_shear

GRAVITY = 9.81
# Hand travel per control step (0.12 m/s; 1.5x that upward): faster vertical motion of the xArm
# hand makes the friction-held peeler slide out sideways.
MAX_STEP_M = 0.002
LEAD_IN_M = 0.006
LEAD_OUT_M = 0.004
CLEAR_M = 0.015


class PeelExpert(ScriptedExpert):
    """Approach above the strip start, touch down, stroke along the ridge in the force band, lift."""

    ki = 4.0e-4  # m per N per step: integral gain of the force loop (about 0.4 kN/m in contact)
    kp = 6.5e-4  # m per N: proportional gain (velocity form)

    def reset(self, spec, seed):
        super().reset(spec, seed)
        self.cmd = None
        self.s_free = None
        self.s = 0.0
        self.dz = 0.0
        self.prev_force = 0.0
        self.prev_error = 0.0
        self.prev_ridge_z = None
        self.passes = 0
        self.speed = float(self.rng.uniform(0.00045, 0.00055))  # m per step along the strip
        # Force target inside the band (the shear estimate reads 10-20 % high while stroking).
        self.target_frac = float(self.rng.uniform(0.45, 0.55))

    # -- observation helpers ---------------------------------------------------------------------
    def _force(self, obs) -> float:
        if self.s_free is None or abs(self.s_free) < 1e-6:
            return 0.0
        return PEELER_MASS_KG * GRAVITY * (self.s_free - axial_shear(obs)) / self.s_free

    @staticmethod
    def _ridge_at(ridge, t: float) -> np.ndarray:
        """Ridge point at strip fraction t (linear between samples, extrapolated outside [0, 1])."""
        x = t * (RIDGE_SAMPLES - 1)
        k = int(np.clip(np.floor(x), 0, RIDGE_SAMPLES - 2))
        f = x - k
        return ridge[k] + f * (ridge[k + 1] - ridge[k])

    # -- acting ----------------------------------------------------------------------------------
    def _move(self, desired_tcp, noise=True):
        """Steps the commanded TCP toward ``desired_tcp`` by at most MAX_STEP_M (the hand's yaw is
        never turned: turning the hand about the finger axis rolls the handle between the pads)."""
        delta = np.zeros(3)
        delta[:2] = self.toward(self.cmd[:2], desired_tcp[:2], MAX_STEP_M)
        # Upward the hand may move 1.5 times as fast: backing off a vegetable that jumps up.
        delta[2] = np.clip(desired_tcp[2] - self.cmd[2], -MAX_STEP_M, 1.5 * MAX_STEP_M)
        self.cmd = self.cmd + delta
        return self.action(delta, SQUEEZE_WIDTH, noise=noise)

    def act(self, obs):
        priv = PRIVILEGED.read(obs["privileged"].astype(float))
        tcp = obs["proprio"][:3].astype(float)
        if self.cmd is None:
            self.cmd = tcp.copy()
        ridge = priv["ridge"]
        lo, hi = (float(f) for f in priv["band"])
        blade = priv["blade"]
        offset = tcp - blade  # TCP relative to the blade centre
        length = float(np.linalg.norm(ridge[-1] - ridge[0]))
        force = self._force(obs)
        # Vertical velocity of the vegetable (m per step): a sudden displacement is followed with
        # one step of prediction, so the blade keeps pace instead of trailing a step behind.
        ridge_z = float(ridge[:, 2].mean())
        lift = 0.0 if self.prev_ridge_z is None else ridge_z - self.prev_ridge_z
        self.prev_ridge_z = ridge_z
        lead = np.array([0.0, 0.0, lift if abs(lift) > 0.0005 else 0.0])

        if self.phase == "start":
            if self.phase_steps == 0:
                self.shear_hist = []
            self.shear_hist.append(axial_shear(obs))
            if len(self.shear_hist) >= 14:
                self.s_free = float(np.mean(self.shear_hist[-6:]))
                self.s = -LEAD_IN_M / length
                self.set_phase("approach")
            return self._move(self.cmd, noise=False)

        # Blade-centre targets: ridge point raised by the blade radius.
        point = self._ridge_at(ridge, self.s) + np.array([0.0, 0.0, BLADE_RADIUS])
        if self.phase == "approach":
            goal = point + np.array([0.0, 0.0, CLEAR_M])
            if np.linalg.norm(goal + offset - self.cmd) < 0.001:
                self.dz = CLEAR_M
                self.set_phase("descend")
            return self._move(goal + offset)

        if self.phase == "descend":
            # Measured blade height over the ridge: fast down to 5 mm, then slowly until touch.
            height = float(blade[2] - point[2])
            self.dz -= 0.0015 if height > 0.005 else (0.0003 if height > 0.002 else 0.0001)
            if force > 0.6 * lo:
                self.prev_force = force
                self.prev_error = 0.0
                self.set_phase("stroke")
            goal = point + np.array([0.0, 0.0, self.dz])
            return self._move(goal + lead + offset)

        if self.phase == "stroke":
            band = hi - lo
            target = lo + self.target_frac * band
            # Lag compensation: the gel and the sensor read-out trail the blade by about a step.
            predicted = force + 1.5 * (force - self.prev_force)
            error = target - predicted
            if predicted > hi - 0.1 * band:
                # Reflex: relieve the blade at once, in proportion to the excess, and stop the
                # hand where the blade is (the arm trails its command by a millimetre or two).
                self.dz += min(0.0006, 0.0002 + 2.0e-4 * (predicted - hi + 0.1 * band))
                here = float((blade - ridge[0]) @ (ridge[-1] - ridge[0])) / length**2
                self.s = min(self.s, here)
            elif force < 0.3 * lo and float(blade[2] - point[2]) > 0.002:
                # Contact lost, the blade is clear of the ridge (the vegetable moved away):
                # touch down again from where the blade is.
                self.dz = float(blade[2] - point[2])
                self.set_phase("descend")
                return self._move(point + np.array([0.0, 0.0, self.dz]) + lead + offset)
            else:
                self.dz -= self.ki * error + self.kp * (error - self.prev_error)
            self.prev_error = error
            self.dz = float(np.clip(self.dz, -0.015, 0.01))
            if lo <= predicted <= hi - 0.15 * band and lo <= force:
                self.s += self.speed / length
            if self.s * length >= length + LEAD_OUT_M:
                self.set_phase("lift")
            self.prev_force = force
            goal = self._ridge_at(ridge, self.s) + np.array([0.0, 0.0, BLADE_RADIUS + self.dz])
            return self._move(goal + lead + offset)

        # lift, then go back to the first unpeeled part if anything was skipped
        goal = point + np.array([0.0, 0.0, CLEAR_M])
        if np.linalg.norm(goal + offset - self.cmd) < 0.001:
            frontier = float(priv["frontier"])
            if frontier < 1.0 and self.passes < 3:
                self.passes += 1
                self.s = frontier - LEAD_IN_M / length
                self.set_phase("approach")
        return self._move(goal + offset)
