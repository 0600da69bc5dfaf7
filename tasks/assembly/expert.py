"""Scripted expert of VT-Assembly-v0: align, touch, force-regulated spiral search, compliant insertion.

The expert reads only the observation. The privileged vector gives the plug tip and the object
axes (what a tracked object pose gives) and the port estimate, which is off by up to a few mm, far
more than the socket clearance. Contact is handled with the tactile fields alone:

* axial load (the port pushing the plug up into the grasp): the mean marker shear along the
  finger on both pads, less the free-hold baseline, scaled by a per-sensor calibration;
* lateral load across the pads: the anti-symmetric part of the shear across the pads;
* lateral load along the pad normal: the difference of the two pads' normal loads.

Search: with the plug on the port face at a regulated axial load, the tip follows an Archimedean
spiral (pitch below twice the clearance) around the estimate. When it passes over the socket the
axial load is suddenly relieved and the tip sinks: the expert stops and inserts, pushing at a
regulated load while yielding laterally to the wall forces it feels. A jam (load without depth
gain) backs off and searches again around the found point. If the port estimate jumps (the port
was displaced) or the load or the gel strain (peak marker displacement over the sensor's damage
limits) spikes, the expert retreats, re-baselines and starts over.
"""

from __future__ import annotations

import numpy as np
from vtbench.tasks.assembly.task import PRIVILEGED, grip_command

from vtbench.agents.scripted import ScriptedExpert, normal_load, peak_shear, shear_mean
from vtbench.sensors.specs import get_sensor

# Tactile calibration per sensor, fitted against the measured port force while scripted moves
# pressed a held plug on the port face and into a socket wall: mm of mean shear along the finger
# per N of axial load, mm of mean shear across the pad per N of lateral load, and summed
# normal-displacement difference (mm) per N of load along the pad normal.
CALIBRATION = {
    "xense": (0.032, 0.032, 10.0),
    "gelsight_mini": (0.036, 0.036, 1.7),
    "tac3d": (0.026, 0.026, 4.5),
}

HOVER = 0.006  # tip height above the face before the final descent (m)
TOUCH_SPEED = 0.04e-3  # m per control step while feeling for the face
F_TOUCH = 0.45  # N: axial load meaning "on the face"
F_SEARCH = 1.0  # N held while searching
F_INSERT = 1.6  # N pushed while inserting
F_SPIKE = 2.2  # N: retreat reflex (the jam limit is 2.5 N)
SPIRAL_PITCH = 0.4e-3  # m between spiral turns (< 2 x clearance)
SPIRAL_SPEED = 0.08e-3  # m per control step along the spiral
RETREAT_STEP = 0.0016  # m per control step backing away from the face
ESCAPE_STEP = 0.0095  # m per control step while the port rises into the plug (the arm's limit)


class AssemblyExpert(ScriptedExpert):
    """Phases: align -> descend -> touch -> search -> insert (-> backoff / retreat)."""

    def reset(self, spec, seed):
        super().reset(spec, seed)
        sensor = spec.env_kwargs.get("sensor", "xense")
        self.cal = CALIBRATION.get(sensor, CALIBRATION["xense"])
        gel = get_sensor(sensor)
        self.limits = (gel.normal_limit_mm, gel.shear_limit_mm)
        self.base = None
        self.face_z = None
        self.theta = 0.0
        self.centre = None
        self.found = None
        self.best_depth = 0.0
        self.stall = 0
        self.retries = 0
        self.offset = None
        self.probe = 0
        self.relief = 0

    # -- tactile read-out ------------------------------------------------------------------------
    @staticmethod
    def _raw(obs) -> np.ndarray:
        """Summed shear along the fingers, shear difference across them, normal-load difference."""
        left, right = obs["tactile_left"], obs["tactile_right"]
        ml, mr = shear_mean(left), shear_mean(right)
        return np.array([ml[0] + mr[0], ml[1] - mr[1], normal_load(left) - normal_load(right)])

    def _loads(self, obs):
        """(axial, lateral across the pads, lateral along the pad normal) in N, hand frame."""
        raw = self._raw(obs)
        if self.base is None:
            self.base = raw.copy()
        d = raw - self.base
        ca, cl, cn = self.cal
        return -0.5 * d[0] / ca, -0.5 * d[1] / cl, d[2] / cn

    def _strain(self, obs) -> float:
        """Peak marker displacement over the sensor's damage limits (the gel's own safety margin)."""
        peak = 0.0
        for f in (obs["tactile_left"], obs["tactile_right"]):
            peak = max(
                peak, float(f[..., 2].max()) / self.limits[0], peak_shear(f) / self.limits[1]
            )
        return peak

    def _rebase(self, obs):
        raw = self._raw(obs)
        self.base = raw if self.base is None else 0.8 * self.base + 0.2 * raw

    # -- helpers ---------------------------------------------------------------------------------
    def _move(self, tip, goal, max_step, gain=0.35):
        return self.toward(np.zeros(3), gain * (np.asarray(goal) - tip), max_step)

    def _rot(self, priv):
        """Yaw toward the socket (the plugs are symmetric under a half turn) and tilt upright."""
        ox, oz = priv["object_x"], priv["object_z"]
        yaw_obj = np.arctan2(ox[1], ox[0])
        cos_sin = priv["estimate_yaw_cos_sin"]
        yaw_port = np.arctan2(cos_sin[1], cos_sin[0])
        err = (yaw_port - yaw_obj + np.pi / 2) % np.pi - np.pi / 2
        rot = np.array([0.0, 0.0, np.clip(0.3 * err, -0.004, 0.004)])
        tilt = np.array([oz[1], -oz[0]])  # oz x (0, 0, 1): the axis that rights the object
        rot[:2] += np.clip(0.2 * tilt, -0.002, 0.002)
        return rot, abs(err)

    def _fine(self, delta, width, rot=(0.0, 0.0, 0.0)):
        """An action with small seeded jitter (fine phases): 5 um per step."""
        delta = np.asarray(delta, float) + self.rng.normal(0.0, 5e-6, 3)
        return self.action(delta, width, rot, noise=False)

    # -- policy ----------------------------------------------------------------------------------
    def act(self, obs):
        priv = PRIVILEGED.read(obs["privileged"])
        tip, est = priv["tip"].astype(float), priv["port_estimate"].astype(float)
        err_bound = float(priv["estimate_error"])
        if self.phase == "start":
            self.width = grip_command(
                float(priv["grip_thickness"])
            )  # keep squeezing as at the start
            self._loads(obs)
            self.face_z = est[2]
            self.set_phase("align")
        w = self.width
        axial, lat_x, lat_y = self._loads(obs)
        height = tip[2] - est[2]
        tcp = obs["proprio"][:3].astype(float)
        if height > 0.001 or self.offset is None:
            self.offset = tcp - tip  # the hold, measured while nothing touches the plug
        # Fine motions servo the hand (smooth) to where the free-hold offset puts the tip.
        tip_h = tcp - self.offset
        # The port moved (P protocol) or the load spiked: back off, start over.
        strain = self._strain(obs)
        # Inside the socket a strained gel is eased (below), elsewhere it is a reason to back off.
        spike = axial > F_SPIKE or (strain > 0.8 and self.phase != "insert")
        # How far the port face rose since the last step: a port driven into the plug loads the
        # gel past its damage limit within a step or two unless the hand outruns it.
        rise = est[2] - self.face_z
        if abs(rise) > 0.0002 or (spike and self.phase != "retreat"):
            self.face_z = est[2]
            self.set_phase("retreat")
        if self.phase == "retreat":
            goal = np.array([tip[0], tip[1], est[2] + HOVER + 0.004])
            if height < 0:
                goal[:2] = tip[:2]
            if height > HOVER:
                self._rebase(obs)
                self.centre = None
                self.set_phase("align")
            # Outrun a rising port, but come back down at the usual pace: the arm overshoots.
            escape = rise > 0.0002 and goal[2] > tip[2]
            max_step = ESCAPE_STEP if escape else RETREAT_STEP
            return self.action(self._move(tip, goal, max_step, gain=0.6), w)

        rot, yaw_err = self._rot(priv)
        if self.phase == "align":
            goal = np.array([est[0], est[1], est[2] + HOVER])
            if height > 0.003:
                self._rebase(obs)
            if np.linalg.norm(goal - tip) < 3e-4 and yaw_err < 0.003:
                self.set_phase("descend")
            return self.action(self._move(tip, goal, 0.0015), w, rot)
        if self.phase == "descend":
            goal = np.array([est[0], est[1], est[2] + 0.0012])
            if np.linalg.norm(goal - tip) < 1.5e-4:
                self.set_phase("touch")
            return self._fine(self._move(tip, goal, 0.0005), w, rot)
        if self.phase == "touch":
            xy = self._move(tip_h, est, 0.0002)[:2]
            if axial > F_TOUCH:
                self.centre = est[:2].copy() if self.centre is None else self.centre
                self.theta = 0.0
                self.set_phase("search")
            elif height < -0.0006:
                self._start_insert(tip)
            return self._fine([xy[0], xy[1], -TOUCH_SPEED], w, rot)
        if self.phase == "search":
            if height < -0.0004 or (self.probe > 0 and height < -0.00015):
                self._start_insert(tip)
                return self._fine([0.0, 0.0, -0.00005], w, rot)
            b = SPIRAL_PITCH / (2 * np.pi)
            r = b * self.theta
            snag = np.hypot(lat_x, lat_y) > 0.5 or strain > 0.7
            self.relief = self.relief + 1 if axial < 0.4 * F_SEARCH else 0
            if self.probe == 0 and self.relief >= 3:
                self.probe = 12  # the load stays relieved: hold still and feel whether it sinks
            if self.probe > 0:
                self.probe -= 1
                if self.probe == 0 or axial > 0.9 * F_SEARCH:
                    self.probe = -20  # it did not sink: move on, ignore relief for a while
                dz = np.clip(3e-5 * (axial - F_SEARCH), -4e-5, 1e-4)
                return self._fine([0.0, 0.0, dz], w, rot)
            self.probe = min(0, self.probe + 1)
            if not snag:
                self.theta += SPIRAL_SPEED / np.sqrt(r * r + b * b)
            r = b * self.theta
            if r > err_bound + 0.6e-3:
                self.theta = 0.0
                self.retries += 1
            goal = self.centre + r * np.array([np.cos(self.theta), np.sin(self.theta)])
            xy = self._move(tip_h, [*goal, tip[2]], 0.00015, gain=0.3)[:2]
            dz = np.clip(3e-5 * (axial - F_SEARCH), -4e-5, 1e-4)
            if snag:  # the tip caught an edge: ease off until it slides again
                dz = 5e-5
            return self._fine([xy[0], xy[1], dz], w, rot)
        if self.phase == "insert":
            depth = -height
            # Yield to the wall: the load the plug feels, rotated from the hand to the world frame.
            mat_x = obs["proprio"][3:6]
            mat_y = obs["proprio"][6:9]
            f_world = lat_x * mat_x[:2] + lat_y * mat_y[:2]
            self.goal_xy = self.goal_xy + 1.5e-5 * f_world
            xy = self._move(tip_h, [*self.goal_xy, tip[2]], 0.0002, gain=0.3)[:2]
            dz = np.clip(4e-5 * (axial - F_INSERT), -1.2e-4, 2e-4)
            if axial < 0.4 * F_INSERT:
                dz = -1.5e-4  # sliding freely in the socket
            if strain > 0.75:
                dz = 1e-4  # wedged against a wall: ease off and let the lateral yield work
            if depth > self.best_depth + 1e-4:
                self.best_depth = depth
                self.stall = 0
            else:
                self.stall += 1
            if self.stall > 45 and axial > 0.8 * F_INSERT:
                self.centre = self.goal_xy.copy()
                self.set_phase("backoff")
            return self._fine([xy[0], xy[1], dz], w, rot)
        if self.phase == "backoff":
            goal = np.array([tip[0], tip[1], est[2] + 0.0012])
            if tip[2] > est[2] + 0.001:
                self.theta = 0.0
                self.set_phase("touch")
            return self._fine(self._move(tip, goal, 0.0003, gain=0.6), w, rot)
        return self.action(np.zeros(3), w)

    def _start_insert(self, tip):
        self.goal_xy = tip[:2].copy()  # where the tip sank in
        self.best_depth = 0.0
        self.stall = 0
        self.set_phase("insert")
