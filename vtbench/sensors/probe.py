"""The probe bench: indenters pressed, slid and twisted on a fingertip pad, for the sensor's
signature tests and for users who want to see what the simulated sensor reports.

The gripper is mounted rigidly with its left pad facing up (pad normal = world +z). An indenter
hangs above the pad on four actuated joints: x and y slides and a yaw hinge under stiff position
control, and a z slide driven by a force actuator, so a press is specified as a normal force (N)
and the contact settles at whatever indentation the gel gives. Gravity on the indenter is
compensated, so the commanded force is the contact force. The ``squeeze`` scene instead places a
box between the two pads and closes the fingers on it.

Everything runs through the same ``TactileSensor`` and physics stepping as the environments.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vtbench.core.errors import unknown_name
from vtbench.sensors.specs import get_sensor
from vtbench.sensors.tactile import TactileSensor
from vtbench.sim.arena import PhysicsConfig, new_arena, physics_step
from vtbench.sim.gripper import GripperConfig, add_gripper, width_to_finger_pos
from vtbench.sim.held_tool import Collision

INDENTERS = ("sphere", "flat", "cylinder")


@dataclass(frozen=True)
class BenchConfig:
    sensor: str = "xense"
    indenter: str = "sphere"  # sphere (r 6 mm), flat (6 x 6 mm square punch), cylinder (r 4 mm)
    friction: float = 1.0
    mount_height_m: float = 0.2


class ProbeBench:
    """A pad and an indenter; ``press``/``slide``/``twist`` return the left pad's marker fields."""

    def __init__(self, config: BenchConfig = BenchConfig()):
        if config.indenter not in INDENTERS:
            raise unknown_name("indenter", config.indenter, INDENTERS)
        self.config = config
        self.spec_t = get_sensor(config.sensor)
        self.physics = PhysicsConfig()
        self.gripper = GripperConfig()
        spec = new_arena(self.physics)
        # Hand rotated -90 deg about x: hand -y (the left pad's normal) points to world +z.
        mount = spec.worldbody.add_body(
            name="bench/mount",
            pos=[0, 0, config.mount_height_m],
            quat=[np.cos(-np.pi / 4), np.sin(-np.pi / 4), 0, 0],
        )
        self.names = add_gripper(spec, mount, self.spec_t, self.gripper)
        self._add_indenter(spec)
        # The bench holds the left pad rigidly at the mount plane (finger joint pinned at 0).
        spec.add_equality(
            type=mujoco.mjtEq.mjEQ_JOINT,
            name1=self.names.finger_joints[0],
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            data=[0.0] * 12,
            solref=[0.004, 1.0],
        )
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.sensor = TactileSensor(self.model, self.spec_t, self.names)
        self.pad_site = self.model.site(self.names.pad_sites[0]).id
        self.acts = {n: self.model.actuator(f"bench/{n}").id for n in ("x", "y", "z", "yaw")}
        self.finger_acts = [self.model.actuator(a).id for a in self.names.finger_actuators]
        self.finger_qadr = [
            self.model.jnt_qposadr[self.model.joint(j).id] for j in self.names.finger_joints
        ]
        self.time = 0.0
        self.trace: list[np.ndarray] | None = None  # every field published, while recording

    def _add_indenter(self, spec):
        c = self.config
        body = spec.worldbody.add_body(name="bench/indenter", pos=[0, 0, 0], gravcomp=1.0)
        for name, jtype, axis in (
            ("x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
            ("y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
            ("z", mujoco.mjtJoint.mjJNT_SLIDE, [0, 0, 1]),
            ("yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1]),
        ):
            damping = 0.002 if name == "yaw" else 5.0  # N m s/rad for the hinge, N s/m for slides
            body.add_joint(
                name=f"bench/{name}", type=jtype, axis=axis, damping=damping, armature=0.0001
            )
        if c.indenter == "sphere":
            gtype, size = mujoco.mjtGeom.mjGEOM_SPHERE, [0.006, 0, 0]
        elif c.indenter == "flat":
            gtype, size = mujoco.mjtGeom.mjGEOM_BOX, [0.003, 0.003, 0.004]
        else:
            gtype, size = mujoco.mjtGeom.mjGEOM_CYLINDER, [0.004, 0.004, 0]
        body.add_geom(
            name="bench/tip",
            type=gtype,
            size=size,
            mass=0.02,
            friction=[c.friction, 0.02, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.OBJECT,
            condim=4,
            rgba=[0.3, 0.5, 0.8, 1],
        )
        self.tip_half_height = size[0] if c.indenter == "sphere" else size[2] or size[1]
        for name, kp in (("x", 3000.0), ("y", 3000.0), ("yaw", 2.0)):
            act = spec.add_actuator(
                name=f"bench/{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT, target=f"bench/{name}"
            )
            act.set_to_position(kp=kp, kv=0.005 * kp if name != "yaw" else 0.05)
        act = spec.add_actuator(name="bench/z", trntype=mujoco.mjtTrn.mjTRN_JOINT, target="bench/z")
        act.gainprm[0] = 1.0  # motor: ctrl is the force along +z (N)

    # ---------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = 0, noise: bool = False) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q = width_to_finger_pos(1.0, self.gripper)
        for adr, act in zip(self.finger_qadr, self.finger_acts, strict=True):
            d.qpos[adr] = q
            d.ctrl[act] = q
        d.qpos[self.finger_qadr[0]] = 0.0  # left pad at the mount plane, right one far open
        d.ctrl[self.finger_acts[0]] = 0.0
        mujoco.mj_forward(m, d)
        self.pad_pos = d.site_xpos[self.pad_site].copy()
        start = self.pad_pos + np.array([0, 0, self.tip_half_height + 0.002])
        d.qpos[m.jnt_qposadr[m.joint("bench/x").id]] = start[0]
        d.qpos[m.jnt_qposadr[m.joint("bench/y").id]] = start[1]
        d.qpos[m.jnt_qposadr[m.joint("bench/z").id]] = start[2]
        d.ctrl[self.acts["x"]], d.ctrl[self.acts["y"]] = start[0], start[1]
        mujoco.mj_forward(m, d)
        self.rng = np.random.default_rng(seed) if noise else None
        self.sensor.reset(np.random.default_rng(seed))
        self.time = 0.0

    def _step(self) -> np.ndarray:
        physics_step(self.model, self.data, self.physics.substeps)
        self.time += 1.0 / self.physics.control_hz
        self.sensor.step(self.model, self.data, self.time, 1.0 / 60, self.rng, publish=True)
        field = self.sensor.fields[0].copy()
        if self.trace is not None:
            self.trace.append(field)
        return field

    def settle(self, steps: int) -> np.ndarray:
        for _ in range(steps):
            field = self._step()
        return field

    def press(self, force_n: float, steps: int = 60) -> np.ndarray:
        """Presses the indenter down on the pad with ``force_n`` newtons; returns the settled field."""
        self.data.ctrl[self.acts["z"]] = -force_n
        return self.settle(steps)

    def slide(
        self, force_n: float, distance_m: float, steps: int = 60, axis: int = 0, press_steps=60
    ):
        """Presses (``press_steps``), then moves the indenter ``distance_m`` along pad x (axis 0)
        or y (axis 1).

        Returns the list of fields, one per control step of the slide.
        """
        self.press(force_n, press_steps)
        direction = self.pad_axes_world()[:, axis]  # pad axis in world coordinates
        ax, ay = self.acts["x"], self.acts["y"]
        start = self.data.ctrl[[ax, ay]].copy()
        fields = []
        for k in range(steps):
            self.data.ctrl[[ax, ay]] = start + direction[:2] * distance_m * (k + 1) / steps
            fields.append(self._step())
        return fields

    def twist(self, force_n: float, angle_rad: float, steps: int = 60, press_steps: int = 60):
        """Presses (``press_steps``), then rotates the indenter about the pad normal by
        ``angle_rad``."""
        self.press(force_n, press_steps)
        fields = []
        for k in range(steps):
            self.data.ctrl[self.acts["yaw"]] = angle_rad * (k + 1) / steps
            fields.append(self._step())
        return fields

    def move_to(self, offset_m, steps: int = 12) -> None:
        """Moves the indenter (lifted or not) to ``offset_m`` (x, y along the pad) from the pad
        centre over ``steps`` control steps."""
        axes = self.pad_axes_world()
        ax, ay = self.acts["x"], self.acts["y"]
        start = self.data.ctrl[[ax, ay]].copy()
        goal = self.pad_pos[:2] + (axes[:, :2] @ np.asarray(offset_m, float))[:2]
        for k in range(steps):
            self.data.ctrl[[ax, ay]] = start + (goal - start) * (k + 1) / steps
            self._step()

    def lift(self, force_n: float = 0.5, steps: int = 12) -> np.ndarray:
        """Pulls the indenter off the pad with ``force_n`` newtons upwards."""
        self.data.ctrl[self.acts["z"]] = force_n
        return self.settle(steps)

    def pad_axes_world(self) -> np.ndarray:
        """The pad frame's axes (columns x, y, z) in world coordinates."""
        return self.data.site_xmat[self.pad_site].reshape(3, 3).copy()


def random_session(
    sensor: str, seed: int, indenters: tuple[str, ...] = INDENTERS, frames: int = 80
) -> np.ndarray:
    """One scripted probe-bench interaction, drawn from ``seed``: an indenter moved to a random
    point of the pad, pressed with 0.5-4 N, then slid (up to 4 mm along either pad axis), twisted
    (up to 0.3 rad) or pressed again with another force, and lifted. Returns the left pad's field
    at every control step (``frames`` of them, padded with the last, (frames, rows, cols, 3) mm):
    touch that no demonstration contains, for tactile representation learning."""
    rng = np.random.default_rng([int(seed), 0x9B0E])
    bench = ProbeBench(BenchConfig(sensor=sensor, indenter=str(rng.choice(indenters))))
    bench.reset(seed=int(seed), noise=True)
    rows_m, cols_m = bench.spec_t.size_m
    offset = rng.uniform(-0.3, 0.3, 2) * np.array([cols_m, rows_m])
    force = float(rng.uniform(0.5, 4.0))
    bench.trace = []
    bench.move_to(offset, steps=8)
    motion = rng.integers(3)
    if motion == 0:
        distance, axis = float(rng.uniform(-4e-3, 4e-3)), int(rng.integers(2))
        bench.slide(force, distance, steps=32, axis=axis, press_steps=24)
    elif motion == 1:
        bench.twist(force, float(rng.uniform(-0.3, 0.3)), steps=32, press_steps=24)
    else:
        bench.press(force, steps=24)
        bench.press(float(rng.uniform(0.5, 4.0)), steps=32)
    bench.lift(steps=16)
    trace, bench.trace = bench.trace, None
    out = np.stack(trace[:frames])
    if len(out) < frames:
        out = np.concatenate([out, np.repeat(out[-1:], frames - len(out), axis=0)])
    return out


def squeeze_box(sensor: str = "xense", width_m: float = 0.03, squeeze_m: float = 0.003, steps=60):
    """A box centred between the two pads, fingers closed ``squeeze_m`` past contact per finger.

    Returns (left field, right field). Gravity is off so that only the squeeze loads the pads.
    """
    spec_t = get_sensor(sensor)
    physics = PhysicsConfig()
    gcfg = GripperConfig()
    spec = new_arena(physics)
    spec.option.gravity = [0, 0, 0]
    mount = spec.worldbody.add_body(name="bench/mount", pos=[0, 0, 0.2], quat=[0, 1, 0, 0])
    names = add_gripper(spec, mount, spec_t, gcfg)
    box = spec.worldbody.add_body(name="bench/box", pos=[0, 0, 0.2 - gcfg.palm_offset_m])
    box.add_freejoint()
    box.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.02, width_m / 2, 0.02],
        mass=0.05,
        contype=Collision.OBJECT,
        conaffinity=Collision.OBJECT,
        condim=4,
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    sensor_ = TactileSensor(model, spec_t, names)
    sensor_.reset(np.random.default_rng(0))
    q_touch = width_m / 2
    acts = [model.actuator(a).id for a in names.finger_actuators]
    for j, act in zip(names.finger_joints, acts, strict=True):
        data.qpos[model.jnt_qposadr[model.joint(j).id]] = q_touch
        data.ctrl[act] = q_touch - squeeze_m
    t = 0.0
    for _ in range(steps):
        physics_step(model, data, physics.substeps)
        t += 1 / 60
        sensor_.step(model, data, t, 1 / 60, None, publish=True)
    return sensor_.fields[0].copy(), sensor_.fields[1].copy()
