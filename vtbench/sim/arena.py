"""The arena every task shares: a table top at z = 0, lights and the third-person camera.

Composed with MuJoCo's MjSpec. The world frame has its origin on the table top at the centre of the
workspace; +x points away from the robot base, +z up. Shadows are off (MuJoCo's default 4096 shadow
map makes software rendering about 30x slower), round primitives are tessellated coarser than
MuJoCo's default, and the offscreen buffer fits 640 x 480 frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vtbench.core.errors import unknown_name
from vtbench.sim.held_tool import Collision

TABLE_HALF_SIZE = (0.6, 0.6, 0.025)


SETPOINT_INTERPOLATIONS = ("hold", "linear")


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics rates. 60 Hz control with 10 substeps of 1/600 s (600 Hz physics).

    ``setpoint_interpolation`` is how the actuators' set-points (``data.ctrl``) move between two
    control steps. ``"hold"`` (zero-order hold): the new set-points apply from the first substep,
    so the servos see a step every 1/60 s. ``"linear"`` (first-order hold): they ramp from the
    previous control step's values to the new ones over the substeps, reaching them on the last,
    as an arm controller interpolates a 60 Hz command stream for its kHz servo loop. The ramp
    spares the servos and a friction-held tool the per-step force pulse, and the constraint solver
    the extra Newton iterations that follow each step change; it delays each command by half a
    control step, which a task's expert has to be tuned for (hence a per-task choice:
    ``Task.setpoint_interpolation``).
    """

    control_hz: float = 60.0
    substeps: int = 10
    integrator: int = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    cone: int = int(mujoco.mjtCone.mjCONE_ELLIPTIC)
    impratio: float = 10.0  # stiffer friction: grasped tools do not creep
    setpoint_interpolation: str = "hold"

    def __post_init__(self) -> None:
        if self.setpoint_interpolation not in SETPOINT_INTERPOLATIONS:
            raise unknown_name(
                "setpoint_interpolation", self.setpoint_interpolation, SETPOINT_INTERPOLATIONS
            )

    @property
    def timestep(self) -> float:
        return 1.0 / (self.control_hz * self.substeps)


def new_arena(physics: PhysicsConfig = PhysicsConfig()) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "vtbench"
    spec.option.timestep = physics.timestep
    spec.option.integrator = physics.integrator
    spec.option.cone = physics.cone
    spec.option.impratio = physics.impratio
    spec.option.noslip_iterations = 0
    spec.visual.quality.shadowsize = 0
    # Round primitives (capsules, cylinders, spheres) tessellated at 16 x 8 instead of MuJoCo's
    # 28 x 16: still smooth at the 96-224 px the cameras render, and a third of the triangles, which
    # is what software rendering pays for (a peel scene of 30 capsules: 15 -> 6 ms per frame).
    spec.visual.quality.numslices = 16
    spec.visual.quality.numstacks = 8
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.stat.center = [0, 0, 0.1]
    spec.stat.extent = 0.6

    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=256,
        height=256,
        rgb1=[0.42, 0.36, 0.3],
        rgb2=[0.38, 0.32, 0.27],
    )
    spec.add_material(name="table", textures=["", "grid"], texrepeat=[8, 8])
    world = spec.worldbody
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(TABLE_HALF_SIZE),
        pos=[0, 0, -TABLE_HALF_SIZE[2]],
        material="table",
        contype=Collision.OBJECT,
        conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK,
        friction=[0.8, 0.005, 0.0001],
    )
    world.add_light(name="key", pos=[0.3, -0.3, 1.2], dir=[-0.25, 0.25, -1], diffuse=[0.6] * 3)
    world.add_camera(
        name="third_cam",
        pos=[0.55, -0.45, 0.45],
        xyaxes=look_at([0.55, -0.45, 0.45], [0, 0, 0.05]),
        fovy=50,
    )
    return spec


def add_visual_mesh(spec: mujoco.MjSpec, body, name: str, mesh, rgba) -> None:
    """Adds a mesh that the cameras see and physics ignores (no contacts, no mass) to ``body``.

    ``mesh`` is anything with ``vertices`` (n, 3) and ``faces`` (m, 3), e.g. a ``trimesh.Trimesh``:
    the smooth surface a task shows while it collides with simpler pieces (kept in group 3, which
    the cameras do not draw).
    """
    spec.add_mesh(
        name=name,
        uservert=np.asarray(mesh.vertices, float).ravel().tolist(),
        userface=np.asarray(mesh.faces, int).ravel().tolist(),
    )
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=name,
        rgba=list(rgba),
        contype=0,
        conaffinity=0,
        group=1,
        mass=0,
    )


def look_at(pos, target, up=(0.0, 0.0, 1.0)) -> list[float]:
    """``xyaxes`` of a camera at ``pos`` looking at ``target`` (MuJoCo cameras look along -z)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    x = np.cross(forward, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    return [*x.tolist(), *y.tolist()]


_SENSOR_BIT = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
_INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


def physics_step(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    substeps: int,
    ctrl_from: np.ndarray | None = None,
) -> bool:
    """Runs one control step of physics; False if the simulation went unstable.

    ``ctrl_from``: the previous control step's set-points. Given, ``data.ctrl`` ramps linearly
    from them to its current values over the substeps (``PhysicsConfig.setpoint_interpolation``
    "linear"); None holds ``data.ctrl`` for the whole step. Either way ``data.ctrl`` ends equal to
    the new set-points.

    Sensors (the native tactile footprint is the expensive one) are computed on the last substep
    only: at 600 Hz physics and 60 Hz control that is a tenth of the sensor cost.
    """
    model.opt.disableflags |= _SENSOR_BIT
    if ctrl_from is None:
        for _ in range(substeps - 1):
            mujoco.mj_step(model, data)
    else:
        target = data.ctrl.copy()
        delta = target - ctrl_from
        for k in range(1, substeps):
            np.multiply(delta, k / substeps, out=data.ctrl)
            data.ctrl += ctrl_from
            mujoco.mj_step(model, data)
        data.ctrl[:] = target
    model.opt.disableflags &= ~_SENSOR_BIT
    mujoco.mj_step(model, data)
    # MuJoCo resets the state itself when it meets a NaN/huge qpos, qvel or qacc; its warning
    # counters (cleared by mj_resetData at episode reset) are what tells us it happened.
    bad = any(data.warning[w].number > 0 for w in _INSTABILITY_WARNINGS)
    return not bad and bool(np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all())
