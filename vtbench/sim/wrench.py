"""A wrist force/torque sensor: the wrench the world exerts on the gripper through its contacts.

A 6-axis F/T sensor between the flange and the gripper measures what holds the gripper to the
arm. Of the forces on the gripper (the hand, its fingers and pads) that load path carries three:
the contacts with everything that is not the gripper, the gripper's gravity, and its inertia.
Taring the sensor with the hand hanging free (the usual gravity compensation) removes the second;
at the speeds of these tasks the third is small. What remains is the sum of the contact wrenches,
which is what :class:`WristWrench` computes, exactly, from the physics step's contacts (a held
object's weight included: it reaches the hand through the pads, as it would reach the sensor).

Convention, written once for every agent that reads ``obs["wrench"]``: ``(Fx, Fy, Fz, Tx, Ty,
Tz)``, the force (N) and torque (N m, about the TCP) that the world exerts on the gripper,
expressed in the TCP frame (z is the approach axis, from the flange through the fingertips). So
pressing the fingertips into a surface reads ``Fz < 0`` (the surface pushes the hand back),
dragging them along +x over a surface reads ``Fx < 0`` (friction opposes the motion), and a
held object's weight pulls along world -z. A real sensor's reading is this wrench moved from the
TCP to the sensor's origin (``T_sensor = T_tcp + r x F`` for the offset ``r``), up to its sign
convention.

Noise: independent Gaussian per axis, ``force_noise_n`` and ``torque_noise_nm`` (defaults 0.05 N
and 0.002 N m: the resolution class of a small 6-axis sensor such as those sold for cobot wrists),
drawn from the env's own stream for it, so turning the stream on leaves every other observation
of a seeded episode unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vtbench.sim.contacts import ContactForces

# The observation space's bounds (the reading is clipped there, as a sensor saturates): far above
# any force these tasks apply without failing (the pads' damage limit is reached below 30 N).
WRENCH_BOUND_N = 200.0
WRENCH_BOUND_NM = 20.0


@dataclass(frozen=True)
class WrenchConfig:
    force_noise_n: float = 0.05
    torque_noise_nm: float = 0.002


def subtree_bodies(model: mujoco.MjModel, root: int) -> np.ndarray:
    """Boolean mask over bodies: ``root`` and every body below it."""
    inside = np.zeros(model.nbody, bool)
    inside[root] = True
    for b in range(root + 1, model.nbody):  # MuJoCo orders bodies parents first
        inside[b] = inside[model.body_parentid[b]]
    return inside


class WristWrench:
    """Reads the contact wrench on the gripper whose hand body is ``hand_body`` (see module doc)."""

    def __init__(
        self, model: mujoco.MjModel, hand_body: str, config: WrenchConfig = WrenchConfig()
    ):
        self.config = config
        bodies = subtree_bodies(model, model.body(hand_body).id)
        self.gripper_geoms = bodies[model.geom_bodyid]
        self.world_geoms = ~self.gripper_geoms

    def world_wrench(self, contacts: ContactForces, point: np.ndarray) -> np.ndarray:
        """(force, torque about ``point``) on the gripper in world axes, noiseless, (6,)."""
        idx, grip_is_1 = contacts.between(self.gripper_geoms, self.world_geoms)
        if idx.size == 0:
            return np.zeros(6)
        # The contact frame's normal points from geom1 to geom2: the force on geom1 is -f.
        sign = np.where(grip_is_1, -1.0, 1.0)[:, None]
        frames = contacts.frame[idx]
        forces = np.einsum("kij,ki->kj", frames, contacts.force[idx] * sign)
        # Frictional torques of soft contacts (torsion about the normal, rolling) act on the
        # gripper directly, beside the moment of the contact force about the point.
        couples = np.einsum("kij,ki->kj", frames, contacts.torque[idx] * sign)
        torques = np.cross(contacts.pos[idx] - np.asarray(point, float), forces) + couples
        return np.concatenate([forces.sum(0), torques.sum(0)])

    def read(
        self,
        contacts: ContactForces,
        tcp_pos: np.ndarray,
        tcp_mat: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """The sensor's reading (6,) in the TCP frame, with noise when ``rng`` is given."""
        w = self.world_wrench(contacts, tcp_pos)
        rot = np.asarray(tcp_mat, float).reshape(3, 3)
        out = np.concatenate([rot.T @ w[:3], rot.T @ w[3:]])
        if rng is not None:
            c = self.config
            sigma = np.repeat([c.force_noise_n, c.torque_noise_nm], 3)
            out = out + rng.normal(0.0, 1.0, 6) * sigma
        return out
