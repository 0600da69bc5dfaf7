"""Objects of the wipe family: procedural surfaces, their collision geometry and the mark grid.

Every object is described in its own frame: origin at the centre of its base (the pedestal top), +z
up, -x toward the robot. Its marked region is a rectangle in surface coordinates (u, v):

- vases (surfaces of revolution r(z)): u = azimuth (rad, 0 = the side facing the robot), v = height
  above the base (m). Surface point ``p = r(z) e(u) + z ez`` with ``e(u) = (-cos u, -sin u, 0)``;
- plate (flat, facing up): u = local y, v = local x (m), on the plate's top face;
- whiteboard (flat, facing the robot): u = local y, v = local z (m), on the board's front face.

Collision geometry is what the tool can touch: a vase is a stack of convex frustum meshes
("bands") between profile samples 5 mm apart, so MuJoCo's convex collision is exact for each band and
the stack follows the profile (its chord error is below 0.1 mm); the plate is one convex revolved
mesh; the whiteboard a box. Visual meshes are smooth surfaces of revolution built with trimesh.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import trimesh

KIND_VASE, KIND_PLATE, KIND_BOARD = 0, 1, 2
N_PROFILE_SAMPLES = 9  # profile radii published in the privileged vector
PROFILE_MARGIN_M = 0.016  # the published samples span the band +- this margin


def pchip(x: np.ndarray, y: np.ndarray):
    """Monotone piecewise-cubic Hermite interpolant (Fritsch-Carlson): no overshoot between knots.

    Returns ``f(q) -> (value, derivative)``; q outside [x0, xn] is clamped.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    h = np.diff(x)
    delta = np.diff(y) / h
    d = np.zeros_like(y)
    for k in range(1, len(x) - 1):
        if delta[k - 1] * delta[k] > 0:
            w1, w2 = 2 * h[k] + h[k - 1], h[k] + 2 * h[k - 1]
            d[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k])
    d[0], d[-1] = delta[0], delta[-1]

    def f(q):
        q = np.clip(np.asarray(q, float), x[0], x[-1])
        k = np.clip(np.searchsorted(x, q, side="right") - 1, 0, len(x) - 2)
        t = (q - x[k]) / h[k]
        t2, t3 = t * t, t * t * t
        h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2
        val = h00 * y[k] + h10 * h[k] * d[k] + h01 * y[k + 1] + h11 * h[k] * d[k + 1]
        dh00, dh10, dh01, dh11 = 6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t
        der = (dh00 * y[k] + dh01 * y[k + 1]) / h[k] + dh10 * d[k] + dh11 * d[k + 1]
        return val, der

    return f


@dataclass(frozen=True)
class WipeObject:
    """One object: its geometry, its mark band and the physical properties of its surface.

    ``force_band`` (N) is the tool-surface normal force that erases its marks; ``erase_length_m`` the
    sliding distance (under the band force) that removes a cell's ink; ``friction`` the sponge-surface
    sliding friction coefficient.
    """

    name: str
    kind: int
    description: str
    rgba: tuple[float, float, float, float]
    friction: float
    force_band: tuple[float, float]
    erase_length_m: float
    u_range: tuple[float, float]
    v_range: tuple[float, float]
    profile: tuple[tuple[float, float], ...] = ()  # vases: (z, r) knots in metres
    # plate: (radius, thickness); board: (half x, half y, half z, lift above the pedestal)
    size: tuple[float, ...] = ()
    footprint_m: float = 0.05  # half-size of the pedestal under it
    extra: dict = field(default_factory=dict)

    # -- geometry ------------------------------------------------------------------------------
    @property
    def height(self) -> float:
        if self.kind == KIND_VASE:
            return self.profile[-1][0]
        if self.kind == KIND_PLATE:
            return self.size[1]
        return self.size[3] + 2 * self.size[2]

    def radius_fn(self):
        z, r = np.array(self.profile).T
        return pchip(z, r)

    def surface(self, u, v):
        """Object-frame points, outward normals and unit v-tangents at (u, v) arrays, each (..., 3)."""
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        shape = np.broadcast(u, v).shape
        u = np.broadcast_to(u, shape)
        v = np.broadcast_to(v, shape)
        if self.kind == KIND_VASE:
            r, dr = self.radius_fn()(v)
            e = np.stack([-np.cos(u), -np.sin(u), np.zeros(shape)], -1)
            ez = np.array([0.0, 0.0, 1.0])
            p = r[..., None] * e + v[..., None] * ez
            n = e - dr[..., None] * ez
            t = dr[..., None] * e + ez
        elif self.kind == KIND_PLATE:
            top = self.size[1]
            p = np.stack([v, u, np.full(shape, top)], -1)
            n = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (*shape, 3)).copy()
            t = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (*shape, 3)).copy()
        else:
            hx = self.size[0]
            p = np.stack([np.full(shape, -hx), u, v], -1)
            n = np.broadcast_to(np.array([-1.0, 0.0, 0.0]), (*shape, 3)).copy()
            t = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (*shape, 3)).copy()
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        t = t / np.linalg.norm(t, axis=-1, keepdims=True)
        return p, n, t

    def profile_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Heights and radii published to the expert.

        Flat objects publish their face offset instead of radii: the plate's top height, the
        board's front-face distance from its mid-plane.
        """
        lo, hi = self.v_range
        z = np.linspace(lo - PROFILE_MARGIN_M, hi + PROFILE_MARGIN_M, N_PROFILE_SAMPLES)
        if self.kind == KIND_PLATE:
            return z, np.full_like(z, self.size[1])
        if self.kind == KIND_BOARD:
            return z, np.full_like(z, self.size[0])
        return z, self.radius_fn()(z)[0]

    # -- meshes --------------------------------------------------------------------------------
    def visual_mesh(self, sections: int = 48, rings: int = 40) -> trimesh.Trimesh | None:
        """Smooth visual surface (trimesh revolve of the profile at ``rings`` heights); None for
        the box whiteboard. 48 sections keep the chords within 0.13 mm of the widest vase's
        circle; the triangle count is what software rendering pays for."""
        if self.kind == KIND_VASE:
            f = self.radius_fn()
            z = np.linspace(0.0, self.height, rings)
            r = f(z)[0]
            line = np.column_stack(
                [np.concatenate([[0.0], r, [0.0]]), np.concatenate([[0.0], z, [self.height]])]
            )
            return trimesh.creation.revolve(line, sections=sections)
        if self.kind == KIND_PLATE:
            return trimesh.creation.revolve(self.plate_profile(), sections=sections)
        return None

    def plate_profile(self) -> np.ndarray:
        """(r, z) outline of the plate: a flat top with a chamfered rim (convex)."""
        radius, top = self.size
        return np.array(
            [[0.0, 0.0], [radius, 0.0], [radius + 0.004, 0.004], [radius - 0.012, top], [0.0, top]]
        )

    def collision_pieces(
        self,
        sections: int = 48,
        ring_dz: float = 0.003,
        band_dz: float = 0.005,
        overlap: float = 0.002,
        chamfer: float = 0.6,
    ):
        """Vase: convex pieces (vertices (n, 3), faces (m, 3)) whose union is the profile solid.

        Where the profile r(z) is concave the solid of revolution is convex and one piece covers the
        whole stretch (rings every ``ring_dz``); where it is convex (a waist, a flared lip) the solid
        is cut into frustum bands ``band_dz`` tall. Each piece reaches ``overlap`` past its
        neighbours, its surface continued along its tangent and receding inward by ``chamfer``
        per metre past the seam (1.2 mm at the far end): the internal end caps lie inside the
        neighbours, deeper than any contact penetration, so a tool edge crossing a seam meets a
        side surface, never a cap (with a tangent-only overlap, an edge pressed 0.4 mm into a
        waist's flank near the far end of an overlap found a cap closer and was kicked sideways). Ring vertices
        sit on circles circumscribing the smooth one (facet mid-points on r): the polygonal surface
        is never inside the visual one, its error is r (1/cos(pi/n) - 1), under 0.1 mm here.
        """
        f = self.radius_fn()
        n = max(2, round(self.height / 0.001))
        z = np.linspace(0.0, self.height, n + 1)
        r = f(z)[0]
        curv = np.gradient(np.gradient(r, z), z)
        concave = curv <= 2.0  # 1/m: allows facet-level roundoff
        # Group consecutive samples into runs of equal convexity, then cut convex-profile runs.
        cuts = [0.0]
        k = 0
        while k < n:
            j = k
            while j < n and concave[j] == concave[k]:
                j += 1
            if concave[k]:
                cuts.append(z[j])
            else:
                nb = max(1, round((z[j] - z[k]) / band_dz))
                cuts.extend(np.linspace(z[k], z[j], nb + 1)[1:].tolist())
            k = j
        cuts = sorted(set(np.round(cuts, 6)))
        ang = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
        scale = 1.0 / np.cos(np.pi / sections)
        pieces = []
        for a, b in itertools.pairwise(cuts):
            if b - a < 1e-4:
                continue
            lo = max(0.0, a - overlap)
            hi = min(self.height, b + overlap)
            m = max(1, round((hi - lo) / ring_dz))
            zz = np.linspace(lo, hi, m + 1)
            # Inside [a, b] the profile itself; past the ends its tangent line, so the overlap
            # continues this piece's own surface (and the piece stays convex).
            rr = f(np.clip(zz, a, b))[0]
            for end, sign in ((a, -1), (b, 1)):
                val, der = f(end)
                past = (zz - end) * sign > 0
                rr[past] = val + der * (zz[past] - end) - chamfer * np.abs(zz[past] - end)
            rings = [
                np.column_stack(
                    [ri * scale * np.cos(ang), ri * scale * np.sin(ang), np.full(sections, zi)]
                )
                for zi, ri in zip(zz, rr, strict=True)
            ]
            verts = np.vstack(rings)
            faces = np.asarray(trimesh.convex.convex_hull(verts).faces)
            pieces.append((verts, faces))
        return pieces


# Vases: heights and radii of small decorative vases (16-20 cm tall, 3-6 cm radius); glazed
# ceramic, sponge-on-glaze sliding friction 0.45-0.55 (dry); a light vase tolerates less pressure.
# Mark bands cover 50 degrees of azimuth on the side facing the robot and 3 cm of height where the
# profiles differ most. Plate: a porcelain charger plate; whiteboard: a melamine dry-erase board.
OBJECTS: dict[str, WipeObject] = {
    o.name: o
    for o in (
        WipeObject(
            "vase_blue",
            KIND_VASE,
            "slim, nearly cylindrical porcelain vase (tightest curvature)",
            (0.18, 0.33, 0.72, 1.0),
            friction=0.45,
            force_band=(1.0, 6.0),
            erase_length_m=0.010,
            u_range=(-0.44, 0.44),
            v_range=(0.055, 0.085),
            profile=(
                (0.0, 0.026),
                (0.01, 0.030),
                (0.05, 0.033),
                (0.09, 0.034),
                (0.13, 0.031),
                (0.16, 0.022),
                (0.185, 0.017),
                (0.20, 0.020),
            ),
            footprint_m=0.04,
        ),
        WipeObject(
            "vase_white",
            KIND_VASE,
            "bulbous vase: the band spans the belly (normal tilts +-20 deg)",
            (0.9, 0.9, 0.87, 1.0),
            friction=0.5,
            force_band=(1.5, 8.0),
            erase_length_m=0.012,
            u_range=(-0.44, 0.44),
            v_range=(0.055, 0.085),
            profile=(
                (0.0, 0.035),
                (0.02, 0.047),
                (0.05, 0.059),
                (0.075, 0.062),
                (0.10, 0.056),
                (0.13, 0.036),
                (0.15, 0.022),
                (0.165, 0.020),
                (0.17, 0.024),
            ),
            footprint_m=0.05,
        ),
        WipeObject(
            "vase_green",
            KIND_VASE,
            "conical vase widening upward (10 deg taper), matte glaze",
            (0.22, 0.55, 0.32, 1.0),
            friction=0.55,
            force_band=(2.0, 9.0),
            erase_length_m=0.014,
            u_range=(-0.44, 0.44),
            v_range=(0.055, 0.085),
            profile=((0.0, 0.030), (0.075, 0.043), (0.15, 0.056), (0.155, 0.058), (0.16, 0.056)),
            footprint_m=0.045,
        ),
        WipeObject(
            "vase_red",
            KIND_VASE,
            "waisted vase: the band spans the concave waist",
            (0.72, 0.16, 0.15, 1.0),
            friction=0.5,
            force_band=(1.5, 7.0),
            erase_length_m=0.012,
            u_range=(-0.44, 0.44),
            v_range=(0.065, 0.095),
            profile=(
                (0.0, 0.040),
                (0.02, 0.046),
                (0.05, 0.042),
                (0.065, 0.0375),
                (0.08, 0.0355),
                (0.095, 0.0375),
                (0.11, 0.042),
                (0.15, 0.050),
                (0.17, 0.046),
                (0.18, 0.048),
            ),
            footprint_m=0.05,
        ),
        WipeObject(
            "plate",
            KIND_PLATE,
            "porcelain charger plate lying flat, marks on its top face",
            (0.95, 0.94, 0.9, 1.0),
            friction=0.4,
            force_band=(2.0, 10.0),
            erase_length_m=0.012,
            u_range=(-0.03, 0.03),
            v_range=(-0.015, 0.015),
            size=(0.10, 0.014),
            footprint_m=0.11,
        ),
        WipeObject(
            "whiteboard",
            KIND_BOARD,
            "upright dry-erase board facing the robot",
            (0.97, 0.97, 0.97, 1.0),
            friction=0.3,
            force_band=(1.0, 6.0),
            erase_length_m=0.008,
            u_range=(-0.03, 0.03),
            v_range=(0.065, 0.095),
            size=(0.006, 0.10, 0.07, 0.02),
            footprint_m=0.05,
        ),
    )
}

TRAIN_OBJECTS = ("vase_blue", "vase_white", "vase_green", "vase_red", "plate", "whiteboard")
EVAL_OBJECTS = ("vase_blue", "vase_white", "vase_green", "vase_red")
