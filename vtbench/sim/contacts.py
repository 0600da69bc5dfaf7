"""This physics step's contacts and their forces, read once and shared.

The env reads a :class:`ContactForces` after every physics step and hands it to the tactile sensor
and to the task (``scene.contacts``), so the pads' force read-out and the tasks' material models
(the sponge's pressing force, the blade's load, the knife's force on the cut front, the port's
force on the plug) see the same numbers without each walking MuJoCo's contact list again.
"""

from __future__ import annotations

import mujoco
import numpy as np

_COMPONENTS = np.arange(3)
_TORQUES = np.arange(3, 6)


class ContactForces:
    """The active contacts of the latest physics step and their contact-frame forces.

    With elliptic cones the constraint rows of a contact are its contact-frame force components
    (normal first), which is what ``mj_contactForce`` returns, so all contacts are read in one
    vectorised gather; pyramidal cones need ``mj_contactForce``'s conversion, contact by contact.
    A contact without constraint rows (outside its margin, or excluded) carries zero force.

    Attributes (one row per contact, in MuJoCo's order):
        geom1, geom2: (n,) geom ids; the frame's normal points from geom1 to geom2.
        frame: (n, 3, 3) contact frames, normal first (rows are world-frame axes).
        pos: (n, 3) contact points (world, m).
        force: (n, 3) normal, tangent 1 and tangent 2 force (N) in the contact frame.
        torque: (n, 3) torsional and the two rolling friction torques (N m) in the contact frame,
            zero for contacts of ``condim`` 3 (torsional from ``condim`` 4, rolling from 6).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        n = data.ncon
        con = data.contact
        self.geom1 = con.geom1[:n]
        self.geom2 = con.geom2[:n]
        self.frame = con.frame[:n].reshape(n, 3, 3)
        self.pos = con.pos[:n]
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        if n == 0:
            return
        if model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
            if data.nefc == 0:  # no active constraint rows: every contact force is zero
                return
            adr, dim = con.efc_address[:n], con.dim[:n]
            for out, comps in ((self.force, _COMPONENTS), (self.torque, _TORQUES)):
                rows = adr[:, None] + comps  # efc rows: normal, tangents / torsion, rolling
                valid = (adr[:, None] >= 0) & (dim[:, None] > comps)
                np.copyto(out, data.efc_force[np.where(valid, rows, 0)], where=valid)
        else:
            f6 = np.zeros(6)
            for i in range(n):
                mujoco.mj_contactForce(model, data, i, f6)
                self.force[i] = f6[:3]
                self.torque[i] = f6[3:]

    def __len__(self) -> int:
        return len(self.geom1)

    def between(self, in_a: np.ndarray, in_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Contacts with one geom in set a and the other in set b, and whether a is geom1.

        ``in_a``, ``in_b``: boolean masks over the model's geoms. Returns the contact indices and,
        per contact, True where the a-side geom is geom1 (the frame normal then points from a to b).
        """
        a1, b2 = in_a[self.geom1], in_b[self.geom2]
        b1, a2 = in_b[self.geom1], in_a[self.geom2]
        idx = np.flatnonzero((a1 & b2) | (b1 & a2))
        return idx, a1[idx] & b2[idx]

    def on_geom(self, model: mujoco.MjModel, geom: int) -> tuple[np.ndarray, int]:
        """Net force (world frame, N) the other geoms exert on ``geom``, and the body pressing
        hardest on it (-1 when nothing presses)."""
        on1, on2 = self.geom1 == geom, self.geom2 == geom
        mine = np.flatnonzero(on1 | on2)
        if mine.size == 0:
            return np.zeros(3), -1
        # The contact frame's normal points from geom1 to geom2: the force on geom1 is -f.
        signed = self.force[mine] * np.where(on1[mine], -1.0, 1.0)[:, None]
        force_world = np.einsum("kij,ki->j", self.frame[mine], signed)
        normal = self.force[mine, 0]
        best = int(np.argmax(normal))
        if not normal[best] > 0.0:
            return force_world, -1
        other = self.geom2[mine[best]] if on1[mine[best]] else self.geom1[mine[best]]
        return force_world, int(model.geom_bodyid[other])
