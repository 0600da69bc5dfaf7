"""The fingertip tactile sensor: MuJoCo's native tactile footprint + vtbench's elastomer model.

Per control step (never per physics substep) and per pad:

1. Footprint. MuJoCo's native ``tactile`` sensor on a plate mesh with one vertex per marker reports
   at each vertex the penetration depth (metres) of the touching geom in its first channel (checked
   on mujoco 4.0.1 with the probe bench: it equals the contact penetration at the indenter's tip).
2. Forces. The net force the object exerts on the gel comes from ``mj_contactForce`` summed over the
   pad's contacts and rotated into the pad frame: its normal part scales the pressure, its tangential
   part constrains the shear field.
3. Relative motion. MuJoCo's native sensor reports unsigned slip speeds, so the signed tangential
   velocity of the touching body relative to the pad is evaluated at every taxel from both bodies'
   twists; a twist about the pad normal then yields a rotational field.
4. The elastomer model (``vtbench.sensors.elastomer``) turns these into the marker displacement field
   with stick-slip memory, half-space superposition, viscoelastic lag, noise and dropout.

The sensor publishes at its spec's rate, on the grid k / rate_hz: at the first control step at or
after each grid time (:func:`vtbench.sensors.specs.next_publication`), so a 25 Hz GelSight Mini on the 60 Hz loop publishes
25 fields a second, two or three control steps apart. Between publications the observation holds the
last field, with its timestamp. The physics (and so the damage rule) is updated every control step.
"""

from __future__ import annotations

import mujoco
import numpy as np

from vtbench.sensors.elastomer import GelBank, GelParams
from vtbench.sensors.specs import TIME_EPS, TactileSpec, next_publication
from vtbench.sim.contacts import ContactForces
from vtbench.sim.gripper import GripperNames


def gel_params(spec: TactileSpec) -> GelParams:
    return GelParams(
        rows=spec.rows,
        cols=spec.cols,
        pitch_m=spec.pitch_m,
        youngs_modulus_pa=spec.youngs_modulus_pa,
        poisson=spec.poisson,
        thickness_m=spec.thickness_m,
        marker_depth_m=spec.marker_depth_m,
        lag_s=spec.lag_s,
        friction=spec.friction,
        noise_mm=spec.noise_mm,
        dropout=spec.dropout,
        shear_limit_mm=spec.shear_limit_mm,
        normal_limit_mm=spec.normal_limit_mm,
    )


class Pad:
    """One fingertip pad bound to a compiled model."""

    def __init__(self, model: mujoco.MjModel, spec: TactileSpec, names: GripperNames, index: int):
        self.spec = spec
        self.side = ("left", "right")[index]
        sensor = model.sensor(names.tactile_sensors[index])
        self.adr = int(sensor.adr[0])
        self.nvert = int(sensor.dim[0]) // 3
        self.gel_geom = model.geom(names.pad_geoms[index]).id
        self.body = model.body(names.pad_bodies[index]).id
        self.site = model.site(names.pad_sites[index]).id
        frame_geom = model.geom(names.pad_frame_geoms[index]).id
        mesh_id = int(sensor.objid[0])
        verts = model.mesh_vert[
            model.mesh_vertadr[mesh_id] : model.mesh_vertadr[mesh_id] + self.nvert
        ].astype(np.float64)
        # Taxel positions in the pad frame: frame geom pose in the pad body, then the vertex.
        frame_mat = np.zeros(9)
        mujoco.mju_quat2Mat(frame_mat, model.geom_quat[frame_geom])
        frame_mat = frame_mat.reshape(3, 3)
        local = verts @ frame_mat.T + model.geom_pos[frame_geom]
        self.taxel_local = local  # (nvert, 3) in the pad frame, z ~ 0 on the gel surface
        rows = np.rint((local[:, 0] + spec.size_m[0] / 2) / spec.pitch_m - 0.5).astype(int)
        cols = np.rint((local[:, 1] + spec.size_m[1] / 2) / spec.pitch_m - 0.5).astype(int)
        if (
            rows.min() < 0
            or rows.max() >= spec.rows
            or cols.min() < 0
            or cols.max() >= spec.cols
            or len(set(zip(rows, cols, strict=True))) != self.nvert
        ):
            raise RuntimeError("tactile plate vertices do not map one-to-one onto the marker grid")
        self.flat_index = rows * spec.cols + cols  # vertex i -> position in the (rows*cols) grid
        # (-y, x) of every taxel on the grid: a unit twist about the pad normal's in-plane velocity.
        self._spin = np.zeros((spec.rows * spec.cols, 2))
        self._spin[self.flat_index, 0] = -local[:, 1]
        self._spin[self.flat_index, 1] = local[:, 0]
        # Footprint and relative velocity on the (rows * cols) grid; the sensor rebinds these to
        # its rows of the arrays both pads' gels are updated from.
        self.depth = np.zeros(spec.rows * spec.cols)
        self.velocity = np.zeros((spec.rows * spec.cols, 2))
        self._twist = np.zeros(6)
        self.normal_force = 0.0
        self.tangential_force = np.zeros(2)
        self.in_contact = False
        self.contact_body = -1

    def reset(self) -> None:
        self.normal_force = 0.0
        self.tangential_force[:] = 0.0
        self.in_contact = False
        self.contact_body = -1

    def measure(self, model: mujoco.MjModel, data: mujoco.MjData, contacts: ContactForces) -> None:
        """Reads footprint, net contact force and relative velocity for this control step.

        ``contacts`` is this step's :class:`ContactForces`, read once for both pads.
        """
        self.depth[self.flat_index] = data.sensordata[self.adr : self.adr + self.nvert]
        rot = data.site_xmat[self.site].reshape(3, 3)
        force_world, best_body = contacts.on_geom(model, self.gel_geom)
        f_pad = rot.T @ force_world
        self.normal_force = max(0.0, -f_pad[2])
        self.tangential_force[:] = f_pad[:2]
        self.contact_body = best_body
        self.in_contact = best_body >= 0 and self.normal_force > 1e-4
        if best_body < 0:
            self.velocity[:] = 0.0
            return
        # Rigid relative twist of the touching body w.r.t. the pad, at the pad origin, pad frame.
        # The taxels lie in the pad's z = 0 plane, so the in-plane velocity at taxel (x, y) is
        # (v_x - w_z y, v_y + w_z x): a twist about the normal gives a rotational field.
        origin = data.site_xpos[self.site]
        w_o, v_o = self._twist_at(model, data, best_body, origin)
        w_p, v_p = self._twist_at(model, data, self.body, origin)
        w = rot.T @ (w_o - w_p)
        v = rot.T @ (v_o - v_p)
        np.multiply(self._spin, w[2], out=self.velocity)
        self.velocity += v[:2]

    def _twist_at(self, model, data, body: int, point: np.ndarray):
        """Angular velocity and linear velocity at ``point`` of ``body``, world frame."""
        if body == 0:
            return np.zeros(3), np.zeros(3)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, self._twist, 0)
        w, v = self._twist[:3].copy(), self._twist[3:]
        r = point - data.xpos[body]
        return w, v + np.array(
            [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]]
        )


class TactileSensor:
    """Both fingertip pads of one gripper, updated once per control step.

    ``step()`` advances the gel physics every control step (so damage is never missed between
    publications) and republishes the observed field only when the sensor's period has elapsed.
    """

    def __init__(self, model: mujoco.MjModel, spec: TactileSpec, names: GripperNames):
        self.spec = spec
        self.pads = [Pad(model, spec, names, i) for i in range(2)]
        self.gel = GelBank(gel_params(spec), len(self.pads))
        n = spec.rows * spec.cols
        self._depth = np.zeros((len(self.pads), n))
        self._velocity = np.zeros((len(self.pads), n, 2))
        for i, pad in enumerate(self.pads):
            pad.depth, pad.velocity = self._depth[i], self._velocity[i]
        self.period = 1.0 / spec.rate_hz
        shape = (spec.rows, spec.cols, 3)
        self.fields = [np.zeros(shape, np.float32), np.zeros(shape, np.float32)]
        self.stamp = 0.0
        self._next_publish = 0.0
        self.extra_noise_mm = 0.0
        self.extra_dropout = 0.0
        self._read_gel()

    def _read_gel(self) -> None:
        """The larger of the two pads' read-outs of the last gel update, read once per step (the
        env, the damage rule and the info dict all use them)."""
        self.deformation = float(self.gel.deformation.max())
        self.tangential_deformation = float(self.gel.tangential_deformation.max())
        self.contact_area = float(self.gel.contact_area_fraction.max())

    def reset(self, rng: np.random.Generator) -> None:
        self.gel.reset(rng)
        self._read_gel()
        for pad in self.pads:
            pad.reset()
        for f in self.fields:
            f[:] = 0.0
        self.stamp = 0.0
        self._next_publish = 0.0
        self.extra_noise_mm = 0.0
        self.extra_dropout = 0.0

    def step(
        self,
        model,
        data,
        time: float,
        dt: float,
        rng,
        publish: bool = False,
        contacts: ContactForces | None = None,
    ) -> bool:
        """Advances both pads; returns True when a new field was published at ``time``.

        ``publish`` forces a publication (the first frame of an episode). ``contacts`` is the
        latest physics step's read-out when the caller already has it (the env does); by default
        the sensor reads its own.
        """
        if contacts is None:
            contacts = ContactForces(model, data)
        for pad in self.pads:
            pad.measure(model, data, contacts)
        s = self.spec
        fields = self.gel.update(
            self._depth.reshape(-1, s.rows, s.cols),
            [pad.normal_force for pad in self.pads],
            [pad.tangential_force for pad in self.pads],
            self._velocity.reshape(-1, s.rows, s.cols, 2),
            dt,
            rng,
        )
        self._read_gel()
        if not publish and time + TIME_EPS < self._next_publish:
            return False
        for out, new in zip(self.fields, fields, strict=True):
            out[:] = new
            if rng is not None and (self.extra_noise_mm > 0 or self.extra_dropout > 0):
                out += rng.normal(0.0, self.extra_noise_mm, out.shape).astype(np.float32)
                lost = rng.random(out.shape[:2]) < self.extra_dropout
                out[lost] = 0.0
        self.stamp = time
        self._next_publish = next_publication(time, self.period)
        return True

    @property
    def in_contact(self) -> bool:
        return any(p.in_contact for p in self.pads)

    @property
    def normal_forces(self) -> tuple[float, float]:
        return self.pads[0].normal_force, self.pads[1].normal_force
