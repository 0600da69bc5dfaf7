"""Scripted expert of VT-Cut-v0: align the blade with the mark, saw down under force control.

The expert plans with the privileged vector (blade edge, marked plane, cut-front and board heights)
and regulates the cut with the tactile fields only:

* **Load.** The cutting load pushes the knife up through the grip, so it shows as shear along the
  fingers. The summed mean shear of both pads along the pad x axis, minus its value while the knife
  hung free at the start (its weight), times the gel's shear stiffness over the contact
  (``G * A / (T - h)`` from the sensor spec, with a 1.29 calibration for the finite pad), is the
  estimated load ``F`` in newtons (within about 15 % of the contact solver's value).
* **Force control.** Integral force control along the vertical: the command descends by
  ``v_ff + g (F_ref - F)`` per second (``v_ff`` the current cut speed), clipped. ``F_ref`` starts
  low and is raised while the cut stalls, lowered when it runs fast or when the pads' shear nears
  the sensor's limit: the expert finds the force the material needs instead of knowing it.
* **Grip-load coupling.** The grip force follows the load (``4 N + 0.7 F`` per finger, up to the
  gripper's squeeze limit), as a human grip does, so the pads' normal force rises with the cutting
  load and falls after it.
* **Sawing.** A seeded sinusoidal stroke along the blade (6-9 mm amplitude, 0.5-0.8 s period).
* **Blade level.** The grip yields a little to torque about the pad normal; the expert turns the
  hand slowly (at most 1.5 mrad per step) to keep the edge horizontal.
* **Completion.** Once the blade meets the board with 95 % of the depth cut, the load has moved
  from the vegetable to the board: the expert stops pushing and lifts the blade. A load collapse
  far above the board is lost contact (the P protocol moved the board down): it re-approaches the
  front and touches again. A load spike (board moved up) is relieved by the force loop, which
  raises the command while ``F > F_ref``.

Gentle motions throughout: the arm turns and accelerates the hand in a jerk at each control step,
and the knife's inertia then loads the gel (sudden turns about the pad normal twist the knife in
the grip).
"""

from __future__ import annotations

import math

import numpy as np
from vtbench.tasks.cut.task import PRIVILEGED

from vtbench.agents.scripted import AccelLimited, ScriptedExpert, axial_shear, peak_shear
from vtbench.sensors.specs import get_sensor
from vtbench.sim.gripper import GripperConfig

SHEAR_CALIBRATION = 1.29  # finite-pad correction of the uniform-shear stiffness G A / (T - h)
START_GRIP_N = 4.0  # the env's start squeeze
BASE_GRIP_N = 4.0
GRIP_PER_LOAD = 0.7
MAX_GRIP_N = 11.0
F_REF_START = 1.5
F_REF_MAX = 14.0
TOUCH_N = 0.8
LOST_N = 0.3
YAW_RATE = 0.005  # rad per control step
YAW_ACCEL = 0.0005  # rad per control step, per step
CLEARANCE_M = 0.025  # align this high above the vegetable: out of reach of a 2 cm jump


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


class CutExpert(ScriptedExpert):
    """Align, descend, touch, saw under force control, finish; recovers lost contact."""

    def reset(self, spec, seed):
        super().reset(spec, seed)
        sensor = get_sensor(spec.env_kwargs.get("sensor", "xense"))
        g_mod = sensor.youngs_modulus_pa / (2.0 * (1.0 + sensor.poisson))
        area = sensor.size_m[0] * sensor.size_m[1]
        self.k_shear = (
            SHEAR_CALIBRATION * g_mod * area / (sensor.thickness_m - sensor.marker_depth_m)
        )
        self.k_shear /= 1000.0  # N per mm of mean shear
        self.shear_limit_mm = sensor.shear_limit_mm
        grip = GripperConfig()
        self.n_per_width = grip.finger_kp * grip.max_opening_m / 2
        self.dt = 1.0 / spec.control_hz
        self.amp = self.rng.uniform(0.006, 0.009)
        self.period = self.rng.uniform(0.5, 0.8)
        self.phase0 = self.rng.uniform(0, 2 * math.pi)
        self.gain = 0.003  # m / (N s)
        self.tare = None
        self.width0 = None
        self.width = None
        self.f_ref = F_REF_START
        self.t_cut = 0.0
        self.stall_s = 0.0
        self.low_steps = 0
        self.last_front = None
        self.cut_speed = 0.0
        self.load_peak = 0.0
        self.motion = AccelLimited(0.0002, per_axis=True)
        self.yaw_turn = AccelLimited(YAW_ACCEL, size=1, per_axis=True)

    # -- sensing ---------------------------------------------------------------------------------
    def _load(self, obs) -> float:
        return self.k_shear * (self.tare - axial_shear(obs))

    # -- acting ----------------------------------------------------------------------------------
    def _approach(self, current, target, vmax: float) -> np.ndarray:
        """A step toward ``target`` under a speed limit that lets the hand stop there smoothly,
        its change per step bounded (the knife's inertia loads the gel when the hand jerks)."""
        dist = float(np.linalg.norm(np.asarray(target) - np.asarray(current)))
        step = min(vmax, math.sqrt(2.0 * self.motion.accel * dist))
        return self.motion.follow(self.toward(current, target, step))

    def _grip(self, load: float) -> float:
        want = float(np.clip(BASE_GRIP_N + GRIP_PER_LOAD * max(load, 0.0), BASE_GRIP_N, MAX_GRIP_N))
        target = self.width_cmd0 - (want - START_GRIP_N) / self.n_per_width
        target = max(target, 0.0)
        # Tighten quickly, loosen slowly.
        step = 0.02 if target < self.width else 0.005
        self.width += float(np.clip(target - self.width, -step, step))
        return self.width

    def act(self, obs):
        p = PRIVILEGED.read(obs["privileged"].astype(float))
        edge, edge_dir, blade_n = p["edge_pos"], p["edge_dir"], p["blade_normal"]
        cut_top, cut_n = p["cut_top"], _unit(p["cut_normal"])
        front_z, board_z, fraction = p["front_z"], p["board_z"], p["cut_fraction"]
        if self.tare is None:
            self.tare = axial_shear(obs)
            self.width0 = float(obs["proprio"][9])
            # Fingers rest where BASE_GRIP_N balances the start command: keep that command.
            self.width_cmd0 = self.width0 - START_GRIP_N / self.n_per_width
            self.width = self.width_cmd0
        load = self._load(obs)
        width = self._grip(load)

        # Yaw: turn the blade normal onto the marked plane's normal (either sign).
        bn = _unit(np.array([blade_n[0], blade_n[1], 0.0]))
        cn = _unit(np.array([cut_n[0], cut_n[1], 0.0]))
        if np.dot(bn, cn) < 0:
            cn = -cn
        yaw_err = math.atan2(bn[0] * cn[1] - bn[1] * cn[0], float(np.dot(bn, cn)))
        # Turn smoothly: the yaw rate ramps (a jerk of the hand twists the knife in the grip).
        want = float(np.clip(0.3 * yaw_err, -YAW_RATE, YAW_RATE))
        rot = np.array([0.0, 0.0, float(self.yaw_turn.follow([want])[0])])
        # Level the blade: the grip yields a little to torque about the pad normal, and a tilted
        # edge bears on the high end of the cut, which tilts it further. Rotate the hand about the
        # blade normal to keep the edge horizontal.
        tilt = math.asin(float(np.clip(edge_dir[2], -1.0, 1.0)))
        lever = float(np.cross(blade_n, edge_dir)[2])
        if abs(lever) > 0.3:
            # Slowly: the arm turns the hand in a jerk at each control step, and a fast turn about
            # the pad normal makes the knife slip round in the grip.
            alpha = float(np.clip(-0.2 * tilt / lever, -0.0015, 0.0015))
            rot = rot + alpha * _unit(blade_n)

        # Lateral error across the marked plane, and the blade's offset along its edge.
        along = _unit(np.array([edge_dir[0], edge_dir[1], 0.0]))
        offset = cut_top - edge
        # Gentle corrections: the blade edge is far below the grip and sways a little in it, so
        # chasing its measured position with a high gain would excite that sway.
        lateral = float(np.clip(0.2 * np.dot(offset, cn), -0.0003, 0.0003)) * cn
        along_err = float(np.dot(offset, along))

        if self.phase == "start":
            self.set_phase("align")
        if self.phase == "align":
            target = np.array([cut_top[0], cut_top[1], cut_top[2] + CLEARANCE_M])
            delta = self._approach(edge, target, 0.0025)
            if np.linalg.norm(target - edge) < 0.001 and abs(yaw_err) < 0.01:
                self.set_phase("descend")
            return self.action(delta, width, rot)
        if self.phase == "descend":
            target_z = max(front_z, board_z) + 0.003
            target = np.array([cut_top[0], cut_top[1], target_z])
            delta = self._approach(edge, target, 0.002)
            if abs(target_z - edge[2]) < 0.001:
                self.set_phase("touch")
            return self.action(delta, width, rot)
        if self.phase == "touch":
            delta = lateral.copy()
            delta[:2] += float(np.clip(0.1 * along_err, -0.0003, 0.0003)) * along[:2]
            delta[2] = -0.0003
            if load > TOUCH_N or edge[2] < front_z - 0.003:
                self.set_phase("cut")
                self.low_steps = 0
                self.last_front = front_z
            return self.action(delta, width, rot)
        if self.phase == "cut":
            return self._cut(
                obs, edge, along, along_err, lateral, front_z, board_z, fraction, load, width, rot
            )
        # done: stop pushing and lift the blade off the board, keeping the grip.
        delta = np.array([0.0, 0.0, 0.001 if self.phase_steps < 20 else 0.0])
        return self.action(delta, width, rot, noise=False)

    def _cut(
        self, obs, edge, along, along_err, lateral, front_z, board_z, fraction, load, width, rot
    ):
        dt = self.dt
        self.t_cut += dt
        # Cut speed from the front height (privileged), smoothed.
        moved = max(self.last_front - front_z, 0.0)
        self.last_front = front_z
        self.cut_speed += 0.2 * (moved / dt - self.cut_speed)
        self.stall_s = 0.0 if moved > 0 else self.stall_s + dt
        if self.stall_s > 0.15:
            self.f_ref += 6.0 * dt
        elif self.cut_speed > 0.015:
            self.f_ref -= 3.0 * dt
        peak = max(peak_shear(obs["tactile_left"]), peak_shear(obs["tactile_right"]))
        if peak > 0.6 * self.shear_limit_mm:
            self.f_ref -= 10.0 * dt
        self.f_ref = float(np.clip(self.f_ref, F_REF_START, F_REF_MAX))
        self.load_peak = max(self.load_peak, load)

        # Sawing stroke along the blade about the marked point.
        phase = 2 * math.pi * self.t_cut / self.period + self.phase0
        saw_target = self.amp * math.sin(phase)
        delta = lateral.copy()
        delta[:2] += float(np.clip(0.4 * (along_err + saw_target), -0.002, 0.002)) * along[:2]
        # Vertical force control (integral), with the cut speed as feed-forward.
        dz = -(self.cut_speed + self.gain * (self.f_ref - load)) * dt
        delta[2] = float(np.clip(dz, -0.0005, 0.001))

        near_board = edge[2] - board_z < 0.003
        if load < LOST_N:
            self.low_steps += 1
        else:
            self.low_steps = 0
        if near_board and fraction >= 0.95:
            # Through: the blade met the board (the load moved from the vegetable to the board).
            self.set_phase("done")
        elif not near_board and self.low_steps >= 6 and edge[2] > front_z + 0.002:
            # Contact lost far above the board: re-approach the front.
            self.set_phase("descend")
            self.f_ref = max(F_REF_START, 0.7 * self.f_ref)
        return self.action(delta, width, rot)
