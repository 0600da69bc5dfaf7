"""VT-Adjust-v0: in-hand reorientation of a held object by controlled slip (gravity pivoting)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import register_task
from vtbench.core.reward import Stages
from vtbench.core.task import (
    GRIPPER_DOWN,
    TRAIN_HEIGHT_RANGE,
    Evaluation,
    Task,
    TcpStart,
)
from vtbench.sim import held_tool
from vtbench.sim.held_tool import Collision

from .objects import EVAL_OBJECTS, OBJECTS, TRAIN_OBJECTS, add_object

ROTATION_GOAL_DEG = 60.0  # the paper's success threshold on the in-hand pose change
HOLD_STEPS = 15  # control steps (0.25 s) the rotated object must stay held and at rest
REST_RATE_DEG_S = 20.0  # "at rest" relative to the gripper: slower than this
DROP = held_tool.DropRule(steps=5)  # control steps with neither pad on the object: dropped
PRIVILEGED = PrivilegedLayout.parse(
    "angle rate com_in_hand(3) stand_below_tcp free_length half_width start_angle start_width "
    "turn_squeeze"
)
START_Z_M = 0.17  # TCP height at the start (m above the table)
START_GRIP_MARGIN = 2.5  # start squeeze: this many times the grip at which the object turns
START_GRIP_RANGE_N = (1.0, 3.0)  # ... within these per-pad forces
STAND_BASE_Z_M = 0.055  # support top at height_offset = 0
STAND_HALF_M = (0.13, 0.07, 0.07)  # support block half-extents (along the object, across, up)
STAND_AHEAD_M = 0.08  # support centre ahead of the TCP along the object's horizontal direction
GRIP_MARGIN_M = 0.005  # pad edge to the object's held end
NOSLIP_ITERATIONS = 4  # see AdjustTask.build: no creep of a firmly held object


@dataclass(frozen=True)
class AdjustConfig:
    object: str = EVAL_OBJECTS[0]
    height_offset: float | None = None
    placement_range_m: float = 0.03
    yaw_range_rad: float = 0.3
    start_angle_min_deg: float = -15.0
    start_angle_max_deg: float = 5.0

    def __post_init__(self):
        if self.object not in OBJECTS:
            raise unknown_name("object", self.object, OBJECTS)
        if self.height_offset is not None:
            check_range("height_offset", self.height_offset, 0.0, 0.08)
        check_range("placement_range_m", self.placement_range_m, 0.0, 0.1)
        check_range("yaw_range_rad", self.yaw_range_rad, 0.0, 0.6)
        check_range("start_angle_min_deg", self.start_angle_min_deg, -30.0, 10.0)
        check_range("start_angle_max_deg", self.start_angle_max_deg, self.start_angle_min_deg, 10.0)


@register_task
class AdjustTask(Task):
    """Reorient an object held between the pads by more than 60 degrees, by controlled slip.

    **Description.** The gripper points down and holds an elongated object by friction (nothing is
    welded) near one of its ends: the object's long axis lies in the pads' plane, roughly
    horizontal, and its centre of mass sits 4-8 cm beyond the pads, so gravity puts a moment on it
    about the pad normal. Squeezed firmly it stays put; loosened, the contacts slip in torsion and
    the object pivots about the pad normal, its free end swinging down. The policy has to ease the
    grip just enough that the object turns without sliding out, let it turn past 60 degrees and
    squeeze again so that it is held, at rest, in the new pose. The gel sees the turn as a
    rotational (curl) shear field, mirrored on the two pads, and the grip force as the normal field.

    Below the object stands a support block (a table-side stand). The swinging free end must clear
    it, so the policy has to lift the object high enough before it lets it turn: how high depends
    on the stand's height and on the object's length. ``height_offset`` raises the stand's top
    (``0.055 m + height_offset`` above the table) while the start pose stays where it is. Over the
    training range the evaluation objects can be turned from the start height; at the unseen
    heights of the G protocol (0.04, 0.06 m) they land on the stand at 30-58 degrees and stall
    there unless the object is lifted first (the long training objects always need the lift).

    **Randomization.** TCP position uniform in a square of side ``2 * placement_range_m`` around
    (0, 0, 0.17 m), yaw uniform in +-``yaw_range_rad`` about the vertical; the object's start angle
    in the pads' plane uniform in [``start_angle_min_deg``, ``start_angle_max_deg``] (positive:
    free end tilted down); ``height_offset`` uniform in ``TRAIN_HEIGHT_RANGE`` (0-0.02 m) when
    None. The pads' centres press the object 5 mm plus half a pad width from its held end. The
    start squeeze is commanded at 2.5 times the per-pad force at which the horizontal object would
    start to turn (clipped to 1-3 N); the gel's indentation takes up part of the command, so the
    held start grip is 0.65 N (cuboid) to 2 N (test tube); the pencil, thinner than the squeeze,
    starts at the fully closed command (1.7 N).

    **Success.** The object's rotation relative to the gripper about the pad normal is at least
    60 degrees (the paper's threshold) while both pads touch it and it is at rest relative to the
    gripper (slower than 20 deg/s), for 15 consecutive control steps (0.25 s). ``progress`` is
    min(1, |rotation| / 60 deg) while both pads touch the object, and 0 otherwise (a dropped
    object turns as it falls). The rotation is the angle of the object's long axis, projected on
    the pads' plane (the hand's x-z plane), from its start direction; positive is free end down.

    **Failure.** ``dropped``: neither pad touches the object for 5 consecutive control steps;
    ``crushed``: a pad's normal force exceeds the object's crush force (the glass test tube, 30 N,
    which this gripper's position servo cannot reach on its own; the wood and PLA objects cannot
    be crushed); ``sensor_damage`` (env rule): normalised gel deformation over the sensor's limit,
    e.g. when the held object is driven into the stand. Squeezing too hard is no failure by itself,
    but the object then never turns (no progress); too loose and it slides out (dropped).

    **Privileged vector** (11, ``PRIVILEGED``): ``angle`` rotation (rad) and its ``rate``
    (rad/s), ``com_in_hand`` the object's centre of mass in the hand frame (3, m),
    ``stand_below_tcp`` the stand top minus the TCP height, ``free_length`` of the object beyond
    the pads' centres, ``half_width``, ``start_angle`` (rad), ``start_width`` command and
    ``turn_squeeze``: the finger servo's position error (normalised width) whose force just lets
    gravity turn the horizontal object (the torsional friction threshold, a physical parameter).

    **Perturbations.** The paper runs no P protocol for adjustment. The perturbation body is the
    object (``adjust/object``), so env perturbations (push, friction or mass scale) act on it; a
    friction scale changes the pad contact (it lives on the object's grip-point geoms).

    **Contact model** (``vtbench.tasks.adjust.objects``). Each pad touches the object through one
    lumped soft-finger contact at the pad's centre: the gel's stiffness, the object's friction
    ``mu``, a torsional friction ``mu * r_spin`` (``r_spin``: mean distance of the real contact
    patch from its centre, for a strip or face clipped to the pad) and a rolling resistance (half
    the patch height for a flat face, which can only tip about its edge; 0.2 mm for a round
    surface). Load-free "footprint" geoms of the true shape give MuJoCo's tactile sensor the real
    contact footprint. MuJoCo's own line and face contacts (two points at the pad's edges, four at
    the face's corners) were tried first: under a turning load their pivot jumps to a patch corner
    and the object walks out along its axis. The model runs MuJoCo's no-slip friction pass
    (4 iterations) so that a firmly held object does not creep.

    | object | split | L x W x H (mm) | g | material | mu | pad contact (mm) | mu r (mm) | crush |
    | --- | --- | --- | --- | --- | --- | --- | --- | --- |
    | test_tube | train | 150 x 16 x 16 | 12 | glass | 1.0 | wall, 5.7 strip | 4.0 | 30 N |
    | pencil | train | 175 x 7 x 8.1 | 6 | cedar | 0.7 | hex flats, 4.0 | 2.6 | - |
    | cuboid | train, eval | 100 x 12 x 6 | 4.3 | PLA | 0.6 | faces, 6 | 2.4 | - |
    | cylinder | train, eval | 100 x 12 x 12 | 6.8 | PLA | 0.55 | wall, 4.9 strip | 2.1 | - |
    | triangular_prism | train | 100 x 17.3 x 20 | 10 | PLA | 0.6 | face 20 / edge | 3.9, 2.2 | - |

    Materials: borosilicate glass; lacquered cedar (a hexagonal HB pencil held on two flats); PLA
    parts 3-D printed at ~30 % infill (effective density ~600 kg/m^3). The strip width of a round
    surface is its chord 2 sqrt(2 r d) at a nominal 0.5 mm gel indentation.
    L is the length, W the distance between the two surfaces the pads touch, H the extent along
    the fingers. Torsion values are for the default Xense pad (14 mm wide); a wider pad (Tac3D,
    20 mm) gives a proportionally longer contact strip. The test tube has a round bottom and is held
    at its rim end; the prism is held by one face and the opposite edge (rounded, r = 1.5 mm).
    """

    name = "adjust"
    Config = AdjustConfig
    objects: ClassVar[dict] = {
        k: {
            "shape": v.shape,
            "material": v.material,
            "size": (v.length_m, v.width_m, v.height_m),
            "mass": v.mass_kg,
            "friction": v.friction,
            "crush_force": v.crush_force_n,
        }
        for k, v in OBJECTS.items()
    }
    train_objects = TRAIN_OBJECTS
    eval_objects = EVAL_OBJECTS
    max_episode_steps = 600
    privileged_layout = PRIVILEGED
    # The object's rotation and its rate, where it sits in the hand, the stand and the object's
    # size; not the start angle or the expert's start command.
    observable_fields = (
        "angle",
        "rate",
        "com_in_hand",
        "stand_below_tcp",
        "free_length",
        "half_width",
    )
    perturbation_body = "adjust/object"

    # -- scene -------------------------------------------------------------------------------------
    def build(self, spec, scene):
        self.obj = OBJECTS[self.config.object]
        g = scene.embodiment.gripper_config
        self.gripper = g
        pad_size = scene.tactile_spec.size_m
        # The pads' centres press the object this far from its centre of mass (toward the held
        # end); the lumped grip-point contacts sit there.
        self.grip_offset = self.obj.length_m / 2 - (pad_size[1] / 2 + GRIP_MARGIN_M)
        self.handles = add_object(
            spec,
            self.obj,
            "adjust/object",
            pad_size,
            g.pad_solref,
            g.pad_solimp,
            grip_x=-self.grip_offset,
        )
        stand = spec.worldbody.add_body(name="adjust/stand", mocap=True, pos=[0.1, 0, -0.2])
        stand.add_geom(
            name="adjust/stand_geom",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(STAND_HALF_M),
            rgba=[0.55, 0.5, 0.42, 1],
            friction=[0.8, 0.005, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK,
        )
        spec.option.noslip_iterations = NOSLIP_ITERATIONS
        # Start squeeze: a margin over the per-pad force at which gravity's moment about the pads
        # (horizontal object) overcomes the two contacts' torsional friction.
        gravity_moment = self.obj.mass_kg * 9.81 * self.grip_offset
        turn_force = gravity_moment / sum(self.handles.torsion_m)
        self.start_grip_n = float(np.clip(START_GRIP_MARGIN * turn_force, *START_GRIP_RANGE_N))
        self.turn_squeeze = turn_force / g.finger_kp / (g.max_opening_m / 2)

    def bind(self, model, scene):
        self.body = model.body("adjust/object").id
        self.watch = held_tool.GripWatch(DROP)
        self.qadr, self.dadr = held_tool.free_joint(model, "adjust/object_free")
        self.stand_mocap = int(model.body_mocapid[model.body("adjust/stand").id])
        self.tcp_site = model.site(scene.gripper.tcp_site).id
        self.hand_body = model.body(scene.gripper.hand_body).id
        self._twist = np.zeros(6)
        self._model = model
        self._rot_cache = (-1.0, (0.0, 0.0))

    # -- episode -----------------------------------------------------------------------------------
    def initial_tcp(self, rng):
        c = self.config
        r = c.placement_range_m
        xy = rng.uniform(-r, r, 2)
        yaw = rng.uniform(-c.yaw_range_rad, c.yaw_range_rad)
        self._start_angle = math.radians(rng.uniform(c.start_angle_min_deg, c.start_angle_max_deg))
        lo, hi = TRAIN_HEIGHT_RANGE
        offset = rng.uniform(lo, hi) if c.height_offset is None else c.height_offset
        self.height_offset = float(offset)
        rz = held_tool.yaw_mat(yaw)
        touch = held_tool.gripper_width(self.obj.width_m, self.gripper)
        # Per-finger position error of the squeeze: force = kp * error.
        squeeze = self.start_grip_n / self.gripper.finger_kp / (self.gripper.max_opening_m / 2)
        self.start_width = max(0.0, touch - squeeze)
        preload = 0.0001 / (self.gripper.max_opening_m / 2)  # 0.1 mm: contact from the first step
        return TcpStart(
            pos=np.array([xy[0], xy[1], START_Z_M]),
            mat=rz @ GRIPPER_DOWN,
            width=self.start_width,
            finger_width=touch - preload,
        )

    def initialize_episode(self, model, data, rng, scene):
        obj = self.obj
        tcp = data.site_xpos[self.tcp_site].copy()
        hand = data.site_xmat[self.tcp_site].reshape(3, 3).copy()
        hx, hy, hz = hand[:, 0], hand[:, 1], hand[:, 2]
        a = self._start_angle
        axis = math.cos(a) * hx + math.sin(a) * hz  # positive angle: free end down (hz is down)
        bz = np.cross(axis, hy)
        rot = np.column_stack([axis, hy, bz])
        com = tcp + self.grip_offset * axis - obj.contact_offset_m * hy
        q = self.qadr
        data.qpos[q : q + 3] = com
        data.qpos[q + 3 : q + 7] = held_tool.mat_to_quat(rot)
        data.qvel[self.dadr : self.dadr + 6] = 0.0
        # Support block under the swing region, yawed with the object's horizontal direction.
        ahead = np.array([axis[0], axis[1], 0.0])
        ahead /= np.linalg.norm(ahead)
        self.stand_top = STAND_BASE_Z_M + self.height_offset
        centre = tcp + STAND_AHEAD_M * ahead
        data.mocap_pos[self.stand_mocap] = [centre[0], centre[1], self.stand_top - STAND_HALF_M[2]]
        yaw = math.atan2(ahead[1], ahead[0])
        data.mocap_quat[self.stand_mocap] = held_tool.yaw_quat(yaw)
        mujoco.mj_forward(model, data)
        self.free_length = obj.length_m / 2 + self.grip_offset
        self._held_steps = 0
        self.watch.reset()
        self.max_rotation_deg = 0.0
        self._rot_cache = (-1.0, (0.0, 0.0))

    # -- measurements ------------------------------------------------------------------------------
    def rotation(self, data) -> tuple[float, float]:
        """(rotation rad, rate rad/s) of the object about the pad normal, relative to the hand.

        Positive in the gravity direction (free end down). The angle is that of the long axis
        projected on the pads' plane (hand x-z), measured from its start direction. Cached per
        physics time: evaluate() and privileged() read it in the same step.
        """
        if self._rot_cache[0] == data.time:
            return self._rot_cache[1]
        hand = data.site_xmat[self.tcp_site].reshape(3, 3)
        axis = data.xmat[self.body].reshape(3, 3)[:, 0]
        local = hand.T @ axis
        angle = math.atan2(local[2], local[0]) - self._start_angle
        angle = (angle + math.pi) % (2 * math.pi) - math.pi
        # Rotation toward +z about the hand's -y axis.
        mujoco.mj_objectVelocity(
            self._model, data, mujoco.mjtObj.mjOBJ_BODY, self.body, self._twist, 0
        )
        w_obj = self._twist[:3].copy()
        mujoco.mj_objectVelocity(
            self._model, data, mujoco.mjtObj.mjOBJ_BODY, self.hand_body, self._twist, 0
        )
        rate = float((w_obj - self._twist[:3]) @ (-hand[:, 1]))
        self._rot_cache = (data.time, (angle, rate))
        return angle, rate

    def _pads_on_object(self, scene) -> tuple[bool, bool]:
        return tuple(p.in_contact and p.contact_body == self.body for p in scene.sensor.pads)

    def after_sensing(self, model, data, scene):
        angle, rate = self.rotation(data)
        rot_deg = math.degrees(angle)
        self.max_rotation_deg = max(self.max_rotation_deg, abs(rot_deg))
        on = self._pads_on_object(scene)
        self.watch.update(scene.sensor.pads, self.body)
        turned = abs(rot_deg) >= ROTATION_GOAL_DEG
        rest = abs(math.degrees(rate)) < REST_RATE_DEG_S
        self._held_steps = self._held_steps + 1 if (turned and on[0] and on[1] and rest) else 0

    def episode_stats(self):
        return {"max_rotation_deg": self.max_rotation_deg}

    def evaluate(self, model, data, scene):
        angle, rate = self.rotation(data)
        rot_deg = math.degrees(angle)
        rate_deg = math.degrees(rate)
        on = self._pads_on_object(scene)
        both = on[0] and on[1]
        grip = max(p.normal_force for p in scene.sensor.pads)
        fail = ""
        if self.watch.verdict:
            fail = self.watch.verdict
        elif self.obj.crush_force_n is not None and grip > self.obj.crush_force_n:
            fail = "crushed"
        return Evaluation(
            success=self._held_steps >= HOLD_STEPS and not fail,
            fail=fail,
            # A dropped object turns as it falls: rotation counts only while held.
            progress=float(min(1.0, abs(rot_deg) / ROTATION_GOAL_DEG)) if both else 0.0,
            extra={
                "rotation_deg": rot_deg,
                "rotation_rate_deg_s": rate_deg,
                "grip_force": float(grip),
                "held": float(both),
                "max_rotation_deg": self.max_rotation_deg,
                "height_offset": self.height_offset,
            },
        )

    def stages(self, model, data, scene, evaluation):
        """In-hand from the start, so nothing to reach; the pads on the object; not dropped."""
        on = self._pads_on_object(scene)
        grasp = self.watch.hold(scene.sensor.pads, self.body)
        return Stages(reach_m=0.0, touch=sum(on) / len(on), grasp=grasp)

    def privileged(self, model, data):
        angle, rate = self.rotation(data)
        tcp = data.site_xpos[self.tcp_site]
        hand = data.site_xmat[self.tcp_site].reshape(3, 3)
        rel = hand.T @ (data.xpos[self.body] - tcp)
        return PRIVILEGED.pack(
            angle=angle,
            rate=rate,
            com_in_hand=rel,
            stand_below_tcp=self.stand_top - tcp[2],
            free_length=self.free_length,
            half_width=self.obj.width_m / 2,
            start_angle=self._start_angle,
            start_width=self.start_width,
            turn_squeeze=self.turn_squeeze,
        )

    def expert(self):
        from .expert import AdjustExpert

        return AdjustExpert()
