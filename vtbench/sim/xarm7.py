"""A UFACTORY xArm 7 built with MjSpec from the manufacturer's kinematic and inertial parameters.

Kinematics follow UFACTORY's *Kinematic and Dynamic Parameters of xArm 7* (modified, i.e. Craig,
Denavit-Hartenberg table). Row ``i`` gives the transform from link frame ``i-1`` to link frame ``i``
as ``Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)``:

====== ============ ========== ========
joint  alpha (rad)  a (mm)     d (mm)
====== ============ ========== ========
1      0            0          267
2      -pi/2        0          0
3      pi/2         0          293
4      pi/2         52.5       0
5      pi/2         77.5       342.5
6      pi/2         0          0
7      -pi/2        76         97
====== ============ ========== ========

All theta offsets are zero. At the zero posture the upper arm stands vertical, the forearm hangs
folded back down beside it and the flange points straight down at (206, 0, 120.5) mm from the base:
the xArm's mechanical zero. Each MuJoCo link body *is* the modified-DH frame of its joint: the hinge
sits at the body origin about the body's +z. Frame 7 lies on the tool flange face with +z pointing
out of the flange; that body is returned as the flange body and carries the ``<prefix>flange`` site.

Joint ranges are the published ones: J1, J3, J5, J7 +-360 deg; J2 -118..120 deg; J4 -11..225 deg;
J6 -97..180 deg. Link masses, centres of mass and inertia tensors are UFACTORY's published values
for the xArm 7 (model 3, expressed in the same link frames). Collision/visual shapes are capsules
and cylinders sized after the arm's housings; no meshes are used.

Drive: one position servo per joint (``ctrlrange`` = joint range, torque limited to the published
rated joint torques 50/50/30/30/30/20/20 N m), light passive joint damping and rotor armature. The
arm links have ``gravcomp = 1``: a real xArm runs model-based gravity compensation in its joint
controllers, so the servos only carry the payload (gripper and grasped object), not the arm itself.
All of this suits the ``implicitfast`` integrator (joint damping and the servos' velocity gains are
integrated implicitly).

Collisions (:class:`vtbench.sim.held_tool.Collision`): arm geoms use ``contype = ARM`` and
``conaffinity = OBJECT``. Links never collide with each other (no shared bit between contype and
conaffinity), but they do collide with the table and objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vtbench.sim.held_tool import Collision

NUM_JOINTS = 7

# Modified DH rows (alpha_{i-1} [rad], a_{i-1} [m], d_i [m]) for joints 1..7.
MDH: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.267),
    (-np.pi / 2, 0.0, 0.0),
    (np.pi / 2, 0.0, 0.293),
    (np.pi / 2, 0.0525, 0.0),
    (np.pi / 2, 0.0775, 0.3425),
    (np.pi / 2, 0.0, 0.0),
    (-np.pi / 2, 0.076, 0.097),
)

# Published joint ranges [deg].
JOINT_RANGE_DEG: tuple[tuple[float, float], ...] = (
    (-360.0, 360.0),
    (-118.0, 120.0),
    (-360.0, 360.0),
    (-11.0, 225.0),
    (-360.0, 360.0),
    (-97.0, 180.0),
    (-360.0, 360.0),
)
JOINT_RANGE = np.deg2rad(np.array(JOINT_RANGE_DEG))

# Published rated joint torques [N m], used as actuator force limits.
JOINT_TORQUE = (50.0, 50.0, 30.0, 30.0, 30.0, 20.0, 20.0)

# Rotor inertia reflected through the harmonic drives [kg m^2] (plausible values, not published).
ARMATURE = (0.10, 0.10, 0.05, 0.05, 0.03, 0.02, 0.02)

# Published link inertials in the link (modified-DH) frames: mass [kg], centre of mass [m] and the
# inertia tensor about the centre of mass [kg m^2] as (ixx, iyy, izz, ixy, ixz, iyz).
LINK_INERTIALS: tuple[tuple[float, tuple[float, ...], tuple[float, ...]], ...] = (
    (
        2.382,
        (-0.0002, 0.02905, -0.01233),
        (0.0056905, 0.0049566, 0.003316654, -1.579e-05, 5.125e-06, -0.000873378),
    ),
    (
        1.869,
        (0.00022, -0.12856, 0.01735),
        (0.0095989, 0.00382472, 0.007565669, 1.541e-06, 5.56e-06, -0.00317156),
    ),
    (
        1.6383,
        (0.0466, -0.02463, -0.00768),
        (0.00310955, 0.00264483, 0.0026624, 0.00030837, -0.00058453, 0.000338893),
    ),
    (
        1.7269,
        (0.07047, -0.11575, 0.012),
        (0.005889, 0.00359703, 0.00543244, 0.00137112, 0.00088143, -0.001762155),
    ),
    (
        1.3203,
        (-0.00032, 0.01604, -0.026),
        (0.00534665, 0.0049779, 0.0013624, 1.5117e-05, -3.69e-07, -0.00022132),
    ),
    (
        1.325,
        (0.06469, 0.03278, 0.02141),
        (0.0014745, 0.0019037, 0.0023652, -0.000488, 0.0002953, 0.00014749),
    ),
    (0.17, (0.0, -0.00677, -0.01098), (9.3e-05, 5.87e-05, 0.000132, 0.0, 0.0, -3.6e-06)),
)

_ONE_DOF_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
_CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER

# Shapes per link, in that link's frame: (type, radius, fromto). Cylinders along a joint axis mark
# the joint housings; capsules are the link tubes.
LINK_SHAPES: tuple[tuple[tuple[int, float, tuple[float, ...]], ...], ...] = (
    # link1: shoulder column rising from the base to the J2 housing.
    ((_CAPSULE, 0.055, (0.0, 0.0, -0.13, 0.0, 0.0, -0.02)),),
    # link2: J2 housing (axis = local z) and upper arm down local -y to J3.
    (
        (_CYLINDER, 0.055, (0.0, 0.0, -0.06, 0.0, 0.0, 0.06)),
        (_CAPSULE, 0.045, (0.0, -0.05, 0.0, 0.0, -0.2, 0.0)),
    ),
    # link3: J3 module rising to the elbow offset, J4 housing (axis = local -y) at a=52.5 mm.
    (
        (_CAPSULE, 0.045, (0.0, 0.0, -0.09, 0.0, 0.0, -0.02)),
        (_CYLINDER, 0.05, (0.0525, 0.05, 0.0, 0.0525, -0.05, 0.0)),
    ),
    # link4: forearm from the elbow to the J5 module.
    (
        (_CAPSULE, 0.042, (0.0, 0.0, 0.0, 0.0775, -0.06, 0.0)),
        (_CAPSULE, 0.042, (0.0775, -0.06, 0.0, 0.0775, -0.24, 0.0)),
    ),
    # link5: J5 module along the forearm axis (local z), ending at the J6 housing.
    ((_CAPSULE, 0.042, (0.0, 0.0, -0.09, 0.0, 0.0, -0.03)),),
    # link6: J6 housing (axis = local z) and the wrist elbow carrying the J7 module (local +y).
    (
        (_CYLINDER, 0.045, (0.0, 0.0, -0.05, 0.0, 0.0, 0.05)),
        (_CAPSULE, 0.04, (0.03, 0.0, 0.0, 0.076, 0.0, 0.0)),
        (_CYLINDER, 0.04, (0.076, 0.0, 0.0, 0.076, 0.08, 0.0)),
    ),
    # link7: the tool flange disc, its face at the frame origin.
    ((_CYLINDER, 0.038, (0.0, 0.0, -0.017, 0.0, 0.0, 0.0)),),
)


@dataclass(frozen=True)
class Xarm7Config:
    """Placement, home posture and servo tuning of the xArm 7 (SI units, radians)."""

    base_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Flange pointing straight down, 0.35 m in front of the base (+x) and 0.25 m above it (flange
    # frame axes: x = base +x, y = base -y, z = base -z), elbow up, J1/J3/J5/J7 at zero. Planar in
    # the base x-z plane, so J6 = J4 - J2 keeps the flange vertical. J2 = -10.5 deg, J4 = 28.5 deg,
    # J6 = 38.9 deg: inside their ranges with room for the workspace around it.
    home_qpos: tuple[float, ...] = (0.0, -0.182554, 0.0, 0.497173, 0.0, 0.679727, 0.0)
    kp: float = 2000.0  # position-servo stiffness [N m / rad], every joint
    damping: float = 2.0  # passive joint damping [N m s / rad], every joint
    # Servo velocity gain as a damping ratio; MuJoCo turns it into kv per joint from the joint-space
    # inertia at the zero posture. Kept in the actuator so it does not cap joint speed the way large
    # passive damping would (the torque limit divided by the damping is the top speed).
    dampratio: float = 1.0
    armature: tuple[float, ...] = ARMATURE
    rgba: tuple[float, float, float, float] = (0.92, 0.92, 0.92, 1.0)


def build_xarm7(
    spec: mujoco.MjSpec,
    parent: mujoco.MjsBody,
    config: Xarm7Config = Xarm7Config(),
    prefix: str = "xarm7/",
) -> str:
    """Adds the arm under ``parent`` and returns the name of the flange body.

    Creates the fixed base ``<prefix>link_base`` at ``config.base_pos`` in ``parent``, the links
    ``<prefix>link1`` .. ``<prefix>link7``, hinge joints ``<prefix>joint1`` .. ``joint7`` with the
    published ranges, and position actuators ``<prefix>act1`` .. ``act7`` with ``ctrlrange`` equal
    to the joint range. The returned flange body (``<prefix>link7``) has its origin on the tool
    flange face and its +z axis pointing out of the flange; attach a gripper to it. A site
    ``<prefix>flange`` marks the flange origin. The arm links have ``gravcomp = 1`` (the real xArm
    compensates its own weight in the joint controllers); bodies the caller attaches to the flange
    keep whatever gravcomp they are given.
    """
    if len(config.home_qpos) != NUM_JOINTS:
        raise ValueError(f"home_qpos needs {NUM_JOINTS} values, got {len(config.home_qpos)}")
    if len(config.armature) != NUM_JOINTS:
        raise ValueError(f"armature needs {NUM_JOINTS} values, got {len(config.armature)}")
    if config.kp <= 0 or config.damping < 0 or config.dampratio < 0:
        raise ValueError(
            "need kp > 0, damping >= 0 and dampratio >= 0, got "
            f"kp={config.kp}, damping={config.damping}, dampratio={config.dampratio}"
        )
    lo, hi = JOINT_RANGE[:, 0], JOINT_RANGE[:, 1]
    home = np.asarray(config.home_qpos, dtype=float)
    if np.any(home < lo) or np.any(home > hi):
        raise ValueError(f"home_qpos {tuple(home)} lies outside the joint ranges {JOINT_RANGE_DEG}")

    # Joint ranges are compiled in the spec's angle unit (MjSpec defaults to degrees, like MJCF);
    # actuator ctrlrange is never converted, so it stays in radians.
    joint_range_spec_units = JOINT_RANGE_DEG if spec.compiler.degree else JOINT_RANGE
    rgba = list(config.rgba)
    base = parent.add_body(name=f"{prefix}link_base", pos=list(config.base_pos))
    base.add_geom(
        name=f"{prefix}base_geom",
        type=_CYLINDER,
        size=[0.065, 0.0],
        fromto=[0.0, 0.0, 0.0, 0.0, 0.0, 0.13],
        contype=Collision.ARM,
        conaffinity=Collision.OBJECT,
        rgba=rgba,
    )

    body = base
    for i in range(NUM_JOINTS):
        alpha, a, d = MDH[i]
        # Rx(alpha) Tx(a) Tz(d) == translation (a, -sin(alpha) d, cos(alpha) d), rotation Rx(alpha).
        pos = [a, -np.sin(alpha) * d, np.cos(alpha) * d]
        quat = [np.cos(alpha / 2), np.sin(alpha / 2), 0.0, 0.0]
        mass, com, inertia = LINK_INERTIALS[i]
        body = body.add_body(
            name=f"{prefix}link{i + 1}",
            pos=pos,
            quat=quat,
            mass=mass,
            ipos=list(com),
            fullinertia=list(inertia),
            explicitinertial=True,
            gravcomp=1.0,
        )
        body.add_joint(
            name=f"{prefix}joint{i + 1}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0.0, 0.0, 1.0],
            range=[float(v) for v in joint_range_spec_units[i]],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=config.damping,
            armature=config.armature[i],
        )
        for k, (gtype, radius, fromto) in enumerate(LINK_SHAPES[i]):
            body.add_geom(
                name=f"{prefix}link{i + 1}_geom{k}",
                type=gtype,
                size=[radius, 0.0, 0.0],
                fromto=list(fromto),
                contype=Collision.ARM,
                conaffinity=Collision.OBJECT,
                density=0.0,  # inertia comes from the published values above
                rgba=rgba,
            )
        act = spec.add_actuator(
            name=f"{prefix}act{i + 1}",
            target=f"{prefix}joint{i + 1}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
        )
        act.set_to_position(kp=config.kp, dampratio=config.dampratio)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [float(JOINT_RANGE[i, 0]), float(JOINT_RANGE[i, 1])]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-JOINT_TORQUE[i], JOINT_TORQUE[i]]

    body.add_site(name=f"{prefix}flange", pos=[0.0, 0.0, 0.0], size=[0.005, 0.0, 0.0])
    return body.name


def joint_names(prefix: str = "xarm7/") -> list[str]:
    return [f"{prefix}joint{i}" for i in range(1, NUM_JOINTS + 1)]


def actuator_names(prefix: str = "xarm7/") -> list[str]:
    return [f"{prefix}act{i}" for i in range(1, NUM_JOINTS + 1)]


class DLSController:
    """Damped least-squares Cartesian controller producing joint position targets.

    Each call (one per control step) reads the current joint positions and the current pose of
    ``site_name`` from ``data`` (its kinematics must be current, as after ``mj_step`` or
    ``mj_forward``; a state one physics substep old is fine), and computes

    * the 6-D pose error ``e = [p_target - p_site, log(R_target R_site^T)]`` in world coordinates,
    * the site Jacobian ``J`` (``mj_jacSite``) restricted to the arm's joints,
    * ``dq = J^T (J J^T + lambda^2 I)^-1 e`` plus a null-space pull
      ``(I - J^T (J J^T + lambda^2 I)^-1 J) * nullspace_gain * (home - q)``,
    * a step limit scaling ``dq`` so no joint moves more than ``max_step_rad`` per call,

    and returns ``clip(q + dq, joint ranges)``, to be written to the arm's position actuators. The
    site may be anywhere on the chain (the flange site or a fingertip site below it). ``damping``
    is lambda (units of the error: metres and radians). The step is taken from the *measured* joint
    positions, so at rest the site settles where the servo stiffness balances the payload (about
    1-2 mm for 0.5-0.8 kg with the default gains). Work arrays are preallocated; the only per-call
    allocation is the returned array.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        joint_names: list[str],
        site_name: str,
        home_qpos,
        damping: float = 0.05,
        max_step_rad: float = 0.1,
        nullspace_gain: float = 0.1,
    ):
        if damping <= 0 or max_step_rad <= 0 or nullspace_gain < 0:
            raise ValueError(
                "need damping > 0, max_step_rad > 0 and nullspace_gain >= 0, got "
                f"{damping}, {max_step_rad}, {nullspace_gain}"
            )
        self.model = model
        n = len(joint_names)
        jids = [model.joint(name).id for name in joint_names]
        for name, jid in zip(joint_names, jids, strict=True):
            if int(model.jnt_type[jid]) not in _ONE_DOF_JOINTS:
                raise ValueError(f"joint {name!r} is not a hinge or slide joint")
        self.site_id = model.site(site_name).id
        self.qadr = np.array([model.jnt_qposadr[j] for j in jids], dtype=np.intp)
        self.dofadr = np.array([model.jnt_dofadr[j] for j in jids], dtype=np.intp)
        limited = np.array([bool(model.jnt_limited[j]) for j in jids])
        self.lower = np.where(limited, model.jnt_range[jids, 0], -np.inf)
        self.upper = np.where(limited, model.jnt_range[jids, 1], np.inf)
        self.home = np.asarray(home_qpos, dtype=float).copy()
        if self.home.shape != (n,):
            raise ValueError(f"home_qpos must have {n} values, got shape {self.home.shape}")
        self.damping = float(damping)
        self.max_step = float(max_step_rad)
        self.nullspace_gain = float(nullspace_gain)

        nv = model.nv
        self._jacp = np.zeros((3, nv))
        self._jacr = np.zeros((3, nv))
        self._jac = np.zeros((6, n))
        self._jjt = np.zeros((6, 6))
        self._err = np.zeros(6)
        self._x = np.zeros(6)
        self._tmp6 = np.zeros(6)
        self._q = np.zeros(n)
        self._dq = np.zeros(n)
        self._dq_null = np.zeros(n)
        self._tmpn = np.zeros(n)
        self._quat_site = np.zeros(4)
        self._quat_target = np.zeros(4)
        self._quat_err = np.zeros(4)
        self._target_mat = np.zeros(9)
        self._target_mat33 = self._target_mat.reshape(3, 3)  # a view, for copying (3, 3) input
        self._lambda2_eye = (self.damping * self.damping) * np.eye(6)
        # Arm dofs are normally contiguous: then the Jacobian columns are copied by slicing.
        first = int(self.dofadr[0])
        contiguous = np.array_equal(self.dofadr, np.arange(first, first + n))
        self._dof_slice = slice(first, first + n) if contiguous else None
        first = int(self.qadr[0])
        contiguous = np.array_equal(self.qadr, np.arange(first, first + n))
        self._qpos_slice = slice(first, first + n) if contiguous else None

    def pose_error(self, data: mujoco.MjData, target_pos, target_mat) -> np.ndarray:
        """World-frame 6-D error: position [m], rotation vector [rad]. A view of a work array."""
        err = self._err
        np.subtract(target_pos, data.site_xpos[self.site_id], out=err[:3])
        if getattr(target_mat, "shape", None) == (3, 3):
            self._target_mat33[...] = target_mat
        else:
            self._target_mat[:] = np.reshape(target_mat, 9)
        mujoco.mju_mat2Quat(self._quat_target, self._target_mat)
        mujoco.mju_mat2Quat(self._quat_site, data.site_xmat[self.site_id])
        mujoco.mju_negQuat(self._quat_site, self._quat_site)
        mujoco.mju_mulQuat(self._quat_err, self._quat_target, self._quat_site)
        mujoco.mju_quat2Vel(err[3:], self._quat_err, 1.0)
        return err

    def joint_targets(
        self, data: mujoco.MjData, target_pos: np.ndarray, target_mat: np.ndarray
    ) -> np.ndarray:
        """Joint position targets (one per controlled joint) moving the site toward the target.

        ``target_pos`` is a world position (3,), ``target_mat`` a world rotation, (3, 3) or (9,).
        """
        jac, jjt, x, tmp6 = self._jac, self._jjt, self._x, self._tmp6
        q, dq, dq_null, tmpn = self._q, self._dq, self._dq_null, self._tmpn

        err = self.pose_error(data, target_pos, target_mat)
        if self._qpos_slice is not None:
            q[:] = data.qpos[self._qpos_slice]
        else:
            np.take(data.qpos, self.qadr, out=q)

        mujoco.mj_jacSite(self.model, data, self._jacp, self._jacr, self.site_id)
        if self._dof_slice is not None:
            jac[:3] = self._jacp[:, self._dof_slice]
            jac[3:] = self._jacr[:, self._dof_slice]
        else:
            np.take(self._jacp, self.dofadr, axis=1, out=jac[:3])
            np.take(self._jacr, self.dofadr, axis=1, out=jac[3:])

        # (J J^T + lambda^2 I), Cholesky-factored in place.
        np.dot(jac, jac.T, out=jjt)
        jjt += self._lambda2_eye
        mujoco.mju_cholFactor(jjt, 0.0)

        # Task step: dq = J^T (J J^T + lambda^2 I)^-1 e.
        mujoco.mju_cholSolve(x, jjt, err)
        np.dot(jac.T, x, out=dq)

        # Null-space pull toward home: (I - J^T (J J^T + lambda^2 I)^-1 J) k (home - q).
        if self.nullspace_gain > 0.0:
            np.subtract(self.home, q, out=dq_null)
            dq_null *= self.nullspace_gain
            np.dot(jac, dq_null, out=tmp6)
            mujoco.mju_cholSolve(x, jjt, tmp6)
            np.dot(jac.T, x, out=tmpn)
            dq_null -= tmpn
            dq += dq_null

        # Step limit: scale the whole step so its largest joint change is at most max_step.
        biggest = np.abs(dq, out=tmpn).max()
        if biggest > self.max_step:
            dq *= self.max_step / biggest

        q += dq
        np.minimum(q, self.upper, out=q)
        np.maximum(q, self.lower, out=q)
        return q.copy()
