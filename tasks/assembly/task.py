"""VT-Assembly-v0: insert a held USB stick or charging adapter into its tight-clearance port."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import register_task
from vtbench.core.reward import SUCCESS_BONUS, Stages
from vtbench.core.task import GRIPPER_DOWN, TRAIN_HEIGHT_RANGE, Evaluation, Task, TcpStart
from vtbench.sim import held_tool
from vtbench.sim.gripper import GripperConfig
from vtbench.sim.held_tool import Collision

from .objects import (
    CAVITY_EXTRA,
    EVAL_OBJECTS,
    MM,
    OBJECTS,
    TRAIN_OBJECTS,
    port_boxes,
)

PORT_BASE_Z = 0.04  # port face height above the table at height_offset = 0
PORT_CENTRE = (0.06, 0.0)
START_TCP = (0.0, 0.0, 0.22)
INSERT_TOL = 1.0 * MM  # "fully inserted": plug depth within this of the plug length
ALIGN_TOL = 0.6 * MM  # lateral offset of the plug axis from the socket axis when inserted
TILT_TOL = np.deg2rad(4.0)
SUCCESS_STEPS = 5
PORT_MASS = 20.0  # kg: a heavy fixture
PORT_SERVO_HZ = 8.0  # critically damped height servo: stiffness 5e4 N/m, a smooth follower
FRICTION_DAMPING = 600.0  # 1/s, rib-pad friction rows: one physics step (1/600 s) to stick
JAM_STEPS = 15  # 0.25 s over the jam force while not inserted
DROP = held_tool.DropRule(steps=15)  # no pad on the plug for 0.25 s
GRIP_FORCE_N = 2.5  # per finger, squeezed from the start
PRIVILEGED = PrivilegedLayout.parse(
    "tip(3) object_x(3) object_z(3) port_estimate(3) estimate_yaw_cos_sin(2) plug_length "
    "clearance grip_thickness mass height_offset two_pin estimate_error"
)


def grip_command(grip_thickness: float, config: GripperConfig = GripperConfig()) -> float:
    """Width command that squeezes a plug of this grip thickness with GRIP_FORCE_N per finger."""
    touch = held_tool.gripper_width(grip_thickness, config)
    return max(0.0, touch - 2 * GRIP_FORCE_N / (config.finger_kp * config.max_opening_m))


@dataclass(frozen=True)
class AssemblyConfig:
    """Task kwargs of VT-Assembly-v0 (see the class docstring)."""

    object: str = EVAL_OBJECTS[0]
    height_offset: float | None = None
    clearance_m: float = 0.25 * MM
    placement_range_m: float = 0.03
    yaw_range_rad: float = 0.25
    estimate_error_m: float = 2.0 * MM
    jam_force_n: float = 2.5

    def __post_init__(self):
        if self.object not in OBJECTS:
            raise unknown_name("object", self.object, OBJECTS)
        if self.height_offset is not None:
            check_range("height_offset", self.height_offset, -0.02, 0.1)
        check_range("clearance_m", self.clearance_m, 0.02 * MM, 1.0 * MM)
        check_range("placement_range_m", self.placement_range_m, 0.0, 0.08)
        check_range("yaw_range_rad", self.yaw_range_rad, 0.0, 0.6)
        check_range("estimate_error_m", self.estimate_error_m, 0.0, 5.0 * MM)
        check_range("jam_force_n", self.jam_force_n, 1.0, 100.0)


@register_task
class AssemblyTask(Task):
    """Insert a held USB stick or charging adapter into its port (sub-millimetre clearance).

    **Description.** The gripper starts holding the plug object between its two pads by friction
    (nothing is welded): the pads press on two moulded grip ribs per broad face of the housing,
    the pins hang below the fingertips. A port block stands on the table with its socket facing
    up; the socket is cut from box walls with ``clearance_m`` (default 0.25 mm) on every side of
    every pin. The privileged estimate of the port pose carries a seeded horizontal error of up
    to ``estimate_error_m`` (2 mm), eight times the clearance, so vision-level knowledge cannot
    finish the insertion: the plug must be put on the port face and the socket found by contact
    (force-regulated search read from the tactile shear and pressure pattern), then pushed home
    compliantly. Forcing is punished twice: the gel tears (``sensor_damage``) at about 4-6 N of
    axial load on the small rib contacts, and pushing a misaligned plug jams.

    **Randomization.** Port position uniform in a square of side ``2 * placement_range_m`` around
    (0.06, 0) m, yaw uniform in +-``yaw_range_rad``; port face 4 cm above the table plus
    ``height_offset`` (None: drawn per episode from TRAIN_HEIGHT_RANGE; the G protocol uses
    UNSEEN_HEIGHTS). The estimate error is uniform in a disc of radius ``estimate_error_m``, the
    estimate's yaw error uniform in +-0.3 deg. The plug's hold in the hand varies by +-1 mm along
    its width and +-1.5 mm in height; the start TCP by +-1 cm horizontally.

    **Success.** The plug is home: depth of the pin tips below the port face within 1 mm of the
    plug length, pin axis within 0.6 mm of the socket axis, tilt under 4 deg, for 5 consecutive
    control steps, with no failure. ``progress`` = insertion depth / plug length, in [0, 1],
    while the pin axis is within the clearance plus 0.6 mm of the socket axis (the pins are in
    their holes), and 0 otherwise: a plug dropped beside the port is below its face too.

    **Failure.** ``jammed``: the port pushes on the plug with more than ``jam_force_n`` (2.5 N,
    below the grasp's slip force) for 0.25 s while it is not home; ``dropped``: no pad has
    touched the object for 0.25 s; ``sensor_damage`` (env rule). ``crushed`` does not apply.

    **Perturbations.** The perturbation body is the port's mount (``assembly/port_mount``, a
    mocap body). The port block (20 kg, gravity-compensated) rides a vertical slide servoed to
    the mount's height (critically damped, 8 Hz, 5e4 N/m): fixed during the trial, and when the
    P protocol moves the mount 2 cm up or down the block follows physically instead of
    teleporting through the plug.
    The privileged port estimate follows the moved port (with the same seeded error).

    **Observation extras.** ``privileged`` (21, ``PRIVILEGED``): ``tip`` plug tip centre (3),
    ``object_x`` and ``object_z`` axes (3 each), ``port_estimate`` port mouth estimate (3),
    ``estimate_yaw_cos_sin`` (2), ``plug_length``, ``clearance``, ``grip_thickness``, ``mass``,
    ``height_offset`` of the port, ``two_pin`` flag, ``estimate_error`` bound. ``info`` adds
    ``depth``, ``lateral_offset``, ``tilt``, ``port_force`` (N, port on plug) and
    ``height_offset``.

    | object | plug | pin section (mm) | plug length (mm) | housing w x t x h (mm) | mass (g) | grip friction | pin friction | set |
    | --- | --- | --- | --- | --- | --- | --- | --- | --- |
    | usb_red | USB-A | 12.0 x 4.5 | 12.0 | 18 x 8 x 38, ABS | 9 | 0.75 | 0.30 | train, eval |
    | usb_silver | USB-A | 12.0 x 4.5 | 12.0 | 15 x 6 x 32, aluminium | 12 | 0.6 | 0.25 | train, eval |
    | usb_blue | USB-A | 12.0 x 4.5 | 12.0 | 20 x 9 x 42, polycarbonate | 10 | 0.7 | 0.30 | train |
    | adapter_a | USB-C | 8.4 x 2.6 | 6.65 | 12 x 6 x 26 | 6 | 0.7 | 0.25 | train |
    | adapter_b | US wall charger, 2 NEMA 1-15 blades 12.7 apart | 1.52 x 6.35 each | 15.9 | 28 x 18 x 28 | 30 | 0.7 | 0.35 | train |
    | adapter_c | Europlug charger, 2 round pins 19 apart | dia 4.0 each | 18.5 | 32 x 20 x 30 | 40 | 0.7 | 0.35 | train |

    Grip ribs: capsules of radius 1.75 mm and 4 mm straight length, 2.5 mm proud of the face,
    8 mm apart; each pad touches 4-8 % of its taxels. The rib-pad contacts keep the gel's
    stiffness and use the object's friction. Sockets: each pin's footprint grown by
    ``clearance_m`` per side (round pins get square holes), 1 mm deeper than the plug, in a box
    block with 6 mm of material around; port plastic friction 0.3.
    """

    name = "assembly"
    Config = AssemblyConfig
    objects: ClassVar[dict] = dict(OBJECTS)
    train_objects = TRAIN_OBJECTS
    eval_objects = EVAL_OBJECTS
    max_episode_steps = 1200
    privileged_layout = PRIVILEGED
    # The plug's pose and size, and the port estimate (the vision-level measurement, 2 mm
    # error); not mass, clearance or the error bound.
    observable_fields = (
        "tip",
        "object_x",
        "object_z",
        "port_estimate",
        "estimate_yaw_cos_sin",
        "plug_length",
        "grip_thickness",
        "two_pin",
    )
    perturbation_body = "assembly/port_mount"

    # -- scene -----------------------------------------------------------------------------------
    def build(self, spec, scene):
        obj = OBJECTS[self.config.object]
        self.obj = obj
        # Surfaces the pads touch carry the object's friction (priority over the gel) but keep the
        # gel's own contact stiffness, so the pad mechanics are the embodiment's.
        grip = scene.embodiment.gripper_config
        gel = dict(solref=list(grip.pad_solref), solimp=list(grip.pad_solimp))
        hx, hy, hz = obj.housing_half
        body = spec.worldbody.add_body(name="assembly/object", pos=[0, 0, 0.3])
        body.add_freejoint(name="assembly/free")
        # Mass: 70 % housing, 30 % pins.
        plug_mass = 0.3 * obj.mass / len(obj.pins)
        body.add_geom(
            name="assembly/housing",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[hx, hy, hz],
            pos=[0, 0, hz],
            mass=0.7 * obj.mass,
            rgba=list(obj.rgba),
            friction=[obj.grip_friction, 0.01, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK | Collision.TASK,
            priority=2,
            **gel,
        )
        self._rib_pairs = []
        rr, pn, sp = obj.rib_radius, obj.rib_protrusion, obj.rib_spacing
        for side, pad in ((1.0, scene.gripper.pad_geoms[1]), (-1.0, scene.gripper.pad_geoms[0])):
            for k, dz in enumerate((-0.5, 0.5)):
                name = f"assembly/rib_{'p' if side > 0 else 'n'}{k}"
                body.add_geom(
                    name=name,
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    size=[rr, obj.rib_half_length, 0],
                    pos=[0, side * (hy + pn - rr), obj.grip_z + dz * sp],
                    quat=[np.sqrt(0.5), 0, np.sqrt(0.5), 0],  # capsule axis along x
                    mass=1e-4,
                    rgba=[0.1, 0.1, 0.1, 1.0],
                    friction=[obj.grip_friction, 0.02, 0.0001],
                    condim=4,
                    contype=Collision.OBJECT,
                    conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK | Collision.TASK,
                    priority=2,
                    **gel,
                )
                self._rib_pairs.append((name, pad))
        # Explicit rib-pad pairs (each rib faces one pad): the gel's stiffness, the object's
        # friction, and frictional damping stiff enough that a static load does not make the plug
        # creep through the grasp (MuJoCo's soft friction otherwise slips at a speed proportional
        # to the load: 0.6 mm/s per N with the default damping, about 0.08 mm/s per N here).
        for rib, pad in self._rib_pairs:
            spec.add_pair(
                geomname1=rib,
                geomname2=pad,
                condim=4,
                friction=[obj.grip_friction, obj.grip_friction, 0.02, 0.0001, 0.0001],
                solref=list(grip.pad_solref),
                solimp=list(grip.pad_solimp),
                solreffriction=[-1.0, -FRICTION_DAMPING],
            )
        self._pin_names = []
        for i, pin in enumerate(obj.pins):
            name = f"assembly/pin{i}"
            common = dict(
                name=name,
                mass=plug_mass,
                rgba=list(obj.pin_rgba),
                friction=[obj.pin_friction, 0.005, 0.0001],
                contype=Collision.OBJECT,
                conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK | Collision.TASK,
                priority=2,
                solref=[0.008, 1.0],
                solimp=[0.99, 0.999, 0.0002, 0.5, 2.0],
            )
            L = obj.plug_length
            if pin.shape == "box":
                body.add_geom(
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[pin.half[0], pin.half[1], L / 2],
                    pos=[pin.xy[0], pin.xy[1], -L / 2],
                    **common,
                )
            else:
                r = pin.half[0]
                body.add_geom(
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    size=[r, L / 2 - r, 0],
                    pos=[pin.xy[0], pin.xy[1], -L / 2],
                    **common,
                )
            self._pin_names.append(name)

        # The port: a mocap body, origin at the centre of the socket mouth on the port face.
        holes = obj.holes(self.config.clearance_m)
        depth = obj.plug_length + CAVITY_EXTRA
        boxes, floor, (x0, x1, y0, y1) = port_boxes(holes, depth)
        # The port block is a heavy body on a vertical slide, servoed stiffly to the height of a
        # mocap mount: fixed during the trial (0.02 mm of give per N), and when the P protocol moves
        # the mount, the block follows physically within a few tens of milliseconds instead of
        # teleporting through the plug. Its horizontal pose is set per episode (body_pos/quat).
        spec.worldbody.add_body(name="assembly/port_mount", mocap=True, pos=[0.06, 0, PORT_BASE_Z])
        port = spec.worldbody.add_body(
            name="assembly/port",
            pos=[0.06, 0, 0],
            gravcomp=1.0,
            mass=PORT_MASS,
            inertia=[0.02, 0.02, 0.02],
            explicitinertial=True,
        )
        port.add_joint(name="assembly/port_lift", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
        lift = spec.add_actuator(
            name="assembly/port_servo",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            target="assembly/port_lift",
        )
        omega = 2 * np.pi * PORT_SERVO_HZ
        lift.set_to_position(kp=PORT_MASS * omega**2, kv=2 * PORT_MASS * omega)
        port_common = dict(
            friction=[0.3, 0.005, 0.0001],
            contype=Collision.TASK,
            conaffinity=Collision.PAD | Collision.LINK | Collision.ARM,
            solref=[0.008, 1.0],
            solimp=[0.99, 0.999, 0.0002, 0.5, 2.0],
            rgba=[0.92, 0.9, 0.85, 1.0],
        )
        self._port_names = []
        for i, (c, h) in enumerate([*boxes, floor]):
            name = f"assembly/port_wall{i}"
            port.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(h), pos=list(c), **port_common
            )
            self._port_names.append(name)
        # Dark socket interior (visual only) and a pedestal down through the table (visual only).
        for hxo, hyo, hw, hh in holes:
            port.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[hw, hh, 0.2 * MM],
                pos=[hxo, hyo, -depth + 0.2 * MM],
                rgba=[0.05, 0.05, 0.05, 1],
                contype=0,
                conaffinity=0,
            )
        ped_h = 0.1
        port.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.5 * (x1 - x0) + 4 * MM, 0.5 * (y1 - y0) + 4 * MM, ped_h / 2],
            pos=[0.5 * (x0 + x1), 0.5 * (y0 + y1), -depth - 3 * MM - ped_h / 2],
            rgba=[0.3, 0.32, 0.35, 1],
            contype=0,
            conaffinity=0,
        )

    def bind(self, model, scene):
        self.body = model.body("assembly/object").id
        self.watch = held_tool.GripWatch(DROP)
        self.port_body = model.body("assembly/port").id
        self.mocap = int(model.body_mocapid[model.body("assembly/port_mount").id])
        pj = model.joint("assembly/port_lift").id
        self.port_qadr = int(model.jnt_qposadr[pj])
        self.port_dadr = int(model.jnt_dofadr[pj])
        self.port_act = model.actuator("assembly/port_servo").id
        self.qadr, self.dadr = held_tool.free_joint(model, "assembly/free")
        self.pin_geoms = np.array([model.geom(n).id for n in self._pin_names])
        self.obj_geoms = np.flatnonzero(model.geom_bodyid == self.body)
        self.port_geoms = np.array([model.geom(n).id for n in self._port_names])
        self._is_obj = np.zeros(model.ngeom, bool)
        self._is_obj[self.obj_geoms] = True
        self._is_port = np.zeros(model.ngeom, bool)
        self._is_port[self.port_geoms] = True
        self.pin_xy = np.array([p.xy for p in self.obj.pins])
        self._tip_local = np.array([*self.pin_xy.mean(axis=0), -self.obj.plug_length])
        self._state, self._state_time = None, -1.0
        cfg = GripperConfig() if scene is None else scene.embodiment.gripper_config
        self.max_opening = cfg.max_opening_m

    # -- episode ---------------------------------------------------------------------------------
    def initial_tcp(self, rng):
        obj = self.obj
        xy = np.array(START_TCP[:2]) + rng.uniform(-0.01, 0.01, 2)
        pos = np.array([xy[0], xy[1], START_TCP[2]])
        touch = obj.grip_thickness / self.max_opening
        return TcpStart(
            pos, GRIPPER_DOWN.copy(), grip_command(obj.grip_thickness), finger_width=touch
        )

    def initialize_episode(self, model, data, rng, scene):
        cfg = self.config
        r = cfg.placement_range_m
        xy = np.array(PORT_CENTRE) + rng.uniform(-r, r, 2)
        yaw = float(rng.uniform(-cfg.yaw_range_rad, cfg.yaw_range_rad))
        h = cfg.height_offset
        if h is None:
            h = float(rng.uniform(*TRAIN_HEIGHT_RANGE))
        self.height = float(h)
        pose = np.array([xy[0], xy[1], PORT_BASE_Z + h])
        quat = held_tool.mat_to_quat(held_tool.yaw_mat(yaw))
        data.mocap_pos[self.mocap] = pose
        data.mocap_quat[self.mocap] = quat
        model.body_pos[self.port_body] = [xy[0], xy[1], 0.0]  # the env restores it at reset
        model.body_quat[self.port_body] = quat
        data.qpos[self.port_qadr] = pose[2]
        data.qvel[self.port_dadr] = 0.0
        data.ctrl[self.port_act] = pose[2]
        ang = rng.uniform(0, 2 * np.pi)
        rad = cfg.estimate_error_m * np.sqrt(rng.uniform())
        self.est_error = np.array([rad * np.cos(ang), rad * np.sin(ang), 0.0])
        self.est_yaw_error = float(rng.uniform(-1, 1) * np.deg2rad(0.3))
        # The plug in the hand: object frame = TCP frame flipped (z up), offset along its width
        # and height by the seeded hold variation.
        tcp_pos, tcp_mat = scene.embodiment.tcp_pose(data)
        rot = tcp_mat @ np.diag([1.0, -1.0, -1.0])
        dx = rng.uniform(-1.0, 1.0) * MM
        dz = rng.uniform(-1.5, 1.5) * MM
        origin = tcp_pos - rot @ np.array([dx, 0.0, self.obj.grip_z + dz])
        a = self.qadr
        data.qpos[a : a + 3] = origin
        data.qpos[a + 3 : a + 7] = held_tool.mat_to_quat(rot)
        data.qvel[self.dadr : self.dadr + 6] = 0.0
        mujoco.mj_forward(model, data)
        self._state = None
        self._home_steps = 0
        self._jam_steps = 0
        self.watch.reset()
        self._peak_port_force = 0.0
        self._max_depth = 0.0
        self.port_force = np.zeros(3)

    # -- measurements ----------------------------------------------------------------------------
    def _port_frame(self, data):
        return data.xpos[self.port_body], data.xmat[self.port_body].reshape(3, 3)

    def plug_state(self, data):
        """Depth (m), lateral offset (m, port frame xy), tilt (rad) and tip position of the plug.

        The tip is the centre of the pin pattern's ends. Cached per simulation time: the env reads
        it in ``evaluate`` and ``privileged`` of the same step.
        """
        if self._state_time == data.time and self._state is not None:
            return self._state
        p0, R = self._port_frame(data)
        Ro = data.xmat[self.body].reshape(3, 3)
        tip = data.xpos[self.body] + Ro @ self._tip_local
        local = R.T @ (tip - p0)
        tilt = float(np.arccos(min(1.0, max(-1.0, float(Ro[:, 2] @ R[:, 2])))))
        self._state = (float(-local[2]), local[:2], tilt, tip)
        self._state_time = data.time
        return self._state

    def _port_contact_force(self, contacts) -> np.ndarray:
        """Net force (world, N) the port exerts on the object, over the plug-port contacts."""
        total = np.zeros(3)
        idx, obj_first = contacts.between(self._is_obj, self._is_port)
        for i, first in zip(idx.tolist(), obj_first.tolist(), strict=True):
            f = contacts.frame[i].T @ contacts.force[i]  # on geom2, world
            total += -f if first else f
        return total

    def after_step(self, model, data, scene):
        self.port_force = self._port_contact_force(scene.contacts)
        # The port's servo follows its mount (moved by the P protocol) from the next step on.
        data.ctrl[self.port_act] = data.mocap_pos[self.mocap, 2]

    def interaction_contact(self, model, data, scene):
        """Plug on port: the pads hold the plug throughout, so that is the task's contact."""
        return bool(np.linalg.norm(self.port_force) > 0.02)

    def _home(self, data) -> bool:
        depth, lateral, tilt, _ = self.plug_state(data)
        L = self.obj.plug_length
        return depth >= L - INSERT_TOL and np.abs(lateral).max() <= ALIGN_TOL and tilt <= TILT_TOL

    def after_sensing(self, model, data, scene):
        home = self._home(data)
        self._home_steps = self._home_steps + 1 if home else 0
        force = float(np.linalg.norm(self.port_force))
        self._jam_steps = (
            self._jam_steps + 1 if (force > self.config.jam_force_n and not home) else 0
        )
        self.watch.update(scene.sensor.pads, self.body)
        self._peak_port_force = max(self._peak_port_force, force)
        self._max_depth = max(self._max_depth, self.plug_state(data)[0])

    def episode_stats(self):
        return {
            "peak_port_force_n": self._peak_port_force,
            "max_depth_fraction": self._max_depth / self.obj.plug_length,
        }

    def evaluate(self, model, data, scene):
        L = self.obj.plug_length
        depth, lateral, tilt, _ = self.plug_state(data)
        home = self._home(data)
        force = float(np.linalg.norm(self.port_force))
        # Depth counts only while the pins are in their holes: a plug dropped beside the port
        # is below the face too.
        inside = np.abs(lateral).max() <= self.config.clearance_m + ALIGN_TOL
        fail = ""
        if self._jam_steps >= JAM_STEPS:
            fail = "jammed"
        elif self.watch.verdict and not home:
            fail = self.watch.verdict
        return Evaluation(
            success=self._home_steps >= SUCCESS_STEPS and not fail,
            fail=fail,
            progress=float(np.clip(depth / L, 0.0, 1.0)) if inside else 0.0,
            extra={
                "depth": depth,
                "lateral_offset": float(np.linalg.norm(lateral)),
                "tilt": tilt,
                "port_force": force,
                "height_offset": self.height,
            },
        )

    def stages(self, model, data, scene, evaluation):
        """Plug tip to the socket's mouth (lateral offset and height above the port face); the
        plug on the port; the plug still between the pads."""
        depth, lateral, _, _ = self.plug_state(data)
        return Stages(
            reach_m=float(np.hypot(np.linalg.norm(lateral), max(0.0, -depth))),
            touch=float(self.interaction_contact(model, data, scene)),
            grasp=self.watch.hold(scene.sensor.pads, self.body),
        )

    def reward(self, model, data, scene, evaluation):
        force = evaluation.extra["port_force"]
        return {
            "force_penalty": -0.02 * max(0.0, force - 0.5 * self.config.jam_force_n),
            "success": SUCCESS_BONUS * float(evaluation.success),
        }

    def privileged(self, model, data):
        _, _, _, tip = self.plug_state(data)
        Ro = data.xmat[self.body].reshape(3, 3)
        p0, R = self._port_frame(data)
        yaw = float(np.arctan2(R[1, 0], R[0, 0])) + self.est_yaw_error
        # Estimate of the socket centre (pin pattern centre) on the port face.
        centre = p0 + R @ np.array([*self.pin_xy.mean(axis=0), 0.0])
        est = centre + self.est_error
        return PRIVILEGED.pack(
            tip=tip,
            object_x=Ro[:, 0],
            object_z=Ro[:, 2],
            port_estimate=est,
            estimate_yaw_cos_sin=[np.cos(yaw), np.sin(yaw)],
            plug_length=self.obj.plug_length,
            clearance=self.config.clearance_m,
            grip_thickness=self.obj.grip_thickness,
            mass=self.obj.mass,
            height_offset=self.height,
            two_pin=float(len(self.obj.pins) > 1),
            estimate_error=self.config.estimate_error_m,
        )

    def expert(self):
        from .expert import AssemblyExpert

        return AssemblyExpert()
