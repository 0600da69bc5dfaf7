"""The objects of VT-Adjust-v0: geometry, mass, friction, and the contact model of the held object.

Every object is a rigid body whose long axis is its body x axis; the pads squeeze it across its body
y axis (``width_m`` is the distance between the two surfaces the pads touch) and its body z axis
runs along the fingers (``height_m``). The centre of mass is the body origin.

Contact model (three layers of geoms on the one body):

* **shape** geoms: the object's true shape from primitives. They collide with the table, the support
  stand, the finger links and the arm, never with the gel pads.
* **grip point** geoms: one small sphere per pad, on the object's surface where the pad's centre
  presses it. They carry the whole pad-object contact: the gel's
  stiffness (the pad's ``solref``/``solimp``), the object's sliding friction ``mu`` and a torsional
  friction ``mu * r_spin``, where ``r_spin`` is the mean distance of the real contact patch from its
  centre (a line across the pad for round objects and edges, a rectangle for flat faces). This is
  the classical lumped model of a soft finger contact: one point that transmits force and a spin
  moment. Why not the shape itself: MuJoCo discretises a line contact into two points at the pad's
  edges and a face contact into the four corners, so when the object turns under a load the
  instantaneous pivot jumps to a patch corner and the object walks along its axis by about a
  centimetre per 60 degrees, until the contact collapses and the object spins out of any grip. A
  continuous patch pivots about a point within a fraction of a millimetre of its centre, and so
  does the lumped contact.
* **footprint** geoms: the true shape of the faces the pads touch, colliding with the pads only,
  frictionless and with a near-zero stiffness. They carry no load; they exist so that MuJoCo's
  native tactile sensor (which reads depth from the contacts of the pad) sees the real footprint: a
  thin line for round objects, a rectangle for a face. The tactile model scales that footprint by
  the measured grip force.

The pad-side geoms have ``priority = 2``, above the gel's 1, so MuJoCo uses their parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from vtbench.sim.held_tool import Collision

_Y90 = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]  # rotates a z-axis geom onto x
# Grip-point sphere radius: well above the deepest gel indentation (~2 mm at full squeeze), and
# small enough (at most 0.4 of the object's width) that its far side stays inside the object.
GRIP_POINT_RADIUS_M = 0.005
EDGE_RADIUS_M = 0.0015  # the triangular prism's rounded edge (a printed part's edge)
NOMINAL_INDENT_M = 0.0005  # gel indentation used to size round objects' contact strips
ROUND_ROLLING_M = 0.0002  # rolling resistance arm of a round surface on the gel (hysteresis)
# Footprint contacts carry no load: MuJoCo's contact impedance d (solimp) at its minimum makes
# the constraint's regulariser (1 - d) / d times its inertia, so the force is ~1e-4 of what a
# real contact would carry, whatever solref asks for.
FOOTPRINT_SOLIMP = (0.0001, 0.0001, 0.001, 0.5, 2.0)
# contype, conaffinity of the shape: it collides with the table, the stand, the finger links and
# the arm, never with the gel pads.
SHAPE_BITS = (0, Collision.OBJECT | Collision.LINK | Collision.ARM)
PAD_ONLY_BITS = (0, Collision.PAD)  # collide with the gel pads only


@dataclass(frozen=True)
class AdjustObject:
    """One object: SI units; ``shape`` picks the primitive layout built by :func:`add_object`."""

    shape: str  # "tube" | "cylinder" | "hex" | "box" | "prism"
    material: str
    length_m: float  # along the long axis (body x)
    width_m: float  # between the two pad-contact surfaces (body y)
    height_m: float  # extent along the fingers (body z)
    mass_kg: float
    friction: float  # pad-object sliding friction coefficient
    crush_force_n: float | None = None  # pad normal force that breaks it; None: cannot crush
    rgba: tuple[float, float, float, float] = (0.8, 0.5, 0.2, 1.0)

    @property
    def inertia(self) -> np.ndarray:
        """Principal moments (kg m^2) about the body axes, from the shape's standard formulas."""
        m, length, w, h = self.mass_kg, self.length_m, self.width_m, self.height_m
        if self.shape == "tube":  # thin-walled glass tube: the mass sits on the radius
            r = w / 2
            it = m * (r * r / 2 + length * length / 12)
            return np.array([m * r * r, it, it])
        if self.shape in ("cylinder", "hex"):  # a hexagonal prism's moments are close to these
            r = w / 2
            it = m * (3 * r * r + length * length) / 12
            return np.array([m * r * r / 2, it, it])
        if self.shape == "prism":  # equilateral cross-section of side s = height_m
            s = h
            return np.array([m * s * s / 12, *(2 * [m * (s * s / 24 + length * length / 12)])])
        return np.array(
            [m * (w * w + h * h) / 12, m * (length**2 + h * h) / 12, m * (length**2 + w * w) / 12]
        )

    @property
    def surfaces_y(self) -> tuple[float, float]:
        """Body-y positions of the surface the +y pad touches and of the one the -y pad touches."""
        if self.shape == "prism":
            s = self.height_m
            return s * math.sqrt(3) / 6, -s * math.sqrt(3) / 3  # face (inradius), edge
        return self.width_m / 2, -self.width_m / 2

    @property
    def contact_offset_m(self) -> float:
        """Body-y position of the midpoint between the two pad-contact surfaces (prism: < 0)."""
        return sum(self.surfaces_y) / 2

    @property
    def flat_sides(self) -> tuple[bool, bool]:
        """Whether the +y and the -y pad touch a flat face (else a round surface or an edge)."""
        if self.shape in ("box", "hex"):
            return True, True
        if self.shape == "prism":
            return True, False
        return False, False

    @property
    def patch_heights_m(self) -> tuple[float, float]:
        """Extent along the fingers of the contact patch on the +y and on the -y side.

        A flat face: its height. A round surface of radius r pressed ``NOMINAL_INDENT_M`` into the
        gel: the chord 2 sqrt(2 r d). The prism's rounded edge likewise, with its 1.5 mm radius.
        """
        out = []
        for flat in self.flat_sides:
            if flat:
                out.append(self.height_m if self.shape != "hex" else self.width_m / math.sqrt(3))
            else:
                r = EDGE_RADIUS_M if self.shape == "prism" else self.width_m / 2
                out.append(2 * math.sqrt(2 * r * NOMINAL_INDENT_M))
        return out[0], out[1]


def spin_radius(patch_width_m: float, patch_height_m: float, n: int = 64) -> float:
    """Mean distance from its centre of a uniformly loaded rectangle: the torsional lever arm.

    A contact patch slipping in pure spin carries mu * p over its area, so its moment is
    mu * N * mean(r). A line of length l gives l / 4.
    """
    u = ((np.arange(n) + 0.5) / n - 0.5) * patch_width_m
    v = ((np.arange(n) + 0.5) / n - 0.5) * patch_height_m
    return float(np.hypot(*np.meshgrid(u, v)).mean())


# Sizes: the test tube is a standard 16 x 150 mm borosilicate tube, the pencil a hexagonal
# HB pencil, 7 mm across flats (gripped on two flats, 4 mm wide), 175 mm long. The
# cuboid, cylinder and triangular prism are 3-D printed PLA parts (about 30 % infill, effective
# density ~600 kg/m^3). Friction against silicone gel: glass ~1.0, lacquered wood ~0.7, PLA
# 0.5-0.6 (typical published silicone-rubber values; a real gel's depends on its coating).
OBJECTS: dict[str, AdjustObject] = {
    "test_tube": AdjustObject(
        "tube",
        "borosilicate glass",
        0.150,
        0.016,
        0.016,
        0.012,
        1.0,
        crush_force_n=30.0,
        rgba=(0.75, 0.85, 0.9, 0.6),
    ),
    "pencil": AdjustObject(
        "hex",
        "lacquered cedar wood",
        0.175,
        0.007,
        0.0081,
        0.006,
        0.7,
        rgba=(0.95, 0.75, 0.1, 1.0),
    ),
    "cuboid": AdjustObject(
        "box",
        "printed PLA",
        0.100,
        0.012,
        0.006,
        0.0043,
        0.6,
        rgba=(0.2, 0.45, 0.8, 1.0),
    ),
    "cylinder": AdjustObject(
        "cylinder",
        "printed PLA",
        0.100,
        0.012,
        0.012,
        0.0068,
        0.55,
        rgba=(0.25, 0.7, 0.35, 1.0),
    ),
    "triangular_prism": AdjustObject(
        "prism",
        "printed PLA",
        0.100,
        0.020 * math.sqrt(3) / 2,
        0.020,
        0.010,
        0.6,
        rgba=(0.85, 0.3, 0.3, 1.0),
    ),
}
TRAIN_OBJECTS = ("test_tube", "pencil", "cuboid", "cylinder", "triangular_prism")
EVAL_OBJECTS = ("cuboid", "cylinder")


@dataclass
class ObjectHandles:
    """Names the builder created: the body and its two grip-point geoms (+y side, -y side)."""

    body: str
    grip_points: tuple[str, str]
    torsion_m: tuple[float, float]
    rolling_m: tuple[float, float]


def add_object(
    spec: mujoco.MjSpec, obj: AdjustObject, name: str, pad_size_m, solref, solimp, grip_x: float
) -> ObjectHandles:
    """Adds the free object body with its shape, footprint and grip-point geoms.

    ``pad_size_m`` is the sensor's (length along the finger, width across it): the contact patch
    is the object's face or line clipped to the pad. ``grip_x`` is the body-x position of the
    pads' centres (the grip points). It is fixed at build time: MuJoCo's collision mid-phase keeps
    a bounding-volume tree of each body's geoms in the body frame, so geoms cannot move at reset.
    """
    body = spec.worldbody.add_body(name=name, pos=[0.0, 0.0, 0.3])
    body.add_freejoint(name=f"{name}_free")
    body.explicitinertial = True
    body.mass = obj.mass_kg
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = obj.inertia.tolist()

    def geom(gname, gtype, size, pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), layer="shape"):
        g = body.add_geom(
            name=f"{name}/{layer}_{gname}",
            type=gtype,
            size=list(size),
            pos=list(pos),
            quat=list(quat),
            rgba=list(obj.rgba),
            mass=0.0,
        )
        if layer == "shape":
            g.contype, g.conaffinity = SHAPE_BITS
            g.friction = [0.6, 0.005, 0.0001]
        else:  # footprint: pads only, carries no load
            g.contype, g.conaffinity = PAD_ONLY_BITS
            g.priority = 2
            g.condim = 1
            g.solimp = list(FOOTPRINT_SOLIMP)
            g.group = 3
        return g

    length, w, h = obj.length_m, obj.width_m, obj.height_m
    for layer in ("shape", "footprint"):
        if obj.shape == "box":
            geom("body", mujoco.mjtGeom.mjGEOM_BOX, (length / 2, w / 2, h / 2), layer=layer)
        elif obj.shape == "cylinder":
            geom(
                "body",
                mujoco.mjtGeom.mjGEOM_CYLINDER,
                (w / 2, length / 2, 0),
                quat=_Y90,
                layer=layer,
            )
        elif obj.shape == "hex":  # three boxes rotated by 60 degrees make the hexagonal prism
            face = w / math.sqrt(3)
            for i in range(3 if layer == "shape" else 1):
                ang = i * math.pi / 3
                geom(
                    f"flats{i}",
                    mujoco.mjtGeom.mjGEOM_BOX,
                    (length / 2, w / 2, face / 2),
                    quat=(math.cos(ang / 2), math.sin(ang / 2), 0, 0),
                    layer=layer,
                )
        elif obj.shape == "tube":
            # Open rim at -x (the held end), round bottom at +x: a cylinder up to the bottom's
            # centre and a sphere there.
            r = w / 2
            straight = length - r
            geom(
                "wall",
                mujoco.mjtGeom.mjGEOM_CYLINDER,
                (r, straight / 2, 0),
                pos=(-length / 2 + straight / 2, 0, 0),
                quat=_Y90,
                layer=layer,
            )
            if layer == "shape":
                geom("bottom", mujoco.mjtGeom.mjGEOM_SPHERE, (r, 0, 0), pos=(length / 2 - r, 0, 0))
        elif obj.shape == "prism":
            _add_prism(spec, body, obj, name, geom, layer)
        else:  # pragma: no cover - the table above is the only source of shapes
            raise ValueError(f"unknown shape {obj.shape!r}")

    pad_len, pad_width = pad_size_m
    torsion = tuple(
        obj.friction * spin_radius(pad_width, min(ph, pad_len)) for ph in obj.patch_heights_m
    )
    # Rolling (tilting) resistance: a flat face tips only about its edge (arm: half its height),
    # a round surface rolls against the gel's hysteresis alone.
    rolling = tuple(
        min(ph, pad_len) / 2 if flat else ROUND_ROLLING_M
        for ph, flat in zip(obj.patch_heights_m, obj.flat_sides, strict=True)
    )
    grips = []
    radius = min(GRIP_POINT_RADIUS_M, 0.4 * obj.width_m)
    for side, y in zip(("pos", "neg"), obj.surfaces_y, strict=True):
        inward = -1.0 if y > 0 else 1.0
        g = body.add_geom(
            name=f"{name}/grip_{side}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[radius, 0, 0],
            pos=[grip_x, y + inward * radius, 0.0],
            rgba=[1, 0, 0, 1],
            mass=0.0,
            group=3,
        )
        g.contype, g.conaffinity = PAD_ONLY_BITS
        g.priority = 2
        g.condim = 6
        g.friction = [obj.friction, torsion[len(grips)], rolling[len(grips)]]
        g.solref = list(solref)
        g.solimp = list(solimp)
        grips.append(g.name)
    return ObjectHandles(name, (grips[0], grips[1]), torsion, rolling)


def _add_prism(spec, body, obj: AdjustObject, name: str, geom, layer: str) -> None:
    """Equilateral prism: one face toward +y (one pad), the opposite edge toward -y (other pad).

    Three thin face slabs make the shape; the edge the pad touches is rounded (radius 1.5 mm, as on
    a printed part): a capsule. The footprint is the +y face slab and that capsule; a visual mesh
    shows the solid.
    """
    s, length = obj.height_m, obj.length_m
    inr, circ = obj.surfaces_y[0], -obj.surfaces_y[1]
    t = 0.002  # slab thickness
    edge_r = EDGE_RADIUS_M
    geom(
        "face",
        mujoco.mjtGeom.mjGEOM_BOX,
        (length / 2, t / 2, s / 2),
        pos=(0, inr - t / 2, 0),
        layer=layer,
    )
    geom(
        "edge",
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        (edge_r, length / 2 - edge_r, 0),
        pos=(0, -circ + edge_r, 0),
        quat=_Y90,
        layer=layer,
    )
    if layer != "shape":
        return
    for sign in (1.0, -1.0):  # the two slanted faces, from the edge to the face's corners
        a, b = np.array([-circ, 0.0]), np.array([inr, sign * s / 2])
        mid, d = (a + b) / 2, b - a
        normal = np.array([d[1], -d[0]]) / np.linalg.norm(d)
        if normal @ mid < 0:
            normal = -normal
        centre = mid - normal * t / 2
        ang = math.atan2(d[1], d[0])  # rotation about x taking the slab's y onto the face
        geom(
            f"side{int(sign > 0)}",
            mujoco.mjtGeom.mjGEOM_BOX,
            (length / 2 - 0.001, np.linalg.norm(d) / 2 - 0.002, t / 2),
            pos=(0, centre[0], centre[1]),
            quat=(math.cos(ang / 2), math.sin(ang / 2), 0, 0),
        )
    verts = []
    for x in (-length / 2, length / 2):
        verts += [[x, inr, s / 2], [x, inr, -s / 2], [x, -circ, 0.0]]
    faces = [0, 1, 2, 3, 5, 4, 0, 3, 4, 0, 4, 1, 1, 4, 5, 1, 5, 2, 2, 5, 3, 2, 3, 0]
    spec.add_mesh(name=f"{name}_mesh", uservert=np.ravel(verts).tolist(), userface=faces)
    body.add_geom(
        name=f"{name}/visual",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=f"{name}_mesh",
        rgba=list(obj.rgba),
        contype=0,
        conaffinity=0,
        group=1,
        mass=0.0,
    )
