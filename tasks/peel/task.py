"""VT-Peel-v0: peel the skin off a strip along the top of a vegetable with a hand-held peeler."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from vtbench.tasks.peel.skin import SkinStrip
from vtbench.tasks.peel.vegetables import (
    EVAL_OBJECTS,
    TRAIN_OBJECTS,
    VEGETABLES,
    capsule_chain,
    visual_mesh,
)

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import register_task
from vtbench.core.reward import SUCCESS_BONUS, Stages, band_touch
from vtbench.core.task import GRIPPER_DOWN, TRAIN_HEIGHT_RANGE, Evaluation, Task, TcpStart
from vtbench.sim import held_tool
from vtbench.sim.arena import add_visual_mesh
from vtbench.sim.gripper import GripperConfig
from vtbench.sim.held_tool import Collision

# Cutting board: its top is the vegetable frame's origin (plus the height offset).
BOARD_TOP_M = 0.015
BOARD_HALF = (0.09, 0.19, 0.045)  # deep enough to reach below the table at the highest offset
CAPSULES = 24  # collision capsules along a vegetable
VEG_SOLREF = (-4000.0, -60.0)  # firm flesh: about 1 mm of blade indentation at a few newtons
VEG_SOLIMP = (0.9, 0.97, 0.002, 0.5, 2.0)

# The peeler, in its own frame (= the TCP frame at the start: +z from the palm toward the blade,
# +y across the two pads, +x along the blade).
HANDLE_HALF = (0.006, 0.009, 0.022)  # 12 mm wide (pad columns), 18 mm thick (squeezed), 44 mm long
HANDLE_CENTRE_Z = 0.0  # handle from 22 mm above the TCP to 22 mm below it
SHANK_HALF = (0.004, 0.003, 0.009)
SHANK_CENTRE_Z = 0.031
BLADE_CENTRE_Z = 0.040  # blade axis 40 mm below the TCP, 28 mm below the fingertips
BLADE_RADIUS = 0.0025
BLADE_HALF_LENGTH = 0.016
PEELER_MASS = {"handle": 0.032, "shank": 0.008, "blade": 0.012}  # 52 g, like a steel swivel peeler
PEELER_MASS_KG = sum(PEELER_MASS.values())
# The blade head floats on a soft spring along the peeler's axis: 0.45 N/mm, preloaded with
# 0.6 N against its stop, 20 mm of travel. It takes up a sudden push of the vegetable instead of
# the grip, and makes the blade force a smooth function of the hand's height (about 0.4 N per mm
# of hand travel, arm and flesh included).
HEAD_STIFFNESS = 450.0
HEAD_PRELOAD_N = 0.6
HEAD_TRAVEL_M = 0.020
HEAD_DAMPING = 3.0
HANDLE_WIDTH = held_tool.gripper_width(2 * HANDLE_HALF[1], GripperConfig())  # touching the handle
SQUEEZE_WIDTH = 0.06  # commanded width: about 3.7 N of grip per pad on the 18 mm handle

# Skin model constants.
SKIN_ROWS = 48  # cells along the strip
SKIN_COLS = 5  # cells across it
# Blade travel per control step (6 mm/s) that counts as moving along the strip.
MIN_TRAVEL_M = 1.0e-4
GOUGE_TRAVEL_M = 0.005  # length of strip covered with the force above the band: a gouge
DROP = held_tool.DropRule(steps=15)  # 0.25 s with neither pad on the handle: dropped
RIDGE_SAMPLES = 9  # ridge points of the strip in the privileged vector
PRIVILEGED = PrivilegedLayout.parse(
    f"vegetable_pos(3) yaw_cos_sin(2) band(2) ridge({RIDGE_SAMPLES},3) strip_width blade(3) "
    "blade_axis(3) peeled frontier"
)

START_TCP = np.array([0.0, 0.0, 0.22])


@dataclass(frozen=True)
class PeelConfig:
    object: str = EVAL_OBJECTS[0]
    height_offset: float | None = None
    placement_range_m: float = 0.02
    yaw_range_rad: float = 0.1
    success_fraction: float = 0.8

    def __post_init__(self):
        if self.object not in VEGETABLES:
            raise unknown_name("object", self.object, VEGETABLES)
        if self.height_offset is not None:
            check_range("height_offset", self.height_offset, 0.0, 0.1)
        check_range("placement_range_m", self.placement_range_m, 0.0, 0.05)
        check_range("yaw_range_rad", self.yaw_range_rad, 0.0, 0.5)
        check_range("success_fraction", self.success_fraction, 0.05, 1.0)


@register_task
class PeelTask(Task):
    """Peel the skin off a strip along the top of a vegetable with a peeler held in the gripper.

    **Description.** A vegetable (``object=``) lies on a cutting board, fixed during the trial (the
    board and vegetable are one mocap body). The gripper starts above it, pointing down, holding a
    peeler by its handle between the two tactile pads, by friction only: nothing is welded. The
    target is the skin strip along the vegetable's ridge (its top line): the middle 60 % of its
    length (at most 12 cm), as wide as one straight blade stroke takes off. The blade must be drawn
    along the strip pressed with a normal force inside the vegetable's skin band. The blade load
    reaches the pads as shear along the fingers (pad x), the stroke's drag as a shift of grip
    pressure between the two pads and along each pad: the tactile signal couples shear and normal
    force along the stroke.

    **Skin model** (MuJoCo does not cut). The strip is a grid of 48 x 5 skin cells in the
    vegetable's (axis, arc) coordinates. Once per control step the blade's contacts with the
    vegetable give the summed normal force ``F`` (constraint forces, as ``mj_contactForce``) and
    the force-weighted contact point; the blade's travel is the motion of the blade centre along
    the vegetable's axis since the last step. Inside the band ``[F_lo, F_hi]``, with at least
    0.1 mm of travel (6 mm/s), every cell the blade swept within half a cut width
    ``w = 2 sqrt(2 R skin)`` of the contact is peeled. Below ``F_lo`` the blade skids: nothing is
    removed. Above ``F_hi`` it bites into the flesh: the stretch of strip it covers while the
    force stays above the band is a gouge, and a 5 mm gouge fails the trial; a spike on the spot
    (force back in the band before the blade has covered 5 mm) is a dent and is forgiven. Peeled
    rows are drawn in the flesh colour.

    **Randomization.** Vegetable centre uniform in a square of side ``2 * placement_range_m``
    (4 cm) around the workspace centre, yaw uniform in ``+-yaw_range_rad`` (0.1 rad), TCP start
    within +-1 cm; board raised by ``height_offset`` (None: drawn per episode from
    ``TRAIN_HEIGHT_RANGE``, 0-2 cm; the G protocol uses ``UNSEEN_HEIGHTS``, 4 and 6 cm).

    **Success.** Peeled fraction of the strip's cells >= ``success_fraction`` (0.8) with no
    failure. ``progress`` is the peeled fraction.

    **Failure.** ``gouged``: a 5 mm stretch of strip covered with the blade force above the band;
    ``dropped``: neither pad has touched the peeler for 15 control steps (0.25 s;
    ``vtbench.sim.held_tool.DropRule``);
    ``sensor_damage`` (env rule): normalised gel deformation over the sensor's limit (e.g. the
    handle twisted or slipped in the grip so that its edge loads the gel).

    **Perturbations.** The perturbation body is ``peel/vegetable`` (board and vegetable, a mocap
    body). The P protocol displaces it up or down by 2 cm in 0.1 s mid-stroke: down lifts the skin
    off the blade (contact lost), up drives the vegetable into the blade (force spike).

    **Peeler.** A 12 x 18 x 44 mm handle (the pads squeeze its 18 mm thickness; it covers 86 % of
    the default pad's width and its full length), 32 g; a blade head (a shank and a 5 mm x 32 mm
    capsule blade, 20 g) on a slide along the handle's axis with a 0.45 N/mm spring preloaded to
    0.6 N and 20 mm of travel (a floating head, as on sprung peelers); blade axis 40 mm below the
    TCP, 28 mm below the fingertips. Grip about 3.7 N per pad (touching width 0.21, commanded
    0.06); the grip holds about 9 N of blade load before the handle slips.

    | object | role | length (mm) | radius start / end (mm) | bulge | arch / sweep (mm) | strip (mm) | band F_lo-F_hi (N) | skin (mm) | friction | mass (kg) |
    | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |
    | cucumber | train, eval | 220 | 17.5 / 16.0 | 0.25 | 2 / 6 | 120 x 7.8 | 1.0-3.0 | 0.6 | 0.30 | 0.30 |
    | chinese_yam | train, eval | 300 | 16.5 / 14.5 | 0.15 | 3 / 10 | 120 x 6.2 | 0.6-2.0 | 0.4 | 0.20 | 0.35 |
    | radish | train, eval | 140 | 34.0 / 32.0 | 0.85 | 0 / 0 | 84 x 11.1 | 1.5-3.8 | 0.7 | 0.35 | 0.45 |
    | carrot | train | 190 | 17.5 / 9.0 | 0.10 | 0 / 3 | 114 x 5.8 | 2.0-4.6 | 0.5 | 0.40 | 0.12 |
    | white_daikon | train | 300 | 31.0 / 26.0 | 0.30 | 0 / 4 | 120 x 11.8 | 1.2-3.6 | 0.8 | 0.35 | 0.90 |

    ``bulge`` rounds the radius profile toward the ends (``r * sqrt(1 - bulge u^2)``, ``u`` from
    -1 to 1 along the length); ``arch`` raises both ends off the board; ``sweep`` bends the
    vegetable sideways in the board plane (sagitta); ``strip`` is length x width of the target
    strip. Bands are the blade normal forces between which the skin parts from the flesh, ordered
    by skin toughness; friction is blade on wet skin. Collision geometry: 24 capsules whose top
    generators are chords of the ridge (vegetables.py), so the ridge is continuous for the blade;
    the cameras see the same chain as one mesh (one draw call instead of 24).

    **Observation.** ``privileged`` (43, ``PRIVILEGED``): ``vegetable_pos`` (3), ``yaw_cos_sin``
    (2), ``band`` (2), ``ridge`` 9 points along the strip in the world frame (27),
    ``strip_width`` (1), ``blade`` centre (3) and ``blade_axis`` (3) in the world frame,
    ``peeled`` fraction (1), ``frontier``: start of the first unpeeled part of the strip as a
    fraction of its length (1). ``info`` adds ``blade_force``, ``blade_contact``,
    ``max_blade_force``, ``gouge_travel`` and ``height_offset``. Reward: the staged terms
    (``vtbench/core/reward.py``; ``reach`` blade to the ridge line, ``touch`` blade on the
    vegetable in the band, half outside it, ``grasp`` peeler held, then ``progress``),
    ``over_force`` (-0.1 * (F / F_hi - 1) above the band), ``success`` (5).
    """

    name = "peel"
    Config = PeelConfig
    objects = VEGETABLES
    train_objects = TRAIN_OBJECTS
    eval_objects = EVAL_OBJECTS
    max_episode_steps = 900
    privileged_layout = PRIVILEGED
    # Vegetable pose, band and ridge, blade pose; not the peeled fraction or the frontier.
    observable_fields = (
        "vegetable_pos",
        "yaw_cos_sin",
        "band",
        "ridge",
        "strip_width",
        "blade",
        "blade_axis",
    )
    perturbation_body = "peel/vegetable"

    # -- scene -----------------------------------------------------------------------------------
    def build(self, spec, scene):
        veg = VEGETABLES[self.config.object]
        self.veg = veg
        body = spec.worldbody.add_body(name="peel/vegetable", mocap=True, pos=[0, 0, BOARD_TOP_M])
        body.add_geom(
            name="peel/board",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(BOARD_HALF),
            pos=[0, 0, -BOARD_HALF[2]],
            rgba=[0.72, 0.55, 0.36, 1],
            friction=[0.6, 0.005, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK,
        )
        for k, (a, b, r) in enumerate(capsule_chain(veg, CAPSULES)):
            body.add_geom(
                name=f"peel/veg_{k}",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[*a, *b],
                size=[r, 0, 0],
                rgba=list(veg.skin_rgba),
                friction=[veg.friction, 0.005, 0.0001],
                solref=list(VEG_SOLREF),
                solimp=list(VEG_SOLIMP),
                priority=2,
                contype=Collision.OBJECT,
                conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK,
                mass=veg.mass_kg / CAPSULES,
                group=3,  # collision only: the cameras see the visual mesh below
            )
        add_visual_mesh(spec, body, "peel/veg_visual", visual_mesh(veg, CAPSULES), veg.skin_rgba)
        self.skin = SkinStrip(veg, SKIN_ROWS, SKIN_COLS)
        self.skin.add_visuals(body)

        tool = spec.worldbody.add_body(name="peel/peeler", pos=[0, 0, 0.3])
        tool.add_freejoint(name="peel/peeler_free")
        common = {
            "contype": Collision.OBJECT,
            "conaffinity": Collision.OBJECT | Collision.PAD | Collision.LINK,
        }
        tool.add_geom(
            name="peel/handle",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(HANDLE_HALF),
            pos=[0, 0, HANDLE_CENTRE_Z],
            mass=PEELER_MASS["handle"],
            rgba=[0.15, 0.5, 0.3, 1],
            friction=[1.0, 0.01, 0.0001],
            **common,
        )
        # Spring-loaded blade head: a slide along the peeler's axis, preloaded against its stop.
        head = tool.add_body(name="peel/head")
        slide = head.add_joint(
            name="peel/head_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, 0, 1],
            range=[-HEAD_TRAVEL_M, 0.0],
            stiffness=HEAD_STIFFNESS,
            springref=HEAD_PRELOAD_N / HEAD_STIFFNESS,
            damping=HEAD_DAMPING,
        )
        slide.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        head.add_geom(
            name="peel/shank",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(SHANK_HALF),
            pos=[0, 0, SHANK_CENTRE_Z],
            mass=PEELER_MASS["shank"],
            rgba=[0.7, 0.7, 0.72, 1],
            **common,
        )
        head.add_geom(
            name="peel/blade",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[-BLADE_HALF_LENGTH, 0, BLADE_CENTRE_Z, BLADE_HALF_LENGTH, 0, BLADE_CENTRE_Z],
            size=[BLADE_RADIUS, 0, 0],
            mass=PEELER_MASS["blade"],
            rgba=[0.8, 0.82, 0.85, 1],
            friction=[0.3, 0.005, 0.0001],
            **common,
        )

    def bind(self, model, scene):
        self.veg_body = model.body("peel/vegetable").id
        self.mocap = int(model.body_mocapid[self.veg_body])
        self.tool_body = model.body("peel/peeler").id
        self.head_body = model.body("peel/head").id
        self.head_qadr = int(model.jnt_qposadr[model.joint("peel/head_slide").id])
        self.head_dadr = int(model.jnt_dofadr[model.joint("peel/head_slide").id])
        self.tool_qadr, self.tool_dadr = held_tool.free_joint(model, "peel/peeler_free")
        self.blade_geom = model.geom("peel/blade").id
        first = model.geom("peel/veg_0").id
        self.veg_geoms = (first, first + CAPSULES)
        self._code = np.zeros(model.ngeom, dtype=np.int8)
        self._code[first : first + CAPSULES] = 2
        self._code[self.blade_geom] = 1
        self._zero3 = np.zeros(3)
        self.skin.bind(model)
        s0, s1 = self.veg.strip_range()
        self._ridge_local = self.veg.ridge(np.linspace(s0, s1, RIDGE_SAMPLES))
        self._blade_local = np.array([0.0, 0.0, BLADE_CENTRE_Z])
        self.tcp_site = model.site(scene.gripper.tcp_site).id
        self.watch = held_tool.GripWatch(DROP)

    # -- episode ---------------------------------------------------------------------------------
    def initial_tcp(self, rng):
        pos = START_TCP + np.array([*rng.uniform(-0.01, 0.01, 2), 0.0])
        return TcpStart(pos, GRIPPER_DOWN.copy(), SQUEEZE_WIDTH, finger_width=HANDLE_WIDTH)

    def initialize_episode(self, model, data, rng, scene):
        c = self.config
        r = c.placement_range_m
        xy = rng.uniform(-r, r, 2)
        yaw = float(rng.uniform(-c.yaw_range_rad, c.yaw_range_rad))
        offset = c.height_offset
        if offset is None:
            offset = float(rng.uniform(*TRAIN_HEIGHT_RANGE))
        self.height_offset = offset
        data.mocap_pos[self.mocap] = [xy[0], xy[1], BOARD_TOP_M + offset]
        data.mocap_quat[self.mocap] = held_tool.yaw_quat(yaw)
        held_tool.place_in_hand(data, self.tool_qadr, self.tool_dadr, self.tcp_site)
        data.qpos[self.head_qadr] = 0.0
        data.qvel[self.head_dadr] = 0.0
        mujoco.mj_forward(model, data)
        self.skin.reset(model)
        self._fail = ""
        self.watch.reset()
        self.blade_force = 0.0
        self.blade_contact = False
        self.max_blade_force = 0.0
        self._prev_s: float | None = None

    def after_step(self, model, data, scene):
        force, point = self._blade_contact(scene.contacts)
        self.blade_force = force
        self.blade_contact = force > 0.0
        self.max_blade_force = max(self.max_blade_force, force)
        if self.blade_contact:
            # Travel along the strip is the blade's own motion over the vegetable (its centre, a
            # point of the rigid head); the cut is centred where it touches (the contact point).
            blade = (
                data.xpos[self.head_body]
                + data.xmat[self.head_body].reshape(3, 3) @ self._blade_local
            )
            s, _ = self._strip_coords(data, blade)
            _, u = self._strip_coords(data, point)
            if self._prev_s is not None:
                lo, hi = self.veg.band_n
                if self.skin.stroke(
                    self._prev_s, s, u, force, lo, hi, MIN_TRAVEL_M, GOUGE_TRAVEL_M, model
                ):
                    self._fail = self._fail or "gouged"
            self._prev_s = s
        else:
            self._prev_s = None
            self.skin.release()
        dropped = self.watch.update(scene.sensor.pads, self.tool_body)
        self._fail = self._fail or dropped

    def _blade_contact(self, contacts) -> tuple[float, np.ndarray]:
        """Summed normal force (N) of the blade's contacts with the vegetable, force-weighted point.

        Vectorised over this step's contact read-out (``scene.contacts``).
        """
        # Geom codes: blade 1, vegetable 2, anything else 0 (or 4); a pair summing to 3 is a
        # blade-vegetable contact.
        idx = np.flatnonzero(self._code[contacts.geom1] + self._code[contacts.geom2] == 3)
        if idx.size == 0:
            return 0.0, self._zero3
        forces = np.maximum(contacts.force[idx, 0], 0.0)
        total = float(forces.sum())
        if total <= 0.0:
            return 0.0, self._zero3
        return total, forces @ contacts.pos[idx] / total

    def _strip_coords(self, data, point) -> tuple[float, float]:
        """Axis coordinate s and lateral offset u (m) of a world point, in the vegetable frame."""
        rot = data.xmat[self.veg_body].reshape(3, 3)
        local = rot.T @ (point - data.xpos[self.veg_body])
        s = float(local[1] + 0.5 * self.veg.length_m)
        return s, float(local[0] - self.veg.ridge_x(s))

    def interaction_contact(self, model, data, scene):
        """Blade on the vegetable: the pads hold the peeler throughout, so that is the contact."""
        return bool(self.blade_contact)

    def evaluate(self, model, data, scene):
        progress = self.skin.fraction
        fail = self._fail
        success = progress >= self.config.success_fraction and not fail
        return Evaluation(
            success=success,
            fail=fail,
            progress=progress,
            extra={
                "blade_force": self.blade_force,
                "blade_contact": float(self.blade_contact),
                "max_blade_force": self.max_blade_force,
                "gouge_travel": self.skin.gouge_travel,
                "height_offset": self.height_offset,
            },
        )

    def episode_stats(self):
        return {"peak_blade_force_n": self.max_blade_force, "peeled_fraction": self.skin.fraction}

    def stages(self, model, data, scene, evaluation):
        """Blade to the nearest point of the strip's ridge line; the blade on the vegetable
        inside the force band (half outside it); the peeler still between the pads."""
        rot = data.xmat[self.veg_body].reshape(3, 3)
        ridge = self._ridge_local @ rot.T + data.xpos[self.veg_body]
        head = data.xmat[self.head_body].reshape(3, 3)
        blade = data.xpos[self.head_body] + head @ self._blade_local
        return Stages(
            reach_m=float(np.sqrt(((ridge - blade) ** 2).sum(axis=1).min())),
            touch=band_touch(self.blade_contact, self.blade_force, self.veg.band_n),
            grasp=self.watch.hold(scene.sensor.pads, self.tool_body),
        )

    def reward(self, model, data, scene, evaluation):
        hi = self.veg.band_n[1]
        return {
            "over_force": -0.1 * max(0.0, self.blade_force / hi - 1.0),
            "success": SUCCESS_BONUS * float(evaluation.success),
        }

    def privileged(self, model, data):
        pos = data.xpos[self.veg_body]
        rot = data.xmat[self.veg_body].reshape(3, 3)
        ridge = self._ridge_local @ rot.T + pos
        tool_rot = data.xmat[self.head_body].reshape(3, 3)
        blade = data.xpos[self.head_body] + tool_rot @ self._blade_local
        return PRIVILEGED.pack(
            vegetable_pos=pos,
            yaw_cos_sin=[rot[0, 0], rot[1, 0]],
            band=self.veg.band_n,
            ridge=ridge,
            strip_width=self.skin.width,
            blade=blade,
            blade_axis=tool_rot[:, 0],
            peeled=self.skin.fraction,
            frontier=self.skin.frontier,
        )

    def expert(self):
        from vtbench.tasks.peel.expert import PeelExpert

        return PeelExpert()
