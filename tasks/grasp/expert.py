"""Scripted expert of VT-Grasp-v0: a grip-force command between the slip and crush limits.

Phases: ``approach`` (above the fruit, yaw turned so the fingers close across its short axis,
fingers pre-opened to a little more than its width), ``descend`` (to the grasp height), ``close``
and ``squeeze`` (the grip-force command below until both pads feel the fruit and the force read
from the tactile fields has settled at the target, between the slip limit m g / (2 mu) with a
margin and the crush force), ``lift`` (a slip seen in the privileged fruit height raises the
target) and hold at the top. If both pads lose the fruit before it is lifted, or the fingers close
past it without feeling it, the expert opens and starts over.

Grip-force command. The finger servo pushes with a force proportional to its position error, so
the width command ``measured width - F / (kp x half the full opening)`` closes the fingers with
force F and holds F once they touch: the command is a function of what a policy observes (the
finger width in proprio, which fruit it is) and not of the expert's history. An earlier expert
stepped the width down by a fixed amount per step until touch and then integrated the force
error, so every label was the last command plus a small step.

Grip force from tactile (contact, settling): the summed normal marker displacement above the
noise floor (``normal_load``) is close to linear in the pad's normal force; the expert calibrates
mm per newton once per sensor model by loading the sensor's own elastomer model with a small round
footprint, the way a real sensor is calibrated against a load cell.
"""

from __future__ import annotations

import numpy as np
from vtbench.tasks.grasp.task import PRIVILEGED

from vtbench.agents.scripted import ScriptedExpert, normal_load
from vtbench.sensors.elastomer import ElastomerModel
from vtbench.sensors.specs import get_sensor
from vtbench.sensors.tactile import gel_params
from vtbench.sim.gripper import GripperConfig
from vtbench.sim.held_tool import gripper_width

_CALIBRATION: dict[str, float] = {}  # sensor name -> normal_load (mm) per newton


def load_per_newton(sensor: str) -> float:
    """``normal_load`` of one pad per newton of normal force, from the sensor's elastomer model."""
    if sensor not in _CALIBRATION:
        spec = get_sensor(sensor)
        model = ElastomerModel(gel_params(spec))
        model.reset(None)
        rows, cols = spec.rows, spec.cols
        x = (np.arange(rows) - (rows - 1) / 2) * spec.pitch_m
        y = (np.arange(cols) - (cols - 1) / 2) * spec.pitch_m
        r2 = x[:, None] ** 2 + y[None, :] ** 2
        radius = max(0.002, 1.5 * spec.pitch_m)
        depth = np.maximum(0.0, 2e-4 * (1.0 - r2 / radius**2))
        zero = np.zeros((rows, cols, 2))
        force = 0.5
        for _ in range(30):  # past the viscoelastic lag
            field = model.update(depth, force, np.zeros(2), zero, 1.0 / 60.0, None)
        _CALIBRATION[sensor] = normal_load(field) / force
    return _CALIBRATION[sensor]


def _wrap_half_turn(angle: float) -> float:
    """Angle folded into [-pi/2, pi/2): a parallel-jaw grasp is symmetric under a half turn."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


class GraspExpert(ScriptedExpert):
    """Grip-force command on fragile fruit (see the module docstring)."""

    contact_n = 0.03  # per-pad force read as "touching"
    clearance_m = 0.004  # fingertips this far above the table at the grasp height
    lift_m = 0.066  # TCP rise above the grasp height (the fruit must rise 5 cm)
    crush_fraction = (0.27, 0.36)  # target grip force as a fraction of the crush force (seeded)
    slip_margin = 3.0  # ... and at least this many times the slip limit m g / (2 mu)
    max_fraction = 0.55  # never aim above this fraction of the crush force
    # Per-finger servo force per unit of normalised width error: kp x half the full opening.
    newton_per_width = GripperConfig().finger_kp * GripperConfig().max_opening_m / 2

    def reset(self, spec, seed):
        super().reset(spec, seed)
        sensor = spec.env_kwargs.get("sensor", "xense")
        self.cal = load_per_newton(sensor)
        self.half_len = get_sensor(sensor).size_m[0] / 2
        self.width = 1.0
        self.fraction = float(self.rng.uniform(*self.crush_fraction))
        self.boost = 1.0
        self.attempts = 0

    # -- helpers ---------------------------------------------------------------------------------
    def _move(self, pos, goal, max_step, gain=0.35):
        """Small-gain step toward ``goal`` from the measured TCP (the arm lags its command)."""
        return self.toward(pos, pos + gain * (np.asarray(goal) - pos), max_step)

    def _yaw_error(self, obs) -> float:
        p = PRIVILEGED.read(obs["privileged"])
        axes = p["semi_axes"]
        if abs(axes[0] - axes[1]) < 1e-6:
            return 0.0
        w, x, y, z = (float(v) for v in p["fruit_quat"])
        long_axis = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)])
        hand_x = obs["proprio"][3:5]
        fruit_yaw = np.arctan2(long_axis[1], long_axis[0])
        hand_yaw = np.arctan2(hand_x[1], hand_x[0])
        return _wrap_half_turn(fruit_yaw - hand_yaw)

    def _target_force(self, p) -> float:
        mass, mu, crush = float(p["mass"]), float(p["friction"]), float(p["crush_force"])
        slip = mass * 9.81 / (2.0 * mu)
        target = max(self.fraction * crush, self.slip_margin * slip) * self.boost
        return min(target, self.max_fraction * crush)

    # -- policy ----------------------------------------------------------------------------------
    def act(self, obs):
        pos = obs["proprio"][:3].astype(float)
        p = PRIVILEGED.read(obs["privileged"].astype(float))
        fruit = p["fruit_pos"]
        axes = p["semi_axes"]
        across = float(axes[1])  # half-width across the closing axis once aligned
        expected_w = gripper_width(2.0 * across, GripperConfig())
        grasp_z = max(float(fruit[2]), self.half_len + self.clearance_m)
        loads = np.array([normal_load(obs["tactile_left"]), normal_load(obs["tactile_right"])])
        forces = loads / self.cal
        touching = forces > self.contact_n
        yaw = self._yaw_error(obs)
        rot = np.array([0.0, 0.0, np.clip(0.5 * yaw, -0.04, 0.04)])

        if self.phase == "start":
            self.set_phase("approach")
        if self.phase == "approach":
            self.width = min(1.0, expected_w + 0.25)
            goal = np.array([fruit[0], fruit[1], grasp_z + 0.05])
            if np.linalg.norm(goal - pos) < 0.004 and abs(yaw) < 0.05:
                self.set_phase("descend")
            return self.action(self._move(pos, goal, 0.005), self.width, rot)
        if self.phase == "descend":
            goal = np.array([fruit[0], fruit[1], grasp_z])
            if np.linalg.norm(goal - pos) < 0.0025:
                self.set_phase("close")
            return self.action(self._move(pos, goal, 0.003), self.width, rot)
        # close / squeeze / lift / hold: the grip-force command (module docstring)
        target = self._target_force(p)
        width = float(obs["proprio"][9])
        command = max(0.0, width - target / self.newton_per_width)
        if self.phase == "close":
            if touching.all():
                self.set_phase("squeeze")
                self.settled = 0
            elif width < expected_w - 0.12:  # closed past the fruit without feeling it
                self._restart()
                return self.action(np.zeros(3), self.width, noise=False)
            return self.action(np.zeros(3), command, noise=False)
        if not touching.any() and self.phase in ("squeeze", "lift"):
            self.lost = getattr(self, "lost", 0) + 1
            if self.lost > 6 and fruit[2] < 0.5 * self.lift_m:
                self._restart()
                return self.action(np.zeros(3), self.width, noise=False)
        else:
            self.lost = 0
        error = target - float(forces.mean())
        if self.phase == "squeeze":
            self.settled = self.settled + 1 if abs(error) < 0.15 * target else 0
            if self.settled >= 8:
                self.set_phase("lift")
                self.lift_from = float(pos[2])
                self.rel0 = float(fruit[2] - pos[2])
            return self.action(np.zeros(3), command, noise=False)
        if self.phase == "lift":
            # A slip of the fruit down the pads asks for more grip.
            if self.rel0 - float(fruit[2] - pos[2]) > 0.002 and self.boost < 1.5:
                self.boost *= 1.2
                self.rel0 = float(fruit[2] - pos[2])
            goal = np.array([pos[0], pos[1], self.lift_from + self.lift_m])
            step = self._move(pos, goal, 0.0012, gain=0.5)
            step[:2] = 0.0
            return self.action(step, command)
        return self.action(np.zeros(3), command)

    def _restart(self) -> None:
        self.attempts += 1
        self.width = 1.0
        self.boost = 1.0
        self.set_phase("approach")
