"""A tool held by friction between the tactile pads: collision classes, grip width, the start grasp,
the pad-handle contacts and the rule that says when the tool is lost.

Wipe, peel and cut start with a tool squeezed between the pads and nothing welded: the grip's
friction alone carries the tool's weight and the work's load, so the tool can creep, slip and fall
out of the hand. This module is the one place for what those tasks share; the yaw and quaternion
helpers serve every task that places a prop turned about the vertical.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import mujoco
import numpy as np


class Collision(enum.IntFlag):
    """Collision bits (``contype`` / ``conaffinity``) of every geom in a vtbench scene.

    Two geoms collide when the contype of one shares a bit with the conaffinity of the other.

    - ``OBJECT``: the table and loose objects.
    - ``PAD``: the gel pads; pads never have ``PAD`` in their conaffinity, so the two pads never
      touch each other.
    - ``LINK``: the finger links and the palm.
    - ``ARM``: the xArm's links (never in an arm link's conaffinity: links do not collide).
    - ``TASK``: a task's own fixed scene (wipe's object, assembly's port, cut's board and
      vegetable). It lacks ``OBJECT``, so it passes through the table it stands in, and collides
      only with what the task names. Wipe's surface and assembly's port both use this bit: they need
      not differ, because collision bits only relate geoms of one model and a model holds one
      task's props.
    - ``TASK_EXTRA``: a second class inside one task's scene (cut's front, which only the blade's
      edge and the fingers touch).
    """

    OBJECT = 1
    PAD = 2
    LINK = 4
    ARM = 8
    TASK = 16
    TASK_EXTRA = 32


# Fail reasons of a held tool, the same in every task (``Evaluation.fail``).
DROPPED = "dropped"
SLIPPED = "slipped"


def gripper_width(metres: float, config) -> float:
    """Normalised gripper width (0 closed, 1 fully open) of a distance between the pad surfaces.

    ``config`` is the :class:`vtbench.sim.gripper.GripperConfig` of the hand.
    """
    return metres / config.max_opening_m


def yaw_quat(yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a turn by ``yaw`` radians about the world z axis."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def yaw_mat(yaw: float) -> np.ndarray:
    """Rotation matrix of a turn by ``yaw`` radians about the world z axis."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mat_to_quat(mat) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a 3x3 rotation matrix (any layout of its 9 entries)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, float).reshape(-1))
    return quat


def free_joint(model, name: str) -> tuple[int, int]:
    """The qpos and dof addresses of the free joint ``name`` (its pose and its twist)."""
    jnt = model.joint(name).id
    return int(model.jnt_qposadr[jnt]), int(model.jnt_dofadr[jnt])


def place_in_hand(data, qpos_adr: int, dof_adr: int, tcp_site: int) -> None:
    """Puts a free-jointed tool's frame on the TCP frame, at rest (the start grasp).

    The start pose leaves the fingers touching the handle and commands a squeeze past it
    (:class:`vtbench.core.task.TcpStart`), so the grip force builds up while the scene settles.
    The caller runs ``mj_forward`` once its own props are placed too.
    """
    data.qpos[qpos_adr : qpos_adr + 3] = data.site_xpos[tcp_site]
    data.qpos[qpos_adr + 3 : qpos_adr + 7] = mat_to_quat(data.site_xmat[tcp_site])
    data.qvel[dof_adr : dof_adr + 6] = 0.0


@dataclass(frozen=True)
class GripContact:
    """How the pads touch a held tool's handle: explicit contact pairs instead of the bit masks.

    The pairs keep the pads' own stiffness (``pad_solref[0]``), friction and impedance; what a task
    changes is its fix against the tool creeping through the grip:

    - ``damping_scale``: times the pads' contact damping. Two servoed fingers squeezing a free
      tool can settle into a ~20 Hz limit cycle of about 0.5 mm that shakes the tool down through
      the grip at several mm/s; five times the damping removes it (cut).
    - ``solref_friction``: a stiffer reference for the friction rows only (wipe: damping
      1000 1/s against the pads' 60), so stick holds without softening the normal contact.
    - ``condim``: 4 adds torsional friction about the pad normal; 3 suffices where the handle
      covers the pad, since the friction of its corner contacts carries the torsion.
    - ``exclude``: also exclude every other contact between the pad bodies and the tool body
      (needed where the handle's own bits would collide with the pads).
    """

    condim: int = 4
    damping_scale: float = 1.0
    solref_friction: tuple[float, float] | None = None
    exclude: bool = False


def add_grip_pairs(spec, scene, tool_body: str, handle_geom: str, contact: GripContact) -> None:
    """Adds one pad-handle contact pair per pad (``scene`` is the task's ``Scene``)."""
    g = scene.embodiment.gripper_config
    mu, torsion, roll = g.pad_friction
    for pad_body, pad_geom in zip(scene.gripper.pad_bodies, scene.gripper.pad_geoms, strict=True):
        if contact.exclude:
            spec.add_exclude(bodyname1=pad_body, bodyname2=tool_body)
        pair = spec.add_pair(
            name=f"{tool_body}/grip_{pad_geom}",
            geomname1=pad_geom,
            geomname2=handle_geom,
            condim=contact.condim,
            friction=[mu, mu, torsion, roll, roll],
            solref=[g.pad_solref[0], contact.damping_scale * g.pad_solref[1]],
            solimp=list(g.pad_solimp),
        )
        if contact.solref_friction is not None:
            pair.solreffriction = list(contact.solref_friction)


@dataclass(frozen=True)
class DropRule:
    """When a friction-held tool counts as dropped or slipped.

    The tool is *lost* in a control step when no pad touches it, or when it has moved more than
    ``lost_slip_m`` from its settled grasp. It is ``dropped`` once lost for ``steps`` consecutive
    control steps, or at once when it is ``away_m`` from the hand. It has ``slipped`` when it moved
    more than ``slip_m`` or ``slip_rad`` in the grasp while both pads still squeeze it with at
    least ``grip_min_n`` each: the load beat the grip friction. Infinite limits are off.
    """

    steps: int
    lost_slip_m: float = math.inf
    away_m: float = math.inf
    slip_m: float = math.inf
    slip_rad: float = math.inf
    grip_min_n: float = 1.0


class GripWatch:
    """Applies a :class:`DropRule` once per control step; ``reset`` at every episode start.

    A task calls :meth:`update` from ``Task.after_sensing`` (after this step's pad read-out) and
    its ``evaluate`` reads :attr:`verdict`, so evaluating twice counts nothing twice.
    """

    def __init__(self, rule: DropRule):
        self.rule = rule
        self.lost_steps = 0
        self.verdict = ""

    def reset(self) -> None:
        self.lost_steps = 0
        self.verdict = ""

    def hold(self, pads, tool_body: int) -> float:
        """The grasp stage of the reward (:mod:`vtbench.core.reward`): the share of the pads on
        the tool now, 0 once it is dropped."""
        if self.verdict == DROPPED:
            return 0.0
        return sum(p.in_contact and p.contact_body == tool_body for p in pads) / len(pads)

    def update(
        self, pads, tool_body: int, slip_m: float = 0.0, slip_rad: float = 0.0, away_m: float = 0.0
    ) -> str:
        """This step's verdict: ``DROPPED``, ``SLIPPED`` or ``""``.

        ``pads`` are the tactile sensor's pad states, ``tool_body`` the tool's body id; ``slip_m``
        and ``slip_rad`` the tool's motion in the grasp since it settled, ``away_m`` its distance
        from the hand, each measured by the task in the frame its rule is tuned for.
        """
        r = self.rule
        touching = [p.in_contact and p.contact_body == tool_body for p in pads]
        lost = not any(touching) or slip_m > r.lost_slip_m
        self.lost_steps = self.lost_steps + 1 if lost else 0
        gripped = all(touching) and min(p.normal_force for p in pads) > r.grip_min_n
        if self.lost_steps >= r.steps or away_m > r.away_m:
            self.verdict = DROPPED
        elif gripped and (slip_m > r.slip_m or slip_rad > r.slip_rad):
            self.verdict = SLIPPED
        else:
            self.verdict = ""
        return self.verdict
