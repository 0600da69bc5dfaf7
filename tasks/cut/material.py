"""The cutting material model: a stack of layers in the cut plane that give way under the blade.

MuJoCo has no fracture, so the cut is an explicit model driven by measured contact quantities,
updated once per control step (``CutMaterial.update``):

* **Layers.** The object's cross-section in the cut plane (a disc of radius ``R``, or a ring for a
  hollow pepper) is sliced into horizontal layers of thickness ``h`` from the top down. The uncut
  material under the blade is a real collision geom (the *cut front*: a disc of the cross-section
  on a vertical spring, see the task) whose crest sits on the current layer; the blade presses on it
  through an ordinary MuJoCo contact, and the front moves down as layers fail. After the last layer
  the front drops below the board top, so the board stops the blade.
* **Resistance.** A layer fails when the blade's normal contact force on the front exceeds the
  layer's resistance, the force needed to drive the edge through the material it engages: the
  engaged edge length times a cutting force per unit edge length (N/m, a toughness-like property),
  ``R_push = q_skin * (chord_outer - chord_inner) + q_core * chord_inner``, with the chords of the
  outer surface and of the skin's inner surface at the layer's height. Skin is tougher than flesh,
  and a hollow pepper has ``q_core = 0`` (only its wall resists). A round object therefore needs a
  rising force while the engaged chord grows, a peak near the middle (or at a skin) and a falling
  one toward the bottom.
* **Sawing.** Slicing lowers the push force needed (a blade drawn along its edge cuts with less
  normal force: the slice/push effect). The resistance is multiplied by
  ``f(v) = f_min + (1 - f_min) * exp(-v / v_saw)`` of the blade's smoothed speed ``v`` along its
  edge relative to the object, so pushing straight down needs ``1 / f_min`` (about 2.2x) the force
  of a well-sawn cut.
* **Elastic failure.** The front is elastic with stiffness ``k`` (the flesh compresses before it
  fractures). When the measured force ``F`` exceeds the current layer's effective resistance, that
  layer fails and the elastic load it carried drops by ``k * h``; further layers fail in the same
  step while the predicted load ``F - j k h`` still exceeds theirs (at most
  ``max_layers_per_step``). So the force builds up, layers give way, the load stays near the
  resistance while the blade advances and falls when the last layers go. The flesh under the edge
  is compressed by ``F / k``, so the edge can reach the board before the last layers have failed:
  an edge pressing on the front within ``pinch_m`` of the board pinches the remaining layers through.

Too little force makes no progress (``F <= R_eff``); too much damages: ``crushed`` when the force
on the object exceeds its crush force for ``crush_s``, ``stuck`` when it is pushed much harder than
a sawn cut needs without progress for ``stuck_s``, and the tactile sensor's damage limit when the
knife's load on the pads is excessive (the env's rule).

The model is pure numpy and independent of MuJoCo, so it can be tested on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Vegetable:
    """One cuttable object: geometry, cutting resistance and damage limits (SI units).

    ``q_skin`` / ``q_core``: cutting force per metre of engaged edge for the skin (or wall) and the
    inner flesh (N/m). ``stiffness``: contact stiffness of the flesh under the blade (N/m).
    ``crush_n``: normal force on the object beyond which it is crushed instead of cut.
    """

    name: str
    diameter: float
    length: float
    skin: float
    q_skin: float
    q_core: float
    stiffness: float
    crush_n: float
    mass: float
    rgba: tuple[float, float, float, float]
    description: str

    @property
    def radius(self) -> float:
        return self.diameter / 2


@dataclass(frozen=True)
class Knife:
    """A knife held by its handle between the pads; the blade hangs below the handle (SI units).

    The handle is a box squeezed across ``handle_thickness``; the blade is a thin plate in the
    hand's x-z plane whose straight bottom edge runs along the hand x axis. ``edge_factor`` scales every
    layer's resistance (a thinner, sharper blade wedges the material apart with less force).
    """

    name: str
    handle_length: float  # along the blade (hand x)
    handle_thickness: float  # between the pads (hand y)
    handle_height: float  # along the fingers (hand z)
    handle_above_tcp: float  # how far the handle's top reaches above the TCP toward the palm
    blade_length: float
    blade_height: float
    blade_thickness: float
    edge_factor: float
    handle_mass: float
    blade_mass: float
    description: str

    @property
    def mass(self) -> float:
        return self.handle_mass + self.blade_mass

    @property
    def edge_offset(self) -> float:
        """Distance from the TCP to the blade edge along the approach axis (hand +z)."""
        return self.handle_height - self.handle_above_tcp + self.blade_height


# Sizes and masses are typical supermarket produce; the cutting forces per unit edge length are
# chosen so that push-cutting forces (no sawing) land in the range reported for kitchen knives on
# fresh produce (a few newtons for banana, 10-20 N for dense roots) and order the objects by
# toughness. Crush forces: a banana or a thin-walled pepper squashes under about 10 N.
VEGETABLES: dict[str, Vegetable] = {
    v.name: v
    for v in (
        Vegetable(
            "cucumber",
            diameter=0.036,
            length=0.18,
            skin=0.0015,
            q_skin=520.0,
            q_core=260.0,
            stiffness=4000.0,
            crush_n=30.0,
            mass=0.18,
            rgba=(0.18, 0.45, 0.16, 1.0),
            description="firm watery flesh, waxy skin",
        ),
        Vegetable(
            "chinese_yam",
            diameter=0.042,
            length=0.20,
            skin=0.001,
            q_skin=450.0,
            q_core=360.0,
            stiffness=6000.0,
            crush_n=40.0,
            mass=0.30,
            rgba=(0.62, 0.5, 0.36, 1.0),
            description="dense starchy flesh, thin skin (Dioscorea polystachya)",
        ),
        Vegetable(
            "carrot",
            diameter=0.030,
            length=0.17,
            skin=0.0008,
            q_skin=700.0,
            q_core=560.0,
            stiffness=9000.0,
            crush_n=60.0,
            mass=0.11,
            rgba=(0.93, 0.45, 0.1, 1.0),
            description="the toughest: hard crunchy root",
        ),
        Vegetable(
            "pepper",
            diameter=0.034,
            length=0.15,
            skin=0.003,
            q_skin=420.0,
            q_core=0.0,
            stiffness=2500.0,
            crush_n=12.0,
            mass=0.05,
            rgba=(0.2, 0.6, 0.12, 1.0),
            description="long green pepper: hollow, a 3 mm wall, collapses under a hard push",
        ),
        Vegetable(
            "banana",
            diameter=0.034,
            length=0.18,
            skin=0.0025,
            q_skin=260.0,
            q_core=70.0,
            stiffness=1500.0,
            crush_n=9.0,
            mass=0.15,
            rgba=(0.95, 0.82, 0.25, 1.0),
            description="unpeeled: fibrous peel around very soft flesh, squashes easily",
        ),
    )
}

KNIVES: dict[str, Knife] = {
    k.name: k
    for k in (
        Knife(
            "knife",
            handle_length=0.05,
            handle_thickness=0.034,
            handle_height=0.033,
            handle_above_tcp=0.008,
            blade_length=0.13,
            blade_height=0.055,
            blade_thickness=0.002,
            edge_factor=1.0,
            handle_mass=0.03,
            blade_mass=0.12,
            description="training knife: 130 x 55 mm blade, 2 mm thick, below a 34 mm handle",
        ),
        Knife(
            "small_knife",
            handle_length=0.04,
            handle_thickness=0.029,
            handle_height=0.030,
            handle_above_tcp=0.006,
            blade_length=0.09,
            blade_height=0.046,
            blade_thickness=0.0015,
            edge_factor=0.85,
            handle_mass=0.02,
            blade_mass=0.055,
            description="unseen knife: 90 x 46 mm blade, 1.5 mm thick, below a 29 mm handle",
        ),
    )
}


@dataclass(frozen=True)
class MaterialParams:
    """Parameters of the layer model shared by every object."""

    layer_m: float = 0.0005
    saw_floor: float = 0.45  # f_min: resistance fraction left with fast sawing
    saw_speed: float = 0.03  # v_saw (m/s)
    saw_smoothing_s: float = 0.15  # time constant of the smoothed sawing speed
    max_layers_per_step: int = 10
    stuck_ratio: float = 1.5  # "very hard": this many times the sawn resistance ...
    stuck_min_n: float = 4.0  # ... and at least this force
    stuck_s: float = 1.0  # ... for this long without a failed layer
    crush_s: float = 0.05  # force over the crush force for this long crushes the object
    pinch_m: float = 0.0005  # an edge this close to the board pinches the remaining layers through


def layer_resistance(veg: Vegetable, knife: Knife, layer_m: float) -> np.ndarray:
    """Push-cut resistance (N) of every layer, top to bottom, for this object and knife."""
    r, t = veg.radius, veg.skin
    n = math.ceil(veg.diameter / layer_m - 1e-9)
    depth = (np.arange(n) + 0.5) * layer_m  # layer mid-depth below the top
    u = r - depth  # height above the axis
    chord_o = 2.0 * np.sqrt(np.maximum(r * r - u * u, 0.0))
    chord_i = 2.0 * np.sqrt(np.maximum((r - t) ** 2 - u * u, 0.0))
    push = veg.q_skin * (chord_o - chord_i) + veg.q_core * chord_i
    return push * knife.edge_factor


class CutMaterial:
    """State of one cut: which layers are gone, the smoothed sawing speed and the damage clocks."""

    def __init__(self, veg: Vegetable, knife: Knife, params: MaterialParams = MaterialParams()):
        self.veg, self.knife, self.params = veg, knife, params
        self.resistance = layer_resistance(veg, knife, params.layer_m)
        self.n_layers = len(self.resistance)
        self.reset()

    def reset(self) -> None:
        self.index = 0  # first intact layer
        self.saw_speed = 0.0
        self.since_progress_s = 0.0
        self.hard_s = 0.0
        self.crush_over_s = 0.0
        self.crushed = False
        self.stuck = False

    # -- derived state -----------------------------------------------------------------------------
    @property
    def depth(self) -> float:
        """Depth of the cut below the object's top (m)."""
        return min(self.index * self.params.layer_m, self.veg.diameter)

    @property
    def fraction(self) -> float:
        return self.index / self.n_layers

    @property
    def through(self) -> bool:
        return self.index >= self.n_layers

    def saw_factor(self, speed: float | None = None) -> float:
        p = self.params
        v = self.saw_speed if speed is None else abs(speed)
        return p.saw_floor + (1.0 - p.saw_floor) * math.exp(-v / p.saw_speed)

    def current_resistance(self) -> float:
        """Effective resistance (N) of the current layer at the present sawing speed."""
        if self.through:
            return 0.0
        return float(self.resistance[self.index]) * self.saw_factor()

    # -- per control step --------------------------------------------------------------------------
    def update(
        self,
        front_force: float,
        object_force: float,
        edge_speed: float,
        dt: float,
        edge_height: float = math.inf,
    ) -> int:
        """Advances the cut by one control step; returns how many layers failed.

        ``front_force``: normal force of the blade on the cut front (N, from the contact solver).
        ``object_force``: normal force of the knife on the whole object (front and uncut parts).
        ``edge_speed``: speed of the blade along its edge relative to the object (m/s).
        ``edge_height``: height of the blade edge above the board top (m). An edge that reaches the
        board (within ``pinch_m``) while pressing on the front pinches the last layers through.
        """
        p = self.params
        alpha = 1.0 - math.exp(-dt / p.saw_smoothing_s)
        self.saw_speed += alpha * (abs(edge_speed) - self.saw_speed)
        failed = 0
        if not self.through and front_force > 0.0:
            f = self.saw_factor()
            drop = self.veg.stiffness * p.layer_m
            stop = min(self.n_layers - self.index, p.max_layers_per_step)
            res = self.resistance[self.index : self.index + stop] * f
            predicted = front_force - drop * np.arange(stop)
            holds = np.flatnonzero(predicted <= res)
            failed = int(holds[0]) if holds.size else stop
            if edge_height <= p.pinch_m:
                failed = self.n_layers - self.index
            self.index += failed
        # Damage clocks.
        if failed:
            self.since_progress_s = 0.0
        else:
            self.since_progress_s += dt
        sawn = 0.0 if self.through else float(self.resistance[self.index]) * p.saw_floor
        hard = object_force >= max(p.stuck_ratio * sawn, p.stuck_min_n)
        self.hard_s = self.hard_s + dt if (hard and not failed) else 0.0
        if self.hard_s >= p.stuck_s - 1e-9 and not self.through:
            self.stuck = True
        over = object_force > self.veg.crush_n
        self.crush_over_s = self.crush_over_s + dt if over else 0.0
        if self.crush_over_s >= p.crush_s - 1e-9:
            self.crushed = True
        return failed
