"""VT-Wipe-v0: erase marks from curved and flat surfaces with a sponge held by friction."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np
from vtbench.tasks.wipe.ink import InkLayer, scribble
from vtbench.tasks.wipe.objects import (
    EVAL_OBJECTS,
    KIND_PLATE,
    KIND_VASE,
    N_PROFILE_SAMPLES,
    OBJECTS,
    TRAIN_OBJECTS,
    WipeObject,
)

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import register_task
from vtbench.core.reward import SUCCESS_BONUS, Stages, band_touch
from vtbench.core.task import TRAIN_HEIGHT_RANGE, Evaluation, Task, TcpStart
from vtbench.sim import held_tool
from vtbench.sim.arena import add_visual_mesh
from vtbench.sim.held_tool import Collision

# Tool: a whiteboard-eraser-like block. Its handle is squeezed between the pads, its sponge head
# sticks out past the finger tips. Tool frame = TCP frame at the grasp (x across the pads' columns,
# y between the pads, z along the approach). Sizes in metres.
TOOL_THICKNESS_M = 0.024  # handle size between the pads (hand y)
HANDLE_HALF_Z = 0.020
HANDLE_CENTER_Z = 0.006  # handle spans [-14, +26] mm along the approach: it covers the whole pad
HANDLE_COVER = 0.82  # handle width / pad width across the finger (hand x): the contact area
HEAD_HALF = np.array([0.012, 0.018, 0.006])  # sponge head: 24 mm (along v) x 36 mm face, 12 deep
HEAD_CENTER_Z = 0.032
FACE_OFFSET_M = HEAD_CENTER_Z + HEAD_HALF[2]  # TCP to the undeformed sponge face: 38 mm
HANDLE_MASS_KG = 0.045
HEAD_MASS_KG = 0.030  # sponge in a plastic holder
SPONGE_STIFFNESS = 1000.0  # N/m: a kitchen sponge (foam E ~ 40 kPa, 8.6 cm^2, 12 mm thick)
SPONGE_DAMPING = 10.0  # N s/m, near critical for the 30 g head
SPONGE_TRAVEL_M = 0.010  # compression range of the sponge joint
SPONGE_TILT_RAD = 0.25  # tilt range of the sponge face
SPONGE_TILT_DAMPING = 0.002  # N m s/rad (overdamped: the tilt mode stays off the 60 Hz rate)
# Pad-handle contacts: the handle covers the pad (condim 3), friction damping 1000 1/s.
GRIP = held_tool.GripContact(condim=3, solref_friction=(-1.0, -1000.0))
GRIP_SQUEEZE_M = 0.012  # commanded closing past contact per finger: ~6.5 N grip per pad

# Rules.
EXCESS_STEPS = 5  # force above the band for this many consecutive control steps: excess_force
TOUCH_MEMORY_STEPS = 3  # the head counts as touching for this many steps after a contact
# dropped: no pad on the tool for 3 steps, or the tool 2 cm from the pads' mid-point; slipped:
# moved 6 mm or 0.35 rad in the grasp while both pads squeeze it with 1 N.
DROP = held_tool.DropRule(steps=3, away_m=0.02, slip_m=0.006, slip_rad=0.35, grip_min_n=1.0)
GRID_U, GRID_V = 32, 16  # mark cells
INK_RGB = np.array([0.08, 0.08, 0.12])

# Placement: the marked face of every object faces the robot at about this x (world).
FRONT_X_M = 0.10
PEDESTAL_HALF_Z = 0.1
# Every object stands on a riser this tall (plus height_offset): low enough horizontal approaches
# would put the xArm's wrist housing into the table.
RISER_M = 0.08
PRIVILEGED = PrivilegedLayout.parse(
    "object_pos(3) object_yaw kind(3) band(4) profile_z0 profile_dz "
    f"profile_radii({N_PROFILE_SAMPLES}) force_band(2) erased ink(3) tool_offset(3) force "
    "erase_length success_fraction"
)

# Start: TCP this far in front of the band centre (along the surface normal), tool held.
START_STANDOFF_M = 0.045


@dataclass(frozen=True)
class WipeConfig:
    object: str = EVAL_OBJECTS[0]
    height_offset: float | None = None
    placement_range_m: float = 0.02
    yaw_range_rad: float = 0.25
    success_fraction: float = 0.8

    def __post_init__(self):
        if self.object not in OBJECTS:
            raise unknown_name("object", self.object, OBJECTS)
        if self.height_offset is not None:
            check_range("height_offset", self.height_offset, 0.0, 0.08)
        check_range("placement_range_m", self.placement_range_m, 0.0, 0.04)
        check_range("yaw_range_rad", self.yaw_range_rad, 0.0, 0.5)
        check_range("success_fraction", self.success_fraction, 0.05, 1.0)


def _ink_band_mesh(o: WipeObject, per_cell: int = 2):
    """Vertices (n, 3), faces (m, 3) and texture coordinates (n, 2) of the ink mesh: a grid over
    the mark cells' band (half a cell past the outer cells' centres), 0.4 mm outside the surface,
    with a vertex every ``per_cell`` cells (the texture is linear in u and v, the surface follows
    within 0.03 mm at that spacing). Texel (i + 1, j + 1) of the (GRID_U + 2) x (GRID_V + 2)
    texture is centred on cell (i, j); its outer ring is the object's colour."""
    (u0, u1), (v0, v1) = o.u_range, o.v_range
    du, dv = (u1 - u0) / (GRID_U - 1), (v1 - v0) / (GRID_V - 1)
    cu = np.linspace(0.0, GRID_U, GRID_U // per_cell + 1)  # in cells from the band's edge
    cv = np.linspace(0.0, GRID_V, GRID_V // per_cell + 1)
    gu, gv = np.meshgrid(u0 - du / 2 + cu * du, v0 - dv / 2 + cv * dv, indexing="ij")
    p, n, _ = o.surface(gu, gv)
    vert = (p + 0.0004 * n).reshape(-1, 3)
    tu, tv = np.meshgrid((1.0 + cu) / (GRID_U + 2), (1.0 + cv) / (GRID_V + 2), indexing="ij")
    uv = np.column_stack([tu.ravel(), tv.ravel()])
    nu, nv = len(cu), len(cv)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    face = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    # Wind every face so its normal points out of the object (toward the cameras).
    e1, e2 = vert[face[:, 1]] - vert[face[:, 0]], vert[face[:, 2]] - vert[face[:, 0]]
    inward = np.einsum("ij,ij->i", np.cross(e1, e2), n.reshape(-1, 3)[face[:, 0]]) < 0
    face[inward] = face[inward][:, ::-1]
    return vert, face, uv


def _norm3(v) -> float:
    """Length of a 3-vector (np.linalg.norm's overhead is most of the cost at this size)."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def tcp_frame(normal: np.ndarray, tangent_v: np.ndarray, kind: int) -> np.ndarray:
    """TCP orientation pressing the tool face onto a surface: approach (z) = -normal.

    The hand's x axis runs along the v-tangent, so the grip axis (hand y) runs along the stroke
    direction u: down the profile on vases and the board (with the hand's x up, the xArm's J6
    runs into its -97 deg limit facing a vase; with x down it reaches all around it, wrist
    flipped), along the object's x on the plate (GRIPPER_DOWN). Turning the hand about the pads'
    normal (yaw with a vertical grip axis) shook the held tool far more under the arm's
    control-step pulses (before the set-point ramp) than turning it about an axis in the pads'
    plane, hence this choice.
    """
    z = -np.asarray(normal, float)
    ref = np.asarray(tangent_v, float) * (1.0 if kind == KIND_PLATE else -1.0)
    x = ref - np.dot(ref, z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


@register_task
class WipeTask(Task):
    """Wipe ink marks off an object's surface with a sponge eraser held between the tactile pads.

    **Description.** The tool is a sponge eraser: a handle (82 % of the pad width across the
    finger, 24 mm thick, 40 mm long) squeezed between the two pads by friction alone (about 7 N
    per pad; nothing is welded), carrying a 24 x 36 mm sponge face 38 mm past the TCP. The sponge
    is a 30 g head on a sprung slide joint (compression, 1000 N/m, 10 mm travel) and two sprung
    hinges about its face centre (it tilts to lie flush, with the rotational stiffness of the same
    foam). The episode starts with the tool held, 45 mm in front of the first corner of the marked
    band. Ink marks (a grid of 32 x 16 cells) cover a band of the object's surface; a cell's ink
    comes off where the sponge rubs over it while the sponge's pressing force (its spring force
    while the head touches the object) lies inside the object's force band
    (``vtbench.tasks.wipe.ink``). The vases are wiped on their side, so the
    tool has to follow the surface: along a stroke the normal turns through 50 degrees of azimuth
    and more (the stroke runs past the band's ends), between strokes it tilts with the profile
    (belly, taper, waist). The object is fixed for the trial: a mocap body on an 8 cm riser (plus
    ``height_offset``) that the table does not touch.

    **Randomization.** Object position uniform in a square of side ``2 * placement_range_m``, yaw
    uniform in ``+-yaw_range_rad``, riser height offset ``height_offset`` (None: uniform in the
    training range 0-2 cm per episode; the G protocol uses the unseen 4 and 6 cm), and the mark
    pattern (3-5 random smooth strokes covering at least a quarter of the band's cells).

    **Success.** At least ``success_fraction`` (default 0.8) of the marked cells erased (ink under
    5 %) with no failure. ``progress`` = erased fraction of the marked cells.

    **Failure.** ``excess_force``: pressing force above the object's band for 5 consecutive control
    steps (83 ms; above the band nothing is erased either); ``slipped``: the tool moved in the
    grasp by more than 6 mm or 0.35 rad while both pads still squeezed it (the load beat the grip
    friction); ``dropped``: no pad touched the tool for 3 control steps, or it is 2 cm off the
    pads (both by ``vtbench.sim.held_tool.DropRule``); ``sensor_damage`` (env rule): normalised
    gel deformation over the sensor's limit. Too little force is no failure: it erases nothing.

    **Perturbations.** The perturbation body is the object (``wipe/object``, a mocap body): the P
    protocol displaces it 2 cm up or down while the sponge is on it; the marks move with it.

    **Privileged vector** (34, ``PRIVILEGED``): ``object_pos`` object base position (3),
    ``object_yaw`` (1), ``kind`` one-hot vase/plate/board (3), ``band`` u_lo, u_hi, v_lo, v_hi (4),
    ``profile_z0`` height of the first profile sample and ``profile_dz`` the spacing (1 each),
    ``profile_radii`` 9 profile radii (the face offset on flat objects) (9), ``force_band`` lo/hi
    (2), ``erased`` fraction (1), ``ink`` remaining in the lower and upper half of the band and
    overall (3), ``tool_offset`` from the pads' mid-point in the TCP frame (3), ``force`` pressing
    force (1), ``erase_length`` (1), ``success_fraction`` (1). Surface coordinates: vases
    u = azimuth (rad, 0 facing the robot), v = height above the base; plate u = y, v = x; board
    u = y, v = z (m, object frame).

    | object | shape | size | sponge friction | force band (N) | erase length (mm) | set |
    | --- | --- | --- | --- | --- | --- | --- |
    | vase_blue | slim, nearly cylindrical | 200 mm tall, r 17-34 mm (band r 33-34, tilt 1-2 deg) | 0.45 | 1.0-6.0 | 10 | train, eval |
    | vase_white | bulbous, band over the belly | 170 mm, r 20-62 mm (band r 60-62, tilt -13..10 deg) | 0.50 | 1.5-8.0 | 12 | train, eval |
    | vase_green | conical, widening upward | 160 mm, r 30-58 mm (band r 40-45, tilt 10 deg) | 0.55 | 2.0-9.0 | 14 | train, eval |
    | vase_red | waisted, band over the waist | 180 mm, r 36-50 mm (band r 36-38, tilt -11..11 deg) | 0.50 | 1.5-7.0 | 12 | train, eval |
    | plate | porcelain charger plate, flat | r 100 mm, 14 mm thick | 0.40 | 2.0-10.0 | 12 | train |
    | whiteboard | upright dry-erase board | 200 x 140 x 12 mm | 0.30 | 1.0-6.0 | 8 | train |

    Marked band: vases 50 degrees of azimuth (facing the robot) x 30 mm of height; plate and board
    60 x 30 mm. Vase collision geometry: convex pieces of the revolved profile (one piece per
    stretch where the profile is concave, 5 mm frustum bands where it is convex, overlapping with
    recessed ends), so the sponge meets the true profile within 0.1 mm; visual meshes built with
    trimesh. Tool masses: handle 45 g, sponge head (in its holder) 30 g.
    """

    name = "wipe"
    Config = WipeConfig
    objects: ClassVar[dict[str, dict]] = {
        k: {
            "kind": o.description,
            "friction": o.friction,
            "force_band": o.force_band,
            "erase_length_m": o.erase_length_m,
        }
        for k, o in OBJECTS.items()
    }
    train_objects = TRAIN_OBJECTS
    eval_objects = EVAL_OBJECTS
    max_episode_steps = 1500
    privileged_layout = PRIVILEGED
    # Object pose, kind and profile, the band, the sponge in the hand; not the force band, ink,
    # erased fraction or pressing force.
    observable_fields = (
        "object_pos",
        "object_yaw",
        "kind",
        "band",
        "profile_z0",
        "profile_dz",
        "profile_radii",
        "tool_offset",
    )
    perturbation_body = "wipe/object"
    # The arm's set-points ramp over each control step: a step change every 1/60 s jerks the
    # friction-held tool and costs the solver extra Newton iterations (README, "Set-point ramp").
    setpoint_interpolation = "linear"

    def __init__(self, config):
        super().__init__(config)
        self.obj: WipeObject = OBJECTS[config.object]

    # -- scene ---------------------------------------------------------------------------------
    def build(self, spec, scene):
        o = self.obj
        body = spec.worldbody.add_body(name="wipe/object", pos=[0.1, 0, 0], mocap=True)
        surf = dict(
            contype=0,
            conaffinity=Collision.TASK | Collision.PAD | Collision.LINK | Collision.ARM,
            friction=[o.friction, 0.005, 0.0001],
        )
        fp = o.footprint_m
        body.add_geom(
            name="wipe/pedestal",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[fp, fp, PEDESTAL_HALF_Z],
            pos=[0, 0, -PEDESTAL_HALF_Z],
            rgba=[0.45, 0.43, 0.4, 1],
            **surf,
        )
        self._surface_geom_names = []
        if o.kind == KIND_VASE:
            for k, (verts, faces) in enumerate(o.collision_pieces()):
                mesh = spec.add_mesh(
                    name=f"wipe/band{k}",
                    uservert=verts.ravel().tolist(),
                    userface=faces.ravel().tolist(),
                )
                del mesh
                name = f"wipe/band{k}_geom"
                body.add_geom(
                    name=name,
                    type=mujoco.mjtGeom.mjGEOM_MESH,
                    meshname=f"wipe/band{k}",
                    group=3,
                    rgba=[1, 1, 1, 0.2],
                    **surf,
                )
                self._surface_geom_names.append(name)
        elif o.kind == KIND_PLATE:
            m = o.visual_mesh()
            spec.add_mesh(
                name="wipe/plate",
                uservert=m.vertices.ravel().tolist(),
                userface=m.faces.ravel().tolist(),
            )
            body.add_geom(
                name="wipe/plate_geom",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname="wipe/plate",
                rgba=list(o.rgba),
                **surf,
            )
            self._surface_geom_names.append("wipe/plate_geom")
        else:
            hx, hy, hz, lift = o.size
            body.add_geom(
                name="wipe/board_geom",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[hx, hy, hz],
                pos=[0, 0, lift + hz],
                rgba=list(o.rgba),
                **surf,
            )
            self._surface_geom_names.append("wipe/board_geom")
            for side in (-1, 1):
                body.add_geom(
                    name=f"wipe/board_leg{side + 1}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.02, 0.006, lift / 2 + 0.005],
                    pos=[0.01, side * (hy - 0.02), lift / 2],
                    rgba=[0.3, 0.3, 0.32, 1],
                    **surf,
                )
            body.add_geom(
                name="wipe/board_frame",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[hx + 0.002, hy + 0.004, hz + 0.004],
                pos=[0.003, 0, lift + hz],
                rgba=[0.5, 0.5, 0.52, 1],
                contype=0,
                conaffinity=0,
                group=1,
            )
        if o.kind == KIND_VASE:
            add_visual_mesh(spec, body, "wipe/vase_visual", o.visual_mesh(), o.rgba)

        # Mark cells, and the ink as the cameras see it: one texture of the cells on a mesh over
        # the band, 0.4 mm proud of the surface (one draw call; see _update_ink_texture).
        u = np.linspace(*o.u_range, GRID_U)
        v = np.linspace(*o.v_range, GRID_V)
        uu, vv = np.meshgrid(u, v, indexing="ij")
        self.cell_pos, self.cell_normal, _ = o.surface(uu.ravel(), vv.ravel())
        spec.add_texture(
            name="wipe/ink",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=GRID_U + 2,
            height=GRID_V + 2,
            nchannel=3,
        ).data = np.zeros((GRID_V + 2) * (GRID_U + 2) * 3, np.uint8).tobytes()
        spec.add_material(name="wipe/ink", textures=["", "wipe/ink"])
        vert, face, uv = _ink_band_mesh(o)
        spec.add_mesh(
            name="wipe/ink_band",
            uservert=vert.ravel().tolist(),
            userface=face.ravel().tolist(),
            usertexcoord=uv.ravel().tolist(),
            inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,  # flat on the plate and board
        )
        # On its own child body: a body without collidable geoms is left out of the broad phase.
        body.add_body(name="wipe/marks").add_geom(
            name="wipe/ink_band",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname="wipe/ink_band",
            material="wipe/ink",
            rgba=[1, 1, 1, 1],
            contype=0,
            conaffinity=0,
            group=1,
            mass=0,
        )

        # The tool, free: held only by the pads' friction. The sponge head is a child body on a
        # sprung slide joint along the approach axis (its compression), so the sponge's stiffness is
        # a real 1500 N/m whatever the arm's reflected inertia; its contact with the object is
        # stiff. (Shear compliance was tried: with the sponge's friction it stick-slips.)
        tactile = scene.tactile_spec
        handle_hx = HANDLE_COVER * tactile.size_m[1] / 2
        tool = spec.worldbody.add_body(name="wipe/tool", pos=[0, 0, 0.3])
        tool.add_freejoint(name="wipe/tool_free")
        # The handle meets the pads only through the explicit pairs below (not the bit masks).
        tool.add_geom(
            name="wipe/handle",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[handle_hx, TOOL_THICKNESS_M / 2, HANDLE_HALF_Z],
            pos=[0, 0, HANDLE_CENTER_Z],
            mass=HANDLE_MASS_KG,
            rgba=[0.25, 0.3, 0.6, 1],
            contype=Collision.TASK,
            conaffinity=Collision.OBJECT | Collision.LINK,
            friction=[0.9, 0.01, 0.0001],
        )
        sponge = tool.add_body(name="wipe/sponge", pos=[0, 0, HEAD_CENTER_Z])
        j = sponge.add_joint(
            name="wipe/sponge_joint",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, 0, 1],
            range=[-SPONGE_TRAVEL_M, 0.001],  # rests at 0, clear of its limit
            stiffness=SPONGE_STIFFNESS,
            damping=SPONGE_DAMPING,
            armature=0.001,
        )
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        # Tilt about the face centre: foam compressing more under one edge lets the face lie flush
        # on the surface (rotational stiffness of the compression spring over the face,
        # k (face extent)^2 / 12), instead of pressing on a rigid edge.
        tilt = np.degrees(SPONGE_TILT_RAD) if spec.compiler.degree else SPONGE_TILT_RAD
        for axis, name, extent in (
            ([1, 0, 0], "tilt_x", 2 * HEAD_HALF[1]),
            ([0, 1, 0], "tilt_y", 2 * HEAD_HALF[0]),
        ):
            j = sponge.add_joint(
                name=f"wipe/sponge_{name}",
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=axis,
                pos=[0, 0, HEAD_HALF[2]],
                range=[-tilt, tilt],
                stiffness=SPONGE_STIFFNESS * extent**2 / 12,
                damping=SPONGE_TILT_DAMPING,
                armature=1e-6,
            )
            j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        sponge.add_geom(
            name="wipe/head",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=HEAD_HALF.tolist(),
            mass=HEAD_MASS_KG,
            rgba=[0.95, 0.8, 0.25, 1],
            contype=Collision.OBJECT | Collision.TASK,
            conaffinity=Collision.OBJECT,
            condim=3,
            friction=[o.friction, 0.005, 0.0001],
            priority=2,
            solref=[0.004, 1.0],
            solimp=[0.95, 0.99, 0.001, 0.5, 2.0],
        )
        # Pad-handle contacts with a stiffer friction reference against creep (README, "grasp").
        held_tool.add_grip_pairs(spec, scene, "wipe/tool", "wipe/handle", GRIP)

    def bind(self, model, scene):
        self.obj_body = model.body("wipe/object").id
        self.mocap = int(model.body_mocapid[self.obj_body])
        self.tool_body = model.body("wipe/tool").id
        self.tool_qadr, self.tool_dadr = held_tool.free_joint(model, "wipe/tool_free")
        self.head_geom = model.geom("wipe/head").id
        sj = model.joint("wipe/sponge_joint").id
        self.sponge_qadr = int(model.jnt_qposadr[sj])
        self.sponge_dadr = int(model.jnt_dofadr[sj])
        self.surface_geoms = np.array(
            [model.geom(n).id for n in self._surface_geom_names] + [model.geom("wipe/pedestal").id]
        )
        self._is_surface = np.zeros(model.ngeom, bool)
        self._is_surface[self.surface_geoms] = True
        self._is_head = np.zeros(model.ngeom, bool)
        self._is_head[self.head_geom] = True
        self.ink_texture = model.texture("wipe/ink").id
        adr = int(model.tex_adr[self.ink_texture])
        self._ink_texels = model.tex_data[adr : adr + (GRID_V + 2) * (GRID_U + 2) * 3].reshape(
            GRID_V + 2, GRID_U + 2, 3
        )
        self.tcp_site = model.site(scene.gripper.tcp_site).id
        self.ink = InkLayer(self.cell_pos, self.obj.erase_length_m, self.obj.force_band)
        self._obj_rgb = np.array(self.obj.rgba[:3])
        self._ink_texels[...] = np.rint(255.0 * self._obj_rgb).astype(np.uint8)  # the border
        self._priv_static = self._static_privileged()
        v_index = np.tile(np.arange(GRID_V), GRID_U)  # cells are u-major
        self._halves = (
            v_index < GRID_V // 2,
            v_index >= GRID_V // 2,
            np.ones(GRID_U * GRID_V, bool),
        )
        self.pad_sites = [model.site(n).id for n in scene.gripper.pad_sites]
        self.grip = scene.embodiment.gripper_config
        self.watch = held_tool.GripWatch(DROP)

    # -- episode -------------------------------------------------------------------------------
    def _band_centre(self):
        o = self.obj
        return 0.5 * sum(o.u_range), 0.5 * sum(o.v_range)

    def initial_tcp(self, rng):
        o, c = self.obj, self.config
        r = c.placement_range_m
        xy = rng.uniform(-r, r, 2)
        yaw = float(rng.uniform(-c.yaw_range_rad, c.yaw_range_rad))
        if c.height_offset is None:
            height = RISER_M + float(rng.uniform(*TRAIN_HEIGHT_RANGE))
        else:
            height = RISER_M + float(c.height_offset)
        uc, vc = self._band_centre()
        p, n, t = (a[()] for a in o.surface(uc, vc))
        if o.kind == KIND_PLATE:
            base = np.array([FRONT_X_M + 0.03 + xy[0], xy[1], height])
        else:
            # Put the band centre's surface point at x = FRONT_X_M.
            base = np.array([FRONT_X_M - p[0] + xy[0], xy[1], height])
        self._base = base
        self._yaw = yaw
        rot = held_tool.yaw_mat(yaw)
        # Start facing the band's first corner (u_lo, lower quarter), tool held, 45 mm off.
        u0 = o.u_range[0]
        v0 = o.v_range[0] + 0.25 * (o.v_range[1] - o.v_range[0])
        p, n, t = (a[()] for a in o.surface(u0, v0))
        n_w, t_w = rot @ n, rot @ t
        pos = base + rot @ p + n_w * (FACE_OFFSET_M + START_STANDOFF_M)
        mat = tcp_frame(n_w, t_w, o.kind)
        g = self.grip
        touching = held_tool.gripper_width(TOOL_THICKNESS_M, g) - held_tool.gripper_width(0.0006, g)
        squeezed = max(0.0, held_tool.gripper_width(TOOL_THICKNESS_M - 2 * GRIP_SQUEEZE_M, g))
        return TcpStart(pos, mat, squeezed, finger_width=touching)

    def initialize_episode(self, model, data, rng, scene):
        data.mocap_pos[self.mocap] = self._base
        yaw = self._yaw
        data.mocap_quat[self.mocap] = held_tool.yaw_quat(yaw)
        held_tool.place_in_hand(data, self.tool_qadr, self.tool_dadr, self.tcp_site)
        data.qpos[self.sponge_qadr : self.sponge_qadr + 3] = 0.0
        data.qvel[self.sponge_dadr : self.sponge_dadr + 3] = 0.0
        mujoco.mj_forward(model, data)
        self.ink.reset(scribble(GRID_U, GRID_V, rng))
        self._half_masks = np.array([self.ink.marked & h for h in self._halves], float)
        self._marked_counts = self._half_masks.sum(axis=1)
        self._excess = 0
        self.watch.reset()
        self._fail = ""
        self._grasp_ref = None
        self._force = 0.0
        self._contact_force = 0.0
        self._touch_age = TOUCH_MEMORY_STEPS
        self._compression = 0.0
        self._peak_force = 0.0
        self._surface_contact = False
        self._surface_steps = 0
        self._slip = np.zeros(3)
        self._max_slip = 0.0
        self._slip_angle = 0.0
        self._rel_pos = np.zeros(3)
        self._step_count = 0
        self._ink_dirty = False
        self._update_ink_texture(scene)

    # -- per step --------------------------------------------------------------------------------
    def surface_force(self, data, contacts) -> float:
        """Contact force (N) of the sponge head on the object at this instant: the contact normal
        forces, projected on the sponge face's normal (so a head wedged between two flanks of a
        waist counts what it presses, not the flanks' squeeze)."""
        idx, _ = contacts.between(self._is_head, self._is_surface)
        if idx.size == 0:
            return 0.0
        axis = data.geom_xmat[self.head_geom].reshape(3, 3)[:, 2]
        normals = contacts.frame[idx, 0]
        return float(np.sum(contacts.force[idx, 0] * np.abs(normals @ axis)))

    def _tool_in_hand(self, data):
        """Tool pose relative to the pads: position from the mid-point of the two pad surfaces
        (which moves when the finger servos yield together), orientation in the TCP frame."""
        mid = 0.5 * (data.site_xpos[self.pad_sites[0]] + data.site_xpos[self.pad_sites[1]])
        tcp_mat = data.site_xmat[self.tcp_site].reshape(3, 3)
        rel_pos = tcp_mat.T @ (data.xpos[self.tool_body] - mid)
        rel_mat = tcp_mat.T @ data.xmat[self.tool_body].reshape(3, 3)
        return rel_pos, rel_mat

    def after_step(self, model, data, scene):
        contact_force = self.surface_force(data, scene.contacts)
        self._contact_force = contact_force
        self._touch_age = 0 if contact_force > 0.0 else self._touch_age + 1
        # The pressing force is the sponge's spring force k * compression while the head touches
        # the object (it touched within the last few steps): the contact force of the control
        # step's last substep alone is an instant's sample of a contact that bounces on the foam
        # (it changes by 5 % of its mean from step to step, 18 % without the set-point ramp)
        # while the compression, which integrates it, is steady.
        self._compression = max(0.0, -float(data.qpos[self.sponge_qadr]))
        touching = self._touch_age < TOUCH_MEMORY_STEPS
        force = SPONGE_STIFFNESS * self._compression if touching else 0.0
        self._force = force
        self._peak_force = max(self._peak_force, force)
        q = None  # the cells in the head frame matter only while the sponge presses
        if force > 0.0:
            q = self.ink.cells_in_head(
                data.xpos[self.obj_body],
                data.xmat[self.obj_body].reshape(3, 3),
                data.geom_xpos[self.head_geom],
                data.geom_xmat[self.head_geom].reshape(3, 3),
            )
        self.ink.step(q, HEAD_HALF, force, self._compression)
        self._surface_contact = force > 0.05
        self._surface_steps += int(self._surface_contact)
        self._excess = self._excess + 1 if force > self.obj.force_band[1] else 0
        if not self._fail and self._excess >= EXCESS_STEPS:
            self._fail = "excess_force"
        # Grasp: slip relative to the settled grasp, and whether any pad still holds the tool.
        rel_pos, rel_mat = self._tool_in_hand(data)
        self._rel_pos = rel_pos
        if self._grasp_ref is not None:
            ref_pos, ref_mat = self._grasp_ref
            self._slip = rel_pos - ref_pos
            c = (float(np.vdot(ref_mat, rel_mat)) - 1.0) / 2.0  # vdot = trace(ref^T rel)
            self._slip_angle = math.acos(min(1.0, max(-1.0, c)))
        lost = self.watch.update(
            scene.sensor.pads, self.tool_body, _norm3(self._slip), self._slip_angle, _norm3(rel_pos)
        )
        self._fail = self._fail or lost
        # The ink texture is only looked at by the cameras (15 Hz): refresh it at most every 4th
        # step.
        self._ink_dirty |= self.ink.last_erased > 0.0
        self._step_count += 1
        if self._ink_dirty and self._step_count % 4 == 0:
            self._update_ink_texture(scene)
            self._ink_dirty = False

    def _update_ink_texture(self, scene):
        """One texel per mark cell (inside the border of the object's colour written at bind): ink
        colour where a cell is marked, blended toward the object's colour as it is wiped off (a
        half-inked cell looks fully marked)."""
        ink = self.ink.ink
        k = np.where(self.ink.marked & (ink > 0.02), np.clip(ink * 2.0, 0.0, 1.0), 0.0)
        rgb = k[:, None] * INK_RGB + (1.0 - k[:, None]) * self._obj_rgb
        texels = np.rint(255.0 * rgb).astype(np.uint8).reshape(GRID_U, GRID_V, 3)
        self._ink_texels[1:-1, 1:-1] = texels.transpose(1, 0, 2)  # rows along v, columns along u
        scene.changed_textures.add(self.ink_texture)

    def interaction_contact(self, model, data, scene):
        """Sponge on the object: the pads hold the eraser throughout, so that is the contact."""
        return bool(self._surface_contact)

    def after_sensing(self, model, data, scene):
        if self._grasp_ref is None:  # at reset, after the env's settle steps
            self._grasp_ref = self._tool_in_hand(data)
        self._max_slip = max(self._max_slip, _norm3(self._slip))

    def episode_stats(self):
        return {
            "peak_surface_force_n": self._peak_force,
            "max_tool_slip_mm": self._max_slip * 1e3,
            "ink_removed": self.ink.ink_removed,
        }

    def evaluate(self, model, data, scene):
        frac = self.ink.erased_fraction
        return Evaluation(
            success=bool(frac >= self.config.success_fraction and not self._fail),
            fail=self._fail,
            progress=frac,
            extra={
                "erased_fraction": frac,
                "ink_removed": self.ink.ink_removed,
                "surface_force": self._force,
                "contact_force": self._contact_force,
                "peak_surface_force": self._peak_force,
                "surface_contact": float(self._surface_contact),
                "surface_contact_steps": float(self._surface_steps),
                "patch_cells": float(self.ink.patch.sum()),
                "sponge_compression_mm": self._compression * 1e3,
                "tool_slip_mm": _norm3(self._slip) * 1e3,
            },
        )

    def stages(self, model, data, scene, evaluation):
        """Sponge to the nearest ink left; pressing the surface inside the force band (half
        outside it); the eraser still between the pads."""
        sponge = data.geom_xpos[self.head_geom]
        obj_mat = data.xmat[self.obj_body].reshape(3, 3)
        return Stages(
            reach_m=self.ink.distance_to_ink(data.xpos[self.obj_body], obj_mat, sponge),
            touch=band_touch(self._force > 0.0, self._force, self.obj.force_band),
            grasp=self.watch.hold(scene.sensor.pads, self.tool_body),
        )

    def reward(self, model, data, scene, evaluation):
        """Penalties growing with overload and with the tool's slip in the grasp, and the success
        bonus (the env adds the staged terms and its deformation and failure terms)."""
        hi = self.obj.force_band[1]
        return {
            "excess_force": -0.05 * max(0.0, self._force - hi) / hi,
            "tool_slip": -0.2 * _norm3(self._slip) / DROP.slip_m,
            "success": SUCCESS_BONUS * float(evaluation.success),
        }

    def _static_privileged(self) -> np.ndarray:
        """The fields fixed for the episode; ``privileged`` fills in the rest every step."""
        o = self.obj
        z, r = o.profile_samples()
        zero3 = np.zeros(3)
        return PRIVILEGED.pack(
            object_pos=zero3,
            object_yaw=0.0,
            kind=np.eye(3)[o.kind],
            band=[*o.u_range, *o.v_range],
            profile_z0=z[0],
            profile_dz=z[1] - z[0],
            profile_radii=r,
            force_band=o.force_band,
            erased=0.0,
            ink=zero3,
            tool_offset=zero3,
            force=0.0,
            erase_length=o.erase_length_m,
            success_fraction=self.config.success_fraction,
        )

    def privileged(self, model, data):
        out = self._priv_static.copy()
        at = PRIVILEGED.slice
        out[at("object_pos")] = data.xpos[self.obj_body]
        xm = data.xmat[self.obj_body]
        out[at("object_yaw")] = np.arctan2(xm[3], xm[0])
        out[at("erased")] = self.ink.erased_fraction
        left = self._half_masks @ self.ink.ink
        out[at("ink")] = np.divide(
            left, self._marked_counts, out=np.zeros(3), where=self._marked_counts > 0
        )
        out[at("tool_offset")] = self._rel_pos
        out[at("force")] = self._force
        return out

    def expert(self):
        from vtbench.tasks.wipe.expert import WipeExpert

        return WipeExpert()
