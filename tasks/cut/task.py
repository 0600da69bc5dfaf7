"""VT-Cut-v0: cut a vegetable on a board with a knife held between the tactile pads."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np
from vtbench.tasks.cut.material import KNIVES, VEGETABLES, CutMaterial, MaterialParams

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import register_task
from vtbench.core.reward import SUCCESS_BONUS, Stages
from vtbench.core.task import GRIPPER_DOWN, Evaluation, Task, TcpStart
from vtbench.sim import held_tool
from vtbench.sim.held_tool import Collision

# The cutting scene (board, vegetable) is Collision.TASK: the arm never touches it. The cut front
# is Collision.TASK_EXTRA: only the blade's edge (and the fingers) touch it.

TRAIN_OBJECTS = ("cucumber", "chinese_yam", "carrot", "pepper", "banana")
EVAL_OBJECTS = ("cucumber", "chinese_yam", "pepper", "banana")
TOOLS = tuple(KNIVES)

BOARD_HALF = (0.09, 0.12, 0.012)  # cutting board half extents (m); its top is 24 mm above the table
SLOT_HALF_WIDTH = 0.0045  # half width of the cut slot in which the material model lives (m)
# The front disc reaches under the uncut parts either side of the slot (it never touches them: same
# body tree), so its flat faces stay far from a blade pressed deep into it, and the contact normal
# stays vertical.
FRONT_HALF_WIDTH = 0.015
KNIFE_CLEARANCE = 0.035  # blade edge height above the object's top at the start (m)
# dropped: lost for 0.5 s (30 control steps): no pad on the knife, or it slipped 15 mm in the grip.
DROP = held_tool.DropRule(steps=30, lost_slip_m=0.015)
START_GRIP_N = 4.0  # grip force per finger the start squeeze builds up
# Pad-handle contacts: five times the pads' damping (see the class docstring).
GRIP = held_tool.GripContact(condim=4, damping_scale=5.0, exclude=True)
FRONT_MASS = 0.02  # kg, moving mass of the sprung cut front
PRIVILEGED = PrivilegedLayout.parse(
    "edge_pos(3) edge_dir(3) blade_normal(3) cut_top(3) cut_normal(3) front_z board_z "
    "cut_fraction radius blade_half_length"
)


@dataclass(frozen=True)
class CutConfig:
    """Task kwargs of VT-Cut-v0 (see the class docstring for their meaning)."""

    object: str = EVAL_OBJECTS[0]
    tool: str = "knife"
    placement_range_m: float = 0.03
    yaw_range_rad: float = 0.3
    success_fraction: float = 0.95
    release_force_n: float = 1.0

    def __post_init__(self):
        if self.object not in VEGETABLES:
            raise unknown_name("object", self.object, VEGETABLES)
        if self.tool not in KNIVES:
            raise unknown_name("tool", self.tool, KNIVES)
        check_range("placement_range_m", self.placement_range_m, 0.0, 0.05)
        check_range("yaw_range_rad", self.yaw_range_rad, 0.0, 0.8)
        check_range("success_fraction", self.success_fraction, 0.5, 1.0)
        check_range("release_force_n", self.release_force_n, 0.0, 5.0)


_ALONG_Y = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]  # geom z axis -> body -y
_ALONG_X = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]  # geom z axis -> body x


@register_task
class CutTask(Task):
    """Cut through a vegetable on a cutting board with a knife held by friction in the gripper.

    **Description.** A vegetable (``object=``) lies across a cutting board and is fixed to it (board
    and vegetable are one mocap body, ``cut/board``). The gripper points down and holds a knife
    (``tool=``) by its handle between the two tactile pads, by friction only: the start pose puts
    the pads on the handle and commands a squeeze of about 4 N per finger. The blade is a thin plate
    below the handle in the hand's x-z plane, its straight edge along the hand x axis. A red mark
    crosses the vegetable at its middle; the blade must be turned into that plane (perpendicular to
    the vegetable's axis), lowered onto it and driven through the object down to the board, then
    lifted off. The cutting load pushes the knife up through the grip, so it reaches the pads as
    shear along the fingers; the grip must follow the load or the knife slips or twists.

    Cutting is an explicit layer model (``vtbench.tasks.cut.material``) driven by the contact
    solver. The uncut material under the blade is a real collision geom, the cut front: a disc of
    the vegetable's cross-section on a vertical spring (the flesh's compliance) whose crest is the
    current layer. Each 0.5 mm layer fails when the blade's normal contact force on the front
    exceeds the layer's resistance: engaged edge length times a cutting force per metre of edge
    (tougher in the skin, zero in a pepper's cavity), lowered by up to 55 % by sawing the blade
    along its edge. The front then moves down; the board stops the blade after the last layer. So
    the force rises with the engaged chord and drops when the blade goes through. Outside a 9 mm
    slot around the mark the vegetable is rigid for the blade: a blade beside the mark rests on it.
    The pad-handle contacts are explicit pairs with the pads' stiffness and friction and 5x their
    damping: with the pads' own, the two fingers squeezing the free knife settle, in many arm
    postures and always on the handheld device, into a ~20 Hz limit cycle of about 0.5 mm that
    shakes it down through the grip at several mm/s; with 5x it creeps under 0.5 mm/s at a 12 N
    load (``vtbench.sim.held_tool.GripContact``).

    **Randomization.** Board position uniform in a square of side ``2 * placement_range_m`` (3 cm
    default), yaw uniform in ``+-yaw_range_rad`` (0.3 rad; the knife must turn with it). The hand
    starts above the workspace centre with the blade edge 35 mm above the vegetable.

    **Success.** The cut went through and the knife was released: the cut fraction (cut depth over
    the object's height in the marked plane) is at least ``success_fraction`` (0.95) and the knife
    no longer presses on the vegetable or the board (normal force under ``release_force_n``, 1 N),
    with no failure. ``progress`` is the cut fraction.

    **Failure.** ``crushed``: the knife's normal force on the vegetable stays over the object's
    crush force for 50 ms; ``stuck``: for 1 s the knife presses with more than 1.5x the force a
    sawn cut of the current layer needs (and at least 4 N) without cutting a layer (e.g. pushing
    without sawing, or beside the mark); ``dropped``: for 0.5 s (30 control steps) no pad touches
    the knife or it has slipped more than 15 mm in the grip (``vtbench.sim.held_tool.DropRule``);
    ``sensor_damage`` (env rule): gel deformation over the sensor's limit (shear of an excessive
    cutting load, or the knife twisting in the grip).

    **Perturbations.** The perturbation body is ``cut/board`` (board and vegetable together); the
    P protocol displaces it 2 cm up or down during the cut: down breaks contact (the expert comes
    back down and touches again), up drives the vegetable onto the blade (a force spike the force
    loop relieves). The G protocol of this family is the unseen knife, ``tool="small_knife"``; it
    has no height setting.

    Objects (training: cucumber, chinese_yam, carrot, pepper, banana; evaluation: cucumber,
    chinese_yam, pepper, banana). q: cutting force per metre of engaged edge, skin / core; k: flesh
    stiffness under the blade; push / sawn: peak layer resistance with the training knife, pushing
    straight down / sawing fast; crush in N.

    | object | cross-section | D x L (mm) | skin (mm) | q (N/m) | k (N/m) | push/sawn (N) | crush |
    | --- | --- | --- | --- | --- | --- | --- | --- |
    | cucumber | solid | 36 x 180 | 1.5 | 520 / 260 | 4000 | 10.1 / 4.6 | 30 |
    | chinese_yam | solid, dense | 42 x 200 | 1.0 | 450 / 360 | 6000 | 15.3 / 6.9 | 40 |
    | carrot | solid, hard | 30 x 170 | 0.8 | 700 / 560 | 9000 | 17.0 / 7.7 | 60 |
    | pepper | hollow, 3 mm wall | 34 x 150 | 3.0 | 420 / 0 | 2500 | 7.8 / 3.5 | 12 |
    | banana | peel on soft flesh | 34 x 180 | 2.5 | 260 / 70 | 1500 | 4.4 / 2.0 | 9 |

    Masses (kg, for reference; the vegetable is fixed): 0.18, 0.30, 0.11, 0.05, 0.15.

    Knives (``tool=``), handle directly above the blade centre; the edge factor scales every
    layer's resistance (thinner, sharper blade).

    | tool | handle L x T x H (mm) | blade L x H x t (mm) | edge factor | mass (kg) |
    | --- | --- | --- | --- | --- |
    | knife (training) | 50 x 34 x 33 | 130 x 55 x 2.0 | 1.00 | 0.15 |
    | small_knife (unseen) | 40 x 29 x 30 | 90 x 46 x 1.5 | 0.85 | 0.075 |

    Privileged vector (20, ``PRIVILEGED``): ``edge_pos`` blade edge centre (3), ``edge_dir`` edge
    direction (3), ``blade_normal`` (3), ``cut_top`` top of the vegetable at the mark (3),
    ``cut_normal`` normal of the marked plane (3), ``front_z`` cut-front height, ``board_z``
    board-top height, ``cut_fraction``, ``radius`` of the object, ``blade_half_length`` (world
    frame, metres).
    """

    name = "cut"
    Config = CutConfig
    objects: ClassVar[dict] = {
        k: {"diameter": v.diameter, "length": v.length, "crush_n": v.crush_n, "mass": v.mass}
        for k, v in VEGETABLES.items()
    }
    tools: ClassVar[dict] = dict(KNIVES)
    train_objects = TRAIN_OBJECTS
    eval_objects = EVAL_OBJECTS
    max_episode_steps = 900
    privileged_layout = PRIVILEGED
    # Blade, mark and board poses and sizes; not the cut front or the cut fraction (progress).
    observable_fields = (
        "edge_pos",
        "edge_dir",
        "blade_normal",
        "cut_top",
        "cut_normal",
        "board_z",
        "radius",
        "blade_half_length",
    )
    perturbation_body = "cut/board"

    # -- scene -----------------------------------------------------------------------------------
    def build(self, spec, scene):
        veg = VEGETABLES[self.config.object]
        knife = KNIVES[self.config.tool]
        self.veg, self.knife = veg, knife
        r = veg.radius
        # What the board and the vegetable collide with.
        hit = Collision.PAD | Collision.LINK | Collision.TASK

        board = spec.worldbody.add_body(name="cut/board", mocap=True, pos=[0, 0, 2 * BOARD_HALF[2]])
        board.add_geom(
            name="cut/board_geom",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(BOARD_HALF),
            pos=[0, 0, -BOARD_HALF[2]],
            rgba=[0.72, 0.55, 0.36, 1],
            friction=[0.6, 0.005, 0.0001],
            contype=Collision.TASK,
            conaffinity=hit,
        )
        # What you see: the vegetable, the marked slice line and the kerf the blade has opened.
        board.add_geom(
            name="cut/veg_visual",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[r, veg.length / 2 - r, 0],
            pos=[0, 0, r],
            quat=_ALONG_Y,
            rgba=list(veg.rgba),
            contype=0,
            conaffinity=0,
            mass=0,
        )
        board.add_geom(
            name="cut/mark",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[r + 0.0004, 0.0007, 0],
            pos=[0, 0, r],
            quat=_ALONG_Y,
            rgba=[0.9, 0.1, 0.1, 1],
            contype=0,
            conaffinity=0,
            mass=0,
        )
        board.add_geom(
            name="cut/kerf",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.7 * r, 0.0012, 1e-4],
            pos=[0, 0, 2 * r],
            rgba=[0.15, 0.1, 0.05, 1],
            contype=0,
            conaffinity=0,
            mass=0,
        )
        # What the blade touches: the intact vegetable either side of the slot, and the cut front.
        piece_half = (veg.length / 2 - SLOT_HALF_WIDTH) / 2
        for side, sign in (("a", 1.0), ("b", -1.0)):
            board.add_geom(
                name=f"cut/intact_{side}",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[r, piece_half, 0],
                pos=[0, sign * (SLOT_HALF_WIDTH + piece_half), r],
                quat=_ALONG_Y,
                rgba=[0, 0, 0, 0],
                group=3,
                contype=Collision.TASK,
                conaffinity=hit,
                priority=2,
                friction=[0.3, 0.005, 0.0001],
            )
        # The cut front: a slice of the vegetable's own cross-section (a disc of radius r) whose top
        # is the uncut layer. It rides on a vertical spring: the flesh under the blade gives
        # elastically (stiffness ``veg.stiffness``) before a layer fractures, so the load builds up
        # smoothly. Being round, it bears on the blade at its crest whatever the blade's tilt, as a
        # real vegetable does (a flat top would bear on the blade's lower end and twist it).
        front = board.add_body(name="cut/front_body", pos=[0, 0, 0], gravcomp=1.0)
        slide = front.add_joint(
            name="cut/front_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, 0, 1],
            stiffness=veg.stiffness,
            damping=2.0 * math.sqrt(veg.stiffness * FRONT_MASS),
        )
        slide.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        front.add_geom(
            name="cut/front",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[r, FRONT_HALF_WIDTH, 0],
            pos=[0, 0, r],
            quat=_ALONG_Y,
            rgba=[0, 0, 0, 0],
            group=3,
            mass=FRONT_MASS,
            contype=Collision.TASK_EXTRA,
            conaffinity=Collision.PAD | Collision.LINK | Collision.TASK_EXTRA,
            priority=2,
            solref=[0.005, 1.0],
            friction=[0.15, 0.005, 0.0001],
        )

        tool = spec.worldbody.add_body(name="cut/knife", pos=[0, 0, 0.3])
        tool.add_freejoint(name="cut/knife_free")
        hz0 = -knife.handle_above_tcp
        tool.add_geom(
            name="cut/handle",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[knife.handle_length / 2, knife.handle_thickness / 2, knife.handle_height / 2],
            pos=[0, 0, hz0 + knife.handle_height / 2],
            mass=knife.handle_mass,
            rgba=[0.35, 0.2, 0.1, 1],
            friction=[1.0, 0.01, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.OBJECT | Collision.TASK,
        )
        # Blade: a flat plate ending in a rounded edge (a capsule along the blade, as thick as the
        # blade). Only the edge touches the cut front; plate and edge both touch the board and the
        # uncut vegetable.
        bz0 = hz0 + knife.handle_height
        half_t = knife.blade_thickness / 2
        plate_h = knife.blade_height - half_t
        tool.add_geom(
            name="cut/blade",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[knife.blade_length / 2, half_t, plate_h / 2],
            pos=[0, 0, bz0 + plate_h / 2],
            mass=knife.blade_mass,
            rgba=[0.78, 0.8, 0.83, 1],
            friction=[0.2, 0.005, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.TASK,
        )
        tool.add_geom(
            name="cut/edge_geom",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[half_t, knife.blade_length / 2 - half_t, 0],
            pos=[0, 0, knife.edge_offset - half_t],
            quat=_ALONG_X,
            mass=0,
            rgba=[0.9, 0.9, 0.92, 1],
            friction=[0.2, 0.005, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.TASK | Collision.TASK_EXTRA,
        )
        tool.add_site(name="cut/edge", pos=[0, 0, knife.edge_offset], size=[0.001, 0, 0])
        held_tool.add_grip_pairs(spec, scene, "cut/knife", "cut/handle", GRIP)

    def bind(self, model, scene):
        self.board = model.body("cut/board").id
        self.mocap = int(model.body_mocapid[self.board])
        self.knife_body = model.body("cut/knife").id
        self.qadr, self.dadr = held_tool.free_joint(model, "cut/knife_free")
        self.edge_site = model.site("cut/edge").id
        self.front_geom = model.geom("cut/front").id
        self.front_qadr = int(model.jnt_qposadr[model.joint("cut/front_slide").id])
        self.front_body = model.body("cut/front_body").id
        self.kerf_geom = model.geom("cut/kerf").id
        self.intact = [model.geom(f"cut/intact_{s}").id for s in ("a", "b")]
        self.board_geom = model.geom("cut/board_geom").id
        self.knife_geoms = np.array(
            [model.geom(f"cut/{g}").id for g in ("handle", "blade", "edge_geom")]
        )
        self.object_geoms = np.array([self.front_geom, *self.intact])
        self._role = np.zeros(model.ngeom, np.int8)
        self._role[self.knife_geoms] = 1
        self._role[self.front_geom] = 2
        self._role[self.intact] = 3
        self._role[self.board_geom] = 4
        self.tcp_site = model.site(scene.gripper.tcp_site).id
        self.material = CutMaterial(self.veg, self.knife, MaterialParams())
        self.grip = scene.embodiment.gripper_config
        self.watch = held_tool.GripWatch(DROP)

    # -- episode ---------------------------------------------------------------------------------
    def initial_tcp(self, rng):
        # A fixed start above the workspace centre, like a robot's home pose: the board's placement
        # and yaw carry the randomization (an off-centre start also costs the arm's IK ~70
        # iterations at every reset instead of ~8).
        z = 2 * BOARD_HALF[2] + self.veg.diameter + KNIFE_CLEARANCE + self.knife.edge_offset
        touch = held_tool.gripper_width(self.knife.handle_thickness, self.grip)
        finger_n_per_width = self.grip.finger_kp * self.grip.max_opening_m / 2
        squeeze = touch - START_GRIP_N / finger_n_per_width
        return TcpStart(np.array([0.0, 0.0, z]), GRIPPER_DOWN.copy(), squeeze, touch)

    def initialize_episode(self, model, data, rng, scene):
        c = self.config
        xy = rng.uniform(-c.placement_range_m, c.placement_range_m, 2)
        yaw = rng.uniform(-c.yaw_range_rad, c.yaw_range_rad)
        data.mocap_pos[self.mocap] = [xy[0], xy[1], 2 * BOARD_HALF[2]]
        data.mocap_quat[self.mocap] = held_tool.yaw_quat(yaw)
        held_tool.place_in_hand(
            data, self.qadr, self.dadr, self.tcp_site
        )  # handle between the pads
        self.material.reset()
        self._set_front(model, data)
        mujoco.mj_forward(model, data)
        self._grasp_offset = None
        self.watch.reset()
        self._front_force = 0.0
        self._object_force = 0.0
        self._board_force = 0.0
        self._edge_speed = 0.0
        self._prev_edge = data.site_xpos[self.edge_site].copy()
        self._slip = 0.0
        self._max_slip = 0.0
        self._peak_object_force = 0.0

    def _set_front(self, model, data) -> None:
        """Lowers the cut front's spring rest position to the current cut depth; moves the kerf.

        The rest position is the front body's frame (``body_pos``, restored by the env at reset);
        the joint coordinate is shifted by the opposite amount, so the front geom itself never
        jumps: lowering the rest unloads the spring by ``stiffness * layer`` per failed layer and
        the front follows smoothly. Once the cut is through, the rest goes below the board top and
        the board stops the blade. (Moving ``qpos_spring`` instead would leave a model field the
        env's reset does not restore.)
        """
        depth = self.material.depth
        rest = -(self.veg.diameter + 0.005) if self.material.through else -depth
        shift = rest - model.body_pos[self.front_body, 2]
        model.body_pos[self.front_body, 2] = rest
        data.qpos[self.front_qadr] -= shift
        kerf_half = max(depth, 1e-4) / 2
        model.geom_size[self.kerf_geom, 2] = kerf_half
        model.geom_pos[self.kerf_geom, 2] = 2 * self.veg.radius - kerf_half

    def _contact_forces(self, contacts) -> tuple[float, float, float]:
        """Normal forces (N) of the knife on the cut front, on the whole object and on the board."""
        front = obj = board = 0.0
        # (n, 2) roles: 1 knife, 2 front, 3 uncut, 4 board
        role = np.stack([self._role[contacts.geom1], self._role[contacts.geom2]], axis=1)
        knife = role == 1
        rows = np.flatnonzero(knife[:, 0] ^ knife[:, 1])
        others = np.where(knife[rows, 0], role[rows, 1], role[rows, 0])
        for i, other in zip(rows.tolist(), others.tolist(), strict=True):
            if other < 2:
                continue
            f = contacts.force[i, 0]
            if other == 4:
                board += f
            else:
                obj += f
                if other == 2:
                    front += f
        return front, obj, board

    def after_step(self, model, data, scene):
        dt = scene.control_dt
        front, obj, board = self._contact_forces(scene.contacts)
        edge = data.site_xpos[self.edge_site]
        along = data.site_xmat[self.edge_site].reshape(3, 3)[:, 0]
        self._edge_speed = float(np.dot(edge - self._prev_edge, along)) / dt
        self._prev_edge = edge.copy()
        height = float(edge[2] - data.xpos[self.board][2])
        failed = self.material.update(front, obj, self._edge_speed, dt, height)
        if failed:
            self._set_front(model, data)
        self._front_force, self._object_force, self._board_force = front, obj, board

    def _knife_offset(self, data) -> np.ndarray:
        """The knife's position relative to the TCP, in the TCP frame."""
        tcp_mat = data.site_xmat[self.tcp_site].reshape(3, 3)
        return tcp_mat.T @ (data.xpos[self.knife_body] - data.site_xpos[self.tcp_site])

    def _knife_slip(self, data) -> float:
        """How far (m) the knife moved in the hand since the grasp settled."""
        return float(np.linalg.norm(self._knife_offset(data) - self._grasp_offset))

    def interaction_contact(self, model, data, scene):
        """Knife on the vegetable or the board: the pads hold the knife throughout."""
        return (self._front_force + self._object_force + self._board_force) > 0.05

    def after_sensing(self, model, data, scene):
        if self._grasp_offset is None:  # at reset, after the env's settle steps
            self._grasp_offset = self._knife_offset(data).copy()
        self._slip = slip = self._knife_slip(data)
        self.watch.update(scene.sensor.pads, self.knife_body, slip_m=slip)
        self._max_slip = max(self._max_slip, slip)
        self._peak_object_force = max(self._peak_object_force, self._object_force)

    def episode_stats(self):
        return {
            "peak_object_force_n": self._peak_object_force,
            "max_knife_slip_mm": self._max_slip * 1e3,
            "cut_fraction": self.material.fraction,
        }

    def evaluate(self, model, data, scene):
        slip = self._slip  # measured in after_sensing, this step
        m = self.material
        fail = ""
        if m.crushed:
            fail = "crushed"
        elif m.stuck:
            fail = "stuck"
        elif self.watch.verdict:
            fail = self.watch.verdict
        fraction = m.fraction
        success = (
            not fail
            and fraction >= self.config.success_fraction - 1e-9
            and self._object_force + self._board_force < self.config.release_force_n
        )
        return Evaluation(
            success=success,
            fail=fail,
            progress=float(fraction),
            extra={
                "cut_fraction": fraction,
                "cut_force": self._front_force,
                "object_force": self._object_force,
                "board_force": self._board_force,
                "cut_resistance": m.current_resistance(),
                "saw_speed": m.saw_speed,
                "knife_slip": slip,
            },
        )

    def stages(self, model, data, scene, evaluation):
        """Knife edge to the cut front at the mark; the knife on the vegetable; the knife still
        between the pads."""
        board_mat = data.xmat[self.board].reshape(3, 3)
        depth_left = 2 * self.veg.radius - self.material.depth
        front = data.xpos[self.board] + board_mat @ np.array([0.0, 0.0, depth_left])
        edge = data.site_xpos[self.edge_site]
        return Stages(
            reach_m=float(np.linalg.norm(edge - front)),
            touch=float(self._object_force > 0.0),
            grasp=self.watch.hold(scene.sensor.pads, self.knife_body),
        )

    def reward(self, model, data, scene, evaluation):
        over = max(0.0, self._object_force - 0.7 * self.veg.crush_n) / self.veg.crush_n
        return {
            "overload": -over,
            "slip": -10.0 * evaluation.extra["knife_slip"],
            "success": SUCCESS_BONUS * float(evaluation.success),
        }

    def privileged(self, model, data):
        edge_mat = data.site_xmat[self.edge_site].reshape(3, 3)
        board_mat = data.xmat[self.board].reshape(3, 3)
        board_pos = data.xpos[self.board]
        r = self.veg.radius
        cut_top = board_pos + board_mat @ np.array([0.0, 0.0, 2 * r])
        front_z = board_pos[2] + (2 * r - self.material.depth)
        return PRIVILEGED.pack(
            edge_pos=data.site_xpos[self.edge_site],
            edge_dir=edge_mat[:, 0],
            blade_normal=edge_mat[:, 1],
            cut_top=cut_top,
            cut_normal=board_mat[:, 1],
            front_z=front_z,
            board_z=board_pos[2],
            cut_fraction=self.material.fraction,
            radius=r,
            blade_half_length=self.knife.blade_length / 2,
        )

    def expert(self):
        from vtbench.tasks.cut.expert import CutExpert

        return CutExpert()
