"""Helpers for scripted experts: turn Cartesian intentions into normalised actions.

Experts plan with privileged state (``obs["privileged"]``) and regulate contact with the tactile
fields, exactly through the public observation and action interface, so their demonstrations are
reproducible from observations and actions alone.
"""

from __future__ import annotations

import math

import numpy as np

from vtbench.agents.protocol import EpisodeSpec


def normal_load(field_mm: np.ndarray, floor_mm: float = 0.03) -> float:
    """Sum of normal marker displacement above a noise floor (mm): a force proxy from the sensor.

    The floor (several times the default 0.005 mm tracking noise) keeps noise from reading as contact.
    """
    z = field_mm[..., 2]
    return float(z[z > floor_mm].sum())


def shear_mean(field_mm: np.ndarray) -> np.ndarray:
    """Mean tangential marker displacement (mm) over the pad, in the pad frame."""
    return field_mm[..., :2].reshape(-1, 2).mean(axis=0)


def axial_shear(obs) -> float:
    """Summed mean shear (mm) of both pads along the fingers (pad x): a held tool's axial load.

    A load on a friction-held tool pushes it along the fingers, dragging both gels with it; the
    sum is proportional to that load (its weight while it hangs free).
    """
    return float(shear_mean(obs["tactile_left"])[0] + shear_mean(obs["tactile_right"])[0])


def peak_shear(field_mm: np.ndarray) -> float:
    """Largest tangential marker displacement (mm) over the pad: what the shear limit bounds."""
    return float(np.sqrt((field_mm[..., 0] ** 2 + field_mm[..., 1] ** 2).max()))


class AccelLimited:
    """A commanded velocity (per control step) whose change per step is bounded: the hand never
    jerks, so a friction-held tool's inertia does not load the gel or shake the tool loose.

    ``per_axis`` bounds each component's change (a box), else the change vector's length.
    """

    def __init__(self, accel: float, size: int = 3, per_axis: bool = False):
        self.accel = accel
        self.per_axis = per_axis
        self.vel = np.zeros(size)

    def follow(self, want) -> np.ndarray:
        """Moves the velocity toward ``want`` by at most ``accel``; returns the new velocity."""
        change = np.asarray(want) - self.vel
        if self.per_axis:
            change = np.clip(change, -self.accel, self.accel)
        else:
            c = float(np.linalg.norm(change))
            if c > self.accel:
                change *= self.accel / c
        self.vel = self.vel + change
        return self.vel

    def toward(self, offset: np.ndarray, max_speed: float) -> np.ndarray:
        """Velocity toward a goal ``offset`` away, braking so that it stops there: at most
        ``max_speed``, ``sqrt(2 accel distance)`` and the distance itself."""
        dist = float(np.linalg.norm(offset))
        if dist < 1e-9:
            want = np.zeros_like(self.vel)
        else:
            want = offset / dist * min(max_speed, math.sqrt(2.0 * self.accel * dist), dist)
        return self.follow(want)


class ScriptedExpert:
    """Base of the task experts: phase bookkeeping, seeded noise and action composition."""

    features: tuple[str, ...] = ("proprio", "privileged", "tactile_left", "tactile_right")

    def __init__(self, noise: float = 0.05):
        self.noise = noise
        self.rng = np.random.default_rng(0)
        self.spec: EpisodeSpec | None = None

    def reset(self, spec: EpisodeSpec, seed: int) -> None:
        self.spec = spec
        self.rng = np.random.default_rng(seed)
        self.phase = "start"
        self.phase_steps = 0

    def set_phase(self, phase: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.phase_steps = 0

    def action(self, delta_pos, width: float, delta_rot=(0.0, 0.0, 0.0), noise: bool = True):
        """Composes an action from a desired TCP displacement (m) and rotation (rad) this step."""
        s = self.spec.action_scale
        a = np.zeros(7)
        a[:3] = np.asarray(delta_pos) / s["max_translation_m"]
        a[3:6] = np.asarray(delta_rot) / s["max_rotation_rad"]
        if noise and self.noise > 0:
            a[:3] += self.rng.normal(0.0, self.noise, 3) * np.minimum(1.0, np.abs(a[:3]) + 0.1)
        a[6] = 2.0 * float(np.clip(width, 0.0, 1.0)) - 1.0
        self.phase_steps += 1
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    @staticmethod
    def toward(current, target, max_step: float) -> np.ndarray:
        """Displacement from ``current`` toward ``target`` of at most ``max_step`` metres."""
        delta = np.asarray(target, float) - np.asarray(current, float)
        dist = float(np.linalg.norm(delta))
        return delta if dist <= max_step else delta * (max_step / dist)
