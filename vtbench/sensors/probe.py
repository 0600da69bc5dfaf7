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
        return self.sensor.fields[0].copy()

    def settle(self, steps: int) -> np.ndarray:
        for _ in range(steps):
            field = self._step()
        return field

    def press(self, force_n: float, steps: int = 60) -> np.ndarray:
        """Presses the indenter down on the pad with ``force_n`` newtons; returns the settled field."""
        self.data.ctrl[self.acts["z"]] = -force_n
        return self.settle(steps)

    def slide(self, force_n: float, distance_m: float, steps: int = 60, axis: int = 0):
        """Presses, then moves the indenter ``distance_m`` along pad x (axis 0) or y (axis 1).

        Returns the list of fields, one per control step of the slide.
        """
        self.press(force_n)
        direction = self.pad_axes_world()[:, axis]  # pad axis in world coordinates
        ax, ay = self.acts["x"], self.acts["y"]
        start = self.data.ctrl[[ax, ay]].copy()
        fields = []
        for k in range(steps):
            self.data.ctrl[[ax, ay]] = start + direction[:2] * distance_m * (k + 1) / steps
            fields.append(self._step())
        return fields

    def twist(self, force_n: float, angle_rad: float, steps: int = 60):
        """Presses, then rotates the indenter about the pad normal by ``angle_rad``."""
        self.press(force_n)
        fields = []
        for k in range(steps):
            self.data.ctrl[self.acts["yaw"]] = angle_rad * (k + 1) / steps
            fields.append(self._step())
        return fields

    def pad_axes_world(self) -> np.ndarray:
        """The pad frame's axes (columns x, y, z) in world coordinates."""
        return self.data.site_xmat[self.pad_site].reshape(3, 3).copy()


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
