"""The parallel-jaw gripper shared by both embodiments, with one tactile pad per fingertip.

Hand frame: +z is the approach direction (from the wrist toward the fingertips), the fingers slide
along +-y, and the tool-centre point (TCP) site sits midway between the two pad surfaces. The paper
uses one isomorphic gripper on the arm and on the handheld device; so does vtbench.

Pad frame (one per finger, a site named ``<prefix>pad_<side>``): x runs along the finger toward the
tip (marker rows), y across it (marker columns), z is the gel's outward normal, pointing at the
object. Marker displacement fields are reported in this frame.

Each pad has:
- a colliding gel box whose contact stiffness is set directly through a negative ``solref``
  (-stiffness, -damping), so that newton-scale forces indent it by about a millimetre like real gel;
- a rigid backing box behind the gel (hidden group 3), as the acrylic plate a real gel is bonded
  to. MuJoCo's gel contact is soft in time (its reference dynamics ring at about 12 Hz whatever the
  mass), so a hard strike overshoots the 3 mm gel; and it resolves a box contact along the axis of
  least penetration, so an object driven past the gel box's mid-plane was pushed out through its
  back and the pad read nothing (a 6 N step of a 6 mm sphere, 4 N of a flat punch). The stiff
  backing stops such strikes within a few millimetres. Loads the gel carries never reach it, so
  it changes no contact of ordinary use;
- a non-colliding frame geom on the gel surface that carries MuJoCo's native ``tactile`` sensor on a
  builtin plate mesh with one taxel per marker (the plate's vertices lie in the geom's y-z plane, so
  the frame geom's x axis is the pad normal);
- collision bits (:class:`vtbench.sim.held_tool.Collision`): pads are ``PAD`` and collide with
  ``OBJECT`` only, so the two pads never collide with each other; finger links are ``LINK``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vtbench.sensors.specs import TactileSpec
from vtbench.sim.held_tool import Collision, mat_to_quat

SIDES = ("left", "right")
LINK_HALF_THICKNESS_M = 0.004  # finger link behind the gel, along the squeeze axis


@dataclass(frozen=True)
class WristCameraConfig:
    """Where the wrist camera sits on the hand and what it sees (a RealSense D405-like mount).

    As on a real wrist camera bracket, the camera is offset from the gripper axis along hand +x (the
    side the fingers do not slide toward), level with the back of the palm, and looks along the
    approach direction, tilted toward the axis by ``tilt_deg``: the optical axis crosses the gripper
    axis ``pos_m[0] / tan(tilt)`` beyond the camera (about 0.11 m past the TCP by default). The
    fingertips then enter at the bottom edge, the workpiece between and beyond them fills the frame,
    and the arm or handle behind the palm stays out of view. Image up is hand +x. Visual only: a
    camera adds nothing to the physics.
    """

    pos_m: tuple[float, float, float] = (0.06, 0.0, 0.0)  # in the hand frame
    tilt_deg: float = 18.0
    fovy_deg: float = 70.0

    def xyaxes(self) -> list[float]:
        """Camera x (image right) = hand +y; y (image up) = hand +x turned by the tilt about y."""
        t = np.deg2rad(self.tilt_deg)
        return [0.0, 1.0, 0.0, float(np.cos(t)), 0.0, float(np.sin(t))]


@dataclass(frozen=True)
class GripperConfig:
    """Geometry and drive of the parallel-jaw gripper (SI units)."""

    max_opening_m: float = 0.085  # distance between pad surfaces at width 1.0
    finger_length_m: float = 0.055
    palm_offset_m: float = 0.07  # hand origin (flange) to the TCP along +z
    finger_kp: float = 600.0  # N/m: 1 mm of squeeze past contact is ~0.6 N per finger
    finger_kv: float = 8.0
    max_grip_force_n: float = 40.0
    pad_solref: tuple[float, float] = (-6000.0, -60.0)
    pad_solimp: tuple[float, ...] = (0.95, 0.99, 0.001, 0.5, 2.0)
    pad_friction: tuple[float, float, float] = (1.2, 0.02, 0.0001)
    # The rigid plate behind the gel: a time constant of two 600 Hz physics steps, the stiffest
    # contact MuJoCo resolves stably.
    backing_solref: tuple[float, float] = (2.0 / 600, 1.0)
    backing_solimp: tuple[float, ...] = (0.99, 0.999, 0.001, 0.5, 2.0)
    # The backing stops short of the pad's edges by more than the gel is thick: a fingertip driven
    # edge-first into something meets the gel's edge, as without it; the backing is there for
    # loads pushed through the gel's face.
    backing_inset_m: float = 0.003
    finger_mass_kg: float = 0.05
    hand_mass_kg: float = 0.5
    wrist_camera: WristCameraConfig = WristCameraConfig()


@dataclass(frozen=True)
class GripperNames:
    """Names of the MuJoCo elements a gripper instance created, for binding after compilation."""

    hand_body: str
    tcp_site: str
    finger_joints: tuple[str, str]
    finger_actuators: tuple[str, str]
    pad_bodies: tuple[str, str]
    pad_geoms: tuple[str, str]
    pad_sites: tuple[str, str]
    pad_frame_geoms: tuple[str, str]
    tactile_sensors: tuple[str, str]
    wrist_camera: str


def add_gripper(
    spec: mujoco.MjSpec,
    parent: mujoco.MjsBody,
    tactile: TactileSpec,
    config: GripperConfig = GripperConfig(),
    prefix: str = "gripper/",
    pos=(0.0, 0.0, 0.0),
) -> GripperNames:
    """Adds the hand, two fingers, pads, tactile sensors and the wrist camera under ``parent``."""
    length, width = tactile.size_m
    gel = tactile.thickness_m
    half_open = config.max_opening_m / 2
    tip_z = config.palm_offset_m + length / 2  # finger tips reach a little beyond the TCP

    hand = parent.add_body(name=f"{prefix}hand", pos=list(pos))
    hand.add_geom(
        name=f"{prefix}palm",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.02, half_open + 0.012, 0.012],
        pos=[0, 0, 0.012],
        mass=config.hand_mass_kg,
        rgba=[0.2, 0.2, 0.22, 1],
        contype=Collision.LINK,
        conaffinity=Collision.OBJECT,
    )
    hand.add_site(name=f"{prefix}tcp", pos=[0, 0, config.palm_offset_m], size=[0.003, 0, 0])
    cam = config.wrist_camera
    hand.add_camera(
        name=f"{prefix}wrist_cam",
        pos=list(cam.pos_m),
        xyaxes=cam.xyaxes(),
        fovy=cam.fovy_deg,
    )

    joints, acts, bodies, geoms, sites, frames, sensors = [], [], [], [], [], [], []
    for sign, side in ((1.0, "left"), (-1.0, "right")):
        finger = hand.add_body(name=f"{prefix}finger_{side}", pos=[0, 0, 0])
        j = finger.add_joint(
            name=f"{prefix}finger_{side}_joint",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0.0, half_open],
            damping=2.0,
            armature=0.01,
        )
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        # Finger link: a bar from the palm to the tip, set back behind the gel surface.
        link_y = sign * (gel + LINK_HALF_THICKNESS_M)
        finger.add_geom(
            name=f"{prefix}finger_{side}_link",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.009, LINK_HALF_THICKNESS_M, (tip_z - 0.024) / 2],
            pos=[0, link_y, 0.024 + (tip_z - 0.024) / 2],
            mass=config.finger_mass_kg,
            rgba=[0.35, 0.35, 0.38, 1],
            contype=Collision.LINK,
            conaffinity=Collision.OBJECT,
        )
        # Pad body at the gel surface; its frame is the pad frame (x along the finger toward the tip,
        # z the outward normal, toward the other finger). For the left finger the normal is -y.
        pad_quat = _pad_quat(sign)
        pad = finger.add_body(
            name=f"{prefix}pad_{side}_body",
            pos=[0, 0, config.palm_offset_m],
            quat=pad_quat,
        )
        pad.add_site(name=f"{prefix}pad_{side}", size=[0.002, 0, 0], rgba=[1, 0, 0, 0])
        pad.add_geom(
            name=f"{prefix}pad_{side}_gel",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[length / 2, width / 2, gel / 2],
            pos=[0, 0, -gel / 2],
            mass=0.005,
            rgba=[0.85, 0.85, 0.8, 1],
            contype=Collision.PAD,
            conaffinity=Collision.OBJECT,
            condim=4,
            friction=list(config.pad_friction),
            solref=list(config.pad_solref),
            solimp=list(config.pad_solimp),
            priority=1,
        )
        # The rigid plate the gel is bonded to, filling the finger link's depth behind it.
        pad.add_geom(
            name=f"{prefix}pad_{side}_backing",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[
                length / 2 - config.backing_inset_m,
                width / 2 - config.backing_inset_m,
                LINK_HALF_THICKNESS_M,
            ],
            pos=[0, 0, -gel - LINK_HALF_THICKNESS_M],
            mass=0.0,
            group=3,
            contype=Collision.PAD,
            conaffinity=Collision.OBJECT,
            solref=list(config.backing_solref),
            solimp=list(config.backing_solimp),
            # The gel's friction: a load pressed through the gel still grips with it.
            condim=4,
            friction=list(config.pad_friction),
            priority=1,
        )
        mesh_name = f"{prefix}pad_{side}_plate"
        verts, faces = taxel_plate(tactile)
        plate = spec.add_mesh(name=mesh_name, uservert=verts, userface=faces)
        plate.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        # Frame geom: x = pad normal, y = across (columns), z = along (rows).
        pad.add_geom(
            name=f"{prefix}pad_{side}_frame",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.0005, 0, 0],
            quat=_frame_quat(),
            contype=0,
            conaffinity=0,
            group=4,
            mass=0,
        )
        sensor = spec.add_sensor(
            name=f"{prefix}tactile_{side}",
            type=mujoco.mjtSensor.mjSENS_TACTILE,
            objtype=mujoco.mjtObj.mjOBJ_MESH,
            objname=mesh_name,
            reftype=mujoco.mjtObj.mjOBJ_GEOM,
            refname=f"{prefix}pad_{side}_frame",
        )
        del sensor
        act = spec.add_actuator(
            name=f"{prefix}finger_{side}_act",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            target=f"{prefix}finger_{side}_joint",
        )
        act.set_to_position(kp=config.finger_kp, kv=config.finger_kv)
        act.ctrlrange = [0.0, half_open]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-config.max_grip_force_n, config.max_grip_force_n]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joints.append(f"{prefix}finger_{side}_joint")
        acts.append(f"{prefix}finger_{side}_act")
        bodies.append(f"{prefix}pad_{side}_body")
        geoms.append(f"{prefix}pad_{side}_gel")
        sites.append(f"{prefix}pad_{side}")
        frames.append(f"{prefix}pad_{side}_frame")
        sensors.append(f"{prefix}tactile_{side}")

    return GripperNames(
        hand_body=f"{prefix}hand",
        tcp_site=f"{prefix}tcp",
        finger_joints=tuple(joints),
        finger_actuators=tuple(acts),
        pad_bodies=tuple(bodies),
        pad_geoms=tuple(geoms),
        pad_sites=tuple(sites),
        pad_frame_geoms=tuple(frames),
        tactile_sensors=tuple(sensors),
        wrist_camera=f"{prefix}wrist_cam",
    )


def taxel_plate(tactile: TactileSpec) -> tuple[list[float], list[int]]:
    """A flat mesh with one vertex per marker, in the frame geom's y-z plane (x = 0).

    Written out explicitly (rather than MuJoCo's builtin plate) so that the compiled vertices are
    exactly the marker lattice: vertex ``r * cols + c`` sits at row r (along -z of the frame geom,
    i.e. along the finger) and column c.
    """
    rows, cols, pitch = tactile.rows, tactile.cols, tactile.pitch_m
    y = (np.arange(cols) - (cols - 1) / 2) * pitch
    z = (np.arange(rows) - (rows - 1) / 2) * pitch
    yy, zz = np.meshgrid(y, z)
    verts = np.stack([np.zeros(yy.size), yy.ravel(), zz.ravel()], axis=1)
    faces = []
    for r in range(rows - 1):
        for c in range(cols - 1):
            i = r * cols + c
            faces += [i, i + 1, i + cols, i + 1, i + cols + 1, i + cols]
    return verts.ravel().tolist(), faces


def _pad_quat(sign: float) -> list[float]:
    """Pad frame in the finger frame: x along hand +z, z (normal) along hand -sign*y."""
    x = np.array([0.0, 0.0, 1.0])
    z = np.array([0.0, -sign, 0.0])
    y = np.cross(z, x)
    return mat_to_quat(np.column_stack([x, y, z])).tolist()


def _frame_quat() -> list[float]:
    """Tactile frame geom in the pad frame: geom x = pad z (normal), y = pad y, z = pad x."""
    x = np.array([0.0, 0.0, 1.0])
    y = np.array([0.0, 1.0, 0.0])
    z = np.cross(x, y)  # = -pad x; rows then run from the tip toward the palm, fixed in binding
    return mat_to_quat(np.column_stack([x, y, z])).tolist()


def width_to_finger_pos(width: float, config: GripperConfig) -> float:
    """Normalised width in [0, 1] -> per-finger joint position (0 = closed, max = fully open)."""
    return float(np.clip(width, 0.0, 1.0)) * config.max_opening_m / 2


def finger_pos_to_width(finger_pos: float, config: GripperConfig) -> float:
    return float(finger_pos) / (config.max_opening_m / 2)
