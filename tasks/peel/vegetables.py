"""The vegetables of VT-Peel-v0: their table of properties and their geometry.

A vegetable is a smooth body of revolution about a (possibly bent) axis with a radius profile
``r(s)`` along the axis coordinate ``s`` in [0, L]:

    r(s) = r_lin(s) * sqrt(1 - bulge * (2 s / L - 1)^2),   r_lin linear from ``r_start`` to ``r_end``.

``bulge`` = 0 gives a straight cone or cylinder (carrot, cucumber), ``bulge`` near 1 an ellipsoid-like
root (radish). The vegetable rests on the board: a cone lies on its bottom generator (its axis tilts
with the taper), a bulging root touches at its thickest point (its ends lift), and an arched one
(``arch_m`` > 0) touches in the middle with both ends raised by ``arch_m``. ``sweep_m`` is the
sagitta of a bend in the board plane (a curved cucumber or yam lying on its side).

Vegetable frame (the mocap body's frame): origin at the centre of the vegetable's footprint on the
board top, +y along the axis from ``s = 0`` to ``s = L``, +z up, x lateral.

Collision geometry is a chain of capsules whose top generators are chords of the ridge curve (the
vegetable's highest line, which carries the skin strip). Consecutive capsules therefore meet
exactly on the ridge, with no step for the blade to catch on, whatever the taper or bend; off the
ridge the mismatch between neighbouring capsules is well under 0.1 mm across the strip. The
cameras see the same chain as one mesh (:func:`visual_mesh`), which software rendering draws in one
call instead of one per capsule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Vegetable:
    """One vegetable: geometry (m), skin properties and contact properties.

    ``band_n`` is the skin's peeling band: the blade's normal force (N) at which the skin parts from
    the flesh (lower bound) and at which the blade bites into the flesh instead (upper bound).
    ``skin_m`` is the skin thickness, which sets the width a straight blade takes off a curved
    surface: ``w = 2 sqrt(2 R skin)`` for local radius ``R``.
    """

    length_m: float
    r_start_m: float
    r_end_m: float
    bulge: float
    arch_m: float
    sweep_m: float
    band_n: tuple[float, float]
    skin_m: float
    friction: float
    mass_kg: float
    skin_rgba: tuple[float, float, float, float]
    flesh_rgba: tuple[float, float, float, float]
    note: str

    def radius(self, s):
        s = np.asarray(s, dtype=float)
        u = 2.0 * s / self.length_m - 1.0
        r_lin = self.r_start_m + (self.r_end_m - self.r_start_m) * s / self.length_m
        return r_lin * np.sqrt(np.clip(1.0 - self.bulge * u * u, 0.02, 1.0))

    def axis(self, s) -> np.ndarray:
        """Axis points (..., 3) in the vegetable frame."""
        s = np.asarray(s, dtype=float)
        u = 2.0 * s / self.length_m - 1.0
        r_lin = self.r_start_m + (self.r_end_m - self.r_start_m) * s / self.length_m
        # Bottom generator on the board for a cone; bulging roots touch at their widest point.
        z = r_lin + self.arch_m * u * u
        x = self.sweep_m * (1.0 - u * u)
        y = s - 0.5 * self.length_m
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1)

    def ridge_x(self, s: float) -> float:
        """Lateral position of the ridge (and of the axis) at axis coordinate s."""
        u = 2.0 * s / self.length_m - 1.0
        return self.sweep_m * (1.0 - u * u)

    def ridge(self, s) -> np.ndarray:
        """Ridge points (..., 3): the top of the vegetable above its axis."""
        p = self.axis(s).copy()
        p[..., 2] += self.radius(s)
        return p

    def strip_range(self) -> tuple[float, float]:
        """Axis interval (s0, s1) of the target strip: the middle 60 % of the length, at most 12 cm."""
        half = 0.5 * min(0.6 * self.length_m, 0.12)
        mid = 0.5 * self.length_m
        return mid - half, mid + half

    def cut_width(self, s) -> np.ndarray:
        """Width (m) a straight blade takes off at axis coordinate s: 2 sqrt(2 R skin)."""
        return 2.0 * np.sqrt(2.0 * self.radius(s) * self.skin_m)


# Sizes of commercial produce; skin-peeling bands are model parameters ordered by skin toughness
# (the yam's thin, slippery skin lowest, the carrot's and radish's firm skins highest).
VEGETABLES: dict[str, Vegetable] = {
    "cucumber": Vegetable(
        length_m=0.22,
        r_start_m=0.0175,
        r_end_m=0.016,
        bulge=0.25,
        arch_m=0.002,
        sweep_m=0.006,
        band_n=(1.0, 3.0),
        skin_m=0.0006,
        friction=0.30,
        mass_kg=0.30,
        skin_rgba=(0.16, 0.38, 0.12, 1.0),
        flesh_rgba=(0.80, 0.90, 0.62, 1.0),
        note="slender, slightly curved, waxy skin",
    ),
    "chinese_yam": Vegetable(
        length_m=0.30,
        r_start_m=0.0165,
        r_end_m=0.0145,
        bulge=0.15,
        arch_m=0.003,
        sweep_m=0.010,
        band_n=(0.6, 2.0),
        skin_m=0.0004,
        friction=0.20,
        mass_kg=0.35,
        skin_rgba=(0.55, 0.42, 0.30, 1.0),
        flesh_rgba=(0.95, 0.93, 0.86, 1.0),
        note="long, thin, curved; thin slimy skin",
    ),
    "radish": Vegetable(
        length_m=0.14,
        r_start_m=0.034,
        r_end_m=0.032,
        bulge=0.85,
        arch_m=0.0,
        sweep_m=0.0,
        band_n=(1.5, 3.8),
        skin_m=0.0007,
        friction=0.35,
        mass_kg=0.45,
        skin_rgba=(0.72, 0.12, 0.18, 1.0),
        flesh_rgba=(0.96, 0.92, 0.92, 1.0),
        note="short, bulging root: a strongly convex ridge",
    ),
    "carrot": Vegetable(
        length_m=0.19,
        r_start_m=0.0175,
        r_end_m=0.009,
        bulge=0.1,
        arch_m=0.0,
        sweep_m=0.003,
        band_n=(2.0, 4.6),
        skin_m=0.0005,
        friction=0.40,
        mass_kg=0.12,
        skin_rgba=(0.90, 0.45, 0.08, 1.0),
        flesh_rgba=(1.0, 0.62, 0.25, 1.0),
        note="strong taper: the ridge falls 17 mm along the strip",
    ),
    "white_daikon": Vegetable(
        length_m=0.30,
        r_start_m=0.031,
        r_end_m=0.026,
        bulge=0.3,
        arch_m=0.0,
        sweep_m=0.004,
        band_n=(1.2, 3.6),
        skin_m=0.0008,
        friction=0.35,
        mass_kg=0.90,
        skin_rgba=(0.93, 0.93, 0.88, 1.0),
        flesh_rgba=(1.0, 1.0, 0.97, 1.0),
        note="thick, long, gently tapered",
    ),
}

TRAIN_OBJECTS = ("cucumber", "chinese_yam", "radish", "carrot", "white_daikon")
EVAL_OBJECTS = ("cucumber", "chinese_yam", "radish")


def capsule_chain(veg: Vegetable, segments: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Capsules (from, to, radius) whose top generators are chords of the ridge curve."""
    s = np.linspace(0.0, veg.length_m, segments + 1)
    top = veg.ridge(s)
    out = []
    up = np.array([0.0, 0.0, 1.0])
    for k in range(segments):
        a, b = top[k], top[k + 1]
        d = (b - a) / np.linalg.norm(b - a)
        n = up - (up @ d) * d
        n /= np.linalg.norm(n)
        r = float(veg.radius(0.5 * (s[k] + s[k + 1])))
        out.append((a - r * n, b - r * n, r))
    return out


def visual_mesh(veg: Vegetable, segments: int):
    """The capsule chain as one triangle mesh (trimesh), in the vegetable frame.

    The capsules are tessellated like the arena's round primitives (16 slices, 8 stacks) and kept
    as overlapping closed pieces: what a camera sees is the same surface as the collision chain.
    """
    import trimesh

    pieces = []
    for a, b, r in capsule_chain(veg, segments):
        axis = b - a
        length = float(np.linalg.norm(axis))
        piece = trimesh.creation.capsule(height=length, radius=r, count=[16, 8])
        transform = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
        transform[:3, 3] = 0.5 * (a + b)
        piece.apply_transform(transform)
        pieces.append(piece)
    return trimesh.util.concatenate(pieces)


def object_table() -> str:
    """The object table of the env page (markdown), rendered from ``VEGETABLES``."""
    from vtbench.tasks.peel.skin import SkinStrip

    lines = [
        "| object | role | length (mm) | radius start / end (mm) | bulge | arch / sweep (mm) "
        "| strip (mm) | band F_lo-F_hi (N) | skin (mm) | friction | mass (kg) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, v in VEGETABLES.items():
        role = "train, eval" if name in EVAL_OBJECTS else "train"
        s0, s1 = v.strip_range()
        width = SkinStrip(v, 1, 1).width
        lines.append(
            f"| {name} | {role} | {1e3 * v.length_m:.0f} | {1e3 * v.r_start_m:.1f} / "
            f"{1e3 * v.r_end_m:.1f} | {v.bulge:.2f} | {1e3 * v.arch_m:.0f} / {1e3 * v.sweep_m:.0f} "
            f"| {1e3 * (s1 - s0):.0f} x {1e3 * width:.1f} | {v.band_n[0]:.1f}-{v.band_n[1]:.1f} "
            f"| {1e3 * v.skin_m:.1f} | {v.friction:.2f} | {v.mass_kg:.2f} |"
        )
    return "\n".join(lines)
