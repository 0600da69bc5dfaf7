"""Tactile sensor specifications: data, not code.

A spec fixes the marker lattice (rows along the finger, columns across it), the marker pitch, the
rate at which the real sensor publishes displacement fields, the gel's mechanics and its damage limits.
The pad geometry of the gripper is derived from the spec, so a denser sensor is also a different pad.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from vtbench.core.errors import unknown_name


@dataclass(frozen=True)
class TactileSpec:
    """One optical tactile sensor model.

    The real sensors the paper uses report a 3-D marker displacement field; the figures below are the
    published marker grids and rates. Gel parameters follow public sensor models (silicone gel, E of a
    few hundred kPa, nearly incompressible); damage limits are the displacements at which the
    normalised deformation reaches 1.0, the paper's sensor-damage scale (its controller averaged 0.35,
    a baseline that damaged sensors averaged 0.56 with peaks of 1.1).
    """

    name: str
    rows: int
    cols: int
    pitch_m: float
    rate_hz: float
    youngs_modulus_pa: float = 3.0e5
    poisson: float = 0.45
    thickness_m: float = 0.003
    marker_depth_m: float = 0.0005
    lag_s: float = 0.02
    friction: float = 1.0
    noise_mm: float = 0.005
    dropout: float = 0.0
    shear_limit_mm: float = 1.0
    normal_limit_mm: float = 2.5
    damage_limit: float = 1.0

    @property
    def size_m(self) -> tuple[float, float]:
        """Sensing area (length along the finger, width across it) in metres."""
        return self.rows * self.pitch_m, self.cols * self.pitch_m

    def replace(self, **changes) -> TactileSpec:
        return dataclasses.replace(self, **changes)


SENSORS: dict[str, TactileSpec] = {
    # Xense Quark N1: 35 x 20 field at 60 Hz, the paper's sensor for all robot experiments.
    "xense": TactileSpec("xense", rows=35, cols=20, pitch_m=0.0007, rate_hz=60.0),
    # GelSight Mini: 9 x 7 markers, about 2 mm pitch, 25 Hz.
    "gelsight_mini": TactileSpec(
        "gelsight_mini", rows=9, cols=7, pitch_m=0.002, rate_hz=25.0, youngs_modulus_pa=3.0e5
    ),
    # Tac3D-A1: dense 20 x 20 3-D displacement at 30 Hz.
    "tac3d": TactileSpec("tac3d", rows=20, cols=20, pitch_m=0.001, rate_hz=30.0),
}


TIME_EPS = 1e-9  # control-step times are sums of 1 / control_hz: compare them with a tolerance


def next_publication(published_at: float, period: float) -> float:
    """The first time on a sensor's grid k * period after a publication at ``published_at``.

    Sensors publish at the first control step at or after each grid time. Anchoring to the grid
    (rather than to ``published_at + period``) keeps the mean rate at the spec's rate when the
    period is not a multiple of the control step.
    """
    return (math.floor((published_at + TIME_EPS) / period) + 1) * period


def get_sensor(name: str | TactileSpec) -> TactileSpec:
    if isinstance(name, TactileSpec):
        return name
    if name not in SENSORS:
        raise unknown_name("sensor", name, SENSORS)
    return SENSORS[name]
