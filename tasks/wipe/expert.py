"""Scripted expert of VT-Wipe-v0: surface-following strokes under tactile force regulation.

What it reads: the privileged vector (object pose, band, profile samples, force band, remaining
ink per third of the band), the proprioception (TCP pose) and both tactile fields. The pressing
force is estimated from the tactile fields alone: the tool face pushes the held sponge back along
the fingers, which drags both gels toward the palm, so the summed mean marker shear along the pad
x axis is proportional to the pressing force (calibrated once: ``shear_to_force``).

Plan, in the object's surface coordinates (u along the stroke, v across it): three overlapping
rows across the band, swept back and forth (boustrophedon) with margins past the band's ends,
then touch-up sweeps of the rows whose third of the band still holds ink. Along every stroke the
TCP pose is rebuilt from the surface point and normal at the current (u, v): the approach axis
stays on the surface normal (yaw follows the azimuth on a vase, pitch follows the profile), and the
commanded depth along the normal is a force loop on the tactile estimate.

Recovery: when the object moves (the P protocol's vertical displacement, seen in the privileged
pose) or the estimated force exceeds 90 % of the band's top, the expert backs off, follows the
object, waits until it is still, presses again at the same stroke position and carries on.
"""

from __future__ import annotations

import mujoco
import numpy as np
from vtbench.tasks.wipe.objects import KIND_PLATE, KIND_VASE
from vtbench.tasks.wipe.task import FACE_OFFSET_M, PRIVILEGED, tcp_frame

from vtbench.agents.scripted import AccelLimited, ScriptedExpert, axial_shear
from vtbench.sensors.specs import get_sensor
from vtbench.sim.held_tool import yaw_mat


def _shear_compliance(spec) -> float:
    """mm of mean marker shear per N of traction spread over the pad: (T - h) / (G A)."""
    g = spec.youngs_modulus_pa / (2.0 * (1.0 + spec.poisson))
    area = spec.rows * spec.cols * spec.pitch_m**2
    return 1e3 * (spec.thickness_m - spec.marker_depth_m) / (g * area)


def _rotvec(r: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(r).reshape(-1))
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.eye(3)
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, rotvec / angle, angle)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


class WipeExpert(ScriptedExpert):
    """Approach, press to the band's force, sweep rows following the surface, recover, touch up."""

    shear_to_force = 18.0  # N per mm of summed mean pad shear along the finger (xense, measured)
    stroke_speed = 0.0006  # m per control step along the surface (36 mm/s) at most
    approach_step = 0.001  # m per control step in free space (60 mm/s)
    accel = 0.00005  # m per control step^2: velocity ramps so the held tool is not jerked loose
    # Every rotation (and so the stroke speed around a curved surface) is limited to this rate.
    # Tuned when the arm still moved in control-step pulses (before the set-point ramp), which
    # shook the friction-held tool loose above ~0.3 rad/s; not retuned since.
    rot_step = 0.0045  # rad per control step at most
    rot_accel = 0.0004  # rad per control step^2
    press_step = 0.00015  # m per control step while seeking contact
    standoff = 0.012  # m between the sponge face and the surface before pressing
    margin = 0.010  # m past the band's ends along a stroke
    force_gain = 1.5e-4  # m of depth per N of force error per step
    normal_step = 0.0012  # m per control step along the surface normal at most
    grip_width = 0.0  # squeeze command (the fingers close on the 24 mm handle)
    target_force: float | None = None  # overrides the band-derived pressing force (tests)
    turn_load = 0.4  # fraction of the target force while turning around between rows
    ramp_steps = 30  # control steps to ramp the force back up after a turnaround

    def reset(self, spec, seed):
        super().reset(spec, seed)
        # The mean shear of a pad under a traction spread over it scales as 1 / (G A / (T - h)):
        # rescale the xense calibration to the sensor in use.
        sensor = get_sensor(spec.env_kwargs.get("sensor", "xense"))
        self.gain = (
            self.shear_to_force
            * _shear_compliance(get_sensor("xense"))
            / (_shear_compliance(sensor))
        )
        self.cmd_pos = None
        self.cmd_mat = None
        self.bias = np.zeros(3)
        self.depth = -self.standoff
        self.baseline = 0.0
        self._base_samples: list[float] = []
        self.rows: list[tuple[float, float, float]] = []
        self.row = 0
        self.u = self.v = 0.0
        self.prev_base = None
        self.still_steps = 0
        self.passes = 0
        self.speed = self.stroke_speed * self.rng.uniform(0.9, 1.1)
        self.force_frac = self.rng.uniform(0.9, 1.1)
        self.resume_phase = "wipe"
        self.force_est = 0.0
        self.motion = AccelLimited(self.accel)
        self.turn = AccelLimited(self.rot_accel)

    # -- geometry from the privileged vector -----------------------------------------------------
    def _surface(self, priv, u: float, v: float):
        kind = int(np.argmax(priv["kind"]))
        radii = priv["profile_radii"]
        if kind == KIND_VASE:
            zs = priv["profile_z0"] + priv["profile_dz"] * np.arange(len(radii))
            r = float(np.interp(v, zs, radii))
            h = 0.004
            dr = float(np.interp(v + h, zs, radii) - np.interp(v - h, zs, radii)) / (2 * h)
            e = np.array([-np.cos(u), -np.sin(u), 0.0])
            p = r * e + np.array([0.0, 0.0, v])
            n = e - dr * np.array([0.0, 0.0, 1.0])
            t = dr * e + np.array([0.0, 0.0, 1.0])
        elif kind == KIND_PLATE:
            p = np.array([v, u, radii[0]])
            n = np.array([0.0, 0.0, 1.0])
            t = np.array([1.0, 0.0, 0.0])
        else:
            p = np.array([-radii[0], u, v])
            n = np.array([-1.0, 0.0, 0.0])
            t = np.array([0.0, 0.0, 1.0])
        rot = yaw_mat(float(priv["object_yaw"]))
        base = priv["object_pos"]
        n = rot @ n
        t = rot @ t
        return base + rot @ p, n / np.linalg.norm(n), t / np.linalg.norm(t), kind

    def _u_scale(self, priv, v: float) -> float:
        """Metres of surface per unit of u at height v (the radius on a vase, 1 on flat objects)."""
        if int(np.argmax(priv["kind"])) != KIND_VASE:
            return 1.0
        radii = priv["profile_radii"]
        zs = priv["profile_z0"] + priv["profile_dz"] * np.arange(len(radii))
        return max(0.01, float(np.interp(v, zs, radii)))

    def _plan(self, priv, which=(0, 1), reverse=False):
        u_lo, u_hi, v_lo, v_hi = (float(x) for x in priv["band"])
        fr = np.array([0.22, 0.78])
        rows = []
        for k in which:
            v = v_lo + fr[k] * (v_hi - v_lo) + self.rng.uniform(-0.001, 0.001)
            m = self.margin / self._u_scale(priv, v)
            rows.append((v, u_lo - m, u_hi + m))
        if reverse:
            rows = rows[::-1]
        # Boustrophedon: alternate directions, starting at the end nearest the current position.
        out = []
        start_low = True if not self.rows else self.u <= 0.5 * (u_lo + u_hi)
        for i, (v, a, b) in enumerate(rows):
            lo_first = start_low if i % 2 == 0 else not start_low
            out.append((v, a, b) if lo_first else (v, b, a))
        self.rows = out
        self.row = 0

    # -- sensing ---------------------------------------------------------------------------------
    def _raw_force(self, obs) -> float:
        return -self.gain * axial_shear(obs)

    # -- control ---------------------------------------------------------------------------------
    def act(self, obs):
        priv = PRIVILEGED.read(obs["privileged"].astype(float))
        pos = obs["proprio"][:3].astype(float)
        cols = obs["proprio"][3:9].astype(float)
        if self.cmd_pos is None:
            x, y = cols[:3], cols[3:6]
            self.cmd_pos = pos.copy()
            self.cmd_mat = np.column_stack([x, y, np.cross(x, y)])
        lo, hi = (float(f) for f in priv["force_band"])
        target = float(np.clip(np.sqrt(lo * hi) * self.force_frac, lo + 0.8, hi - 2.0))
        if self.target_force is not None:
            target = float(self.target_force)
        # Turnarounds (the shift between rows and the start of the next) are wiped lightly: the
        # hand reverses its turn there and a fully loaded sponge would twist the tool in the grasp.
        if self.phase == "shift":
            target *= self.turn_load
        elif self.phase == "wipe" and self.phase_steps < self.ramp_steps and self.row > 0:
            target *= self.turn_load + (1 - self.turn_load) * self.phase_steps / self.ramp_steps
        raw = self._raw_force(obs)
        self.force_est = raw - self.baseline
        base = priv["object_pos"].copy()
        moved = self.prev_base is not None and np.linalg.norm(base - self.prev_base) > 3e-4
        self.still_steps = 0 if moved else self.still_steps + 1
        self.prev_base = base

        if self.phase == "start":
            self._plan(priv)
            v, a, _ = self.rows[0]
            self.u, self.v = a, v
            self.set_phase("approach")
        max_step = 0.002
        if self.phase == "approach":
            self.depth = -self.standoff
            max_step = self.approach_step
            self._base_samples.append(raw)
            self._base_samples = self._base_samples[-10:]
        elif self.phase == "press":
            if self.force_est > 0.4 * target:
                self.set_phase(self.resume_phase)
            else:
                self.depth += self.press_step
        elif self.phase == "recover":
            self.depth = max(self.depth - 0.001, -0.006)
            if self.still_steps >= 8 and self.depth <= -0.006 + 1e-9:
                self.set_phase("press")
        elif self.phase in ("wipe", "shift"):
            if moved or self.force_est > 0.9 * hi:
                self.resume_phase = self.phase
                self.set_phase("recover")
            else:
                err = target - self.force_est
                self.depth += float(np.clip(self.force_gain * err, -0.0004, 0.0004))
                self._advance(priv, obs)

        p, n, t, kind = self._surface(priv, self.u, self.v)
        tcp_des = p + n * (FACE_OFFSET_M - self.depth)
        mat_des = tcp_frame(n, t, kind)
        if self.phase == "approach":
            err = tcp_des - pos
            rot_err = np.linalg.norm(_rotvec(mat_des @ self.cmd_mat.T))
            if np.linalg.norm(err) < 0.002 and rot_err < 0.03:
                self.baseline = float(np.mean(self._base_samples))
                self.resume_phase = "wipe"
                self.set_phase("press")
        goal = tcp_des + self.bias
        offset = goal - self.cmd_pos
        if self.phase == "approach":
            delta = self.motion.toward(offset, max_step)
        else:
            # In contact the depth along the normal is the force loop's output: applied directly
            # (each update is already rate-limited), the tangential motion is smoothed.
            along = float(np.dot(offset, n))
            delta = self.motion.toward(offset - along * n, max_step)
            delta = delta + np.clip(along, -self.normal_step, self.normal_step) * n
        if np.linalg.norm(goal - self.cmd_pos) < 0.002:
            # Slow tracking: integrate the steady offset of the arm (payload sag) out of the
            # tangential directions; the force loop owns the normal one.
            e = tcp_des - pos
            if self.phase != "approach":
                e = e - np.dot(e, n) * n
            self.bias = np.clip(self.bias + 0.05 * e, -0.01, 0.01)
        rot = self.turn.toward(_rotvec(mat_des @ self.cmd_mat.T), self.rot_step)
        action = self.action(delta, self.grip_width, delta_rot=rot, noise=self.phase != "press")
        s = self.spec.action_scale
        self.cmd_pos = self.cmd_pos + action[:3].astype(float) * s["max_translation_m"]
        applied = action[3:6].astype(float) * s["max_rotation_rad"]
        self.cmd_mat = _rotation(applied) @ self.cmd_mat
        return action

    def _step_length(self, priv, du: float, dv: float) -> float:
        """Scale in (0, 1] keeping the normal's turn per step under 80 % of the rotation limit."""
        _, n0, t0, _ = self._surface(priv, self.u, self.v)
        _, n1, t1, _ = self._surface(priv, self.u + du, self.v + dv)
        turn = np.arccos(np.clip(np.dot(n0, n1), -1.0, 1.0))
        turn = max(turn, np.arccos(np.clip(np.dot(t0, t1), -1.0, 1.0)))
        limit = 0.8 * self.rot_step
        return 1.0 if turn <= limit else limit / turn

    def _advance(self, priv, obs):
        """Moves the stroke position (u, v) along the plan."""
        v_row, a, b = self.rows[self.row]
        if self.phase == "shift":
            dv = v_row - self.v
            step = self.speed * self._step_length(priv, 0.0, np.sign(dv) * self.speed)
            if abs(dv) <= step:
                self.v = v_row
                self.set_phase("wipe")
            else:
                self.v += np.sign(dv) * step
            return
        direction = np.sign(b - a)
        du = direction * self.speed / self._u_scale(priv, self.v)
        self.u += du * self._step_length(priv, du, 0.0)
        if (self.u - b) * direction >= 0:
            self.u = b
            self.row += 1
            if self.row >= len(self.rows):
                self._touch_up(priv)
            self.set_phase("shift")

    def _touch_up(self, priv):
        """After a full sweep: sweep again the rows whose third of the band still holds ink."""
        self.passes += 1
        halves = np.asarray(priv["ink"])[:2]
        need = 1.0 - float(priv["success_fraction"])
        todo = [k for k in range(2) if halves[k] > 0.5 * need] or [int(np.argmax(halves))]
        self._plan(priv, which=tuple(todo), reverse=self.passes % 2 == 1)
