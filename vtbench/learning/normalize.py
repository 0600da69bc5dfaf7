"""Per-dimension min-max normalisation to [-1, 1] from dataset statistics.

Diffusion models denoise towards a sample in [-1, 1] (the sampler clips its clean-sample estimate
there), so actions and proprioception are mapped from their training-set [min, max] onto that
interval. Two edge cases matter for the expert data:

* dimensions with zero range: the experts never roll or pitch, so those action dimensions are
  constant. They normalise to 0 and unnormalise to the constant whatever the network outputs (a
  division by the zero range would blow up noise instead);
* values at the bounds: ``min`` maps to exactly -1 and ``max`` to exactly +1, and the inverse
  clips its input to [-1, 1] first, so a sampler's overshoot never produces an action outside
  what the demonstrations contained;
* values outside the training range: :meth:`MinMaxNormalizer.normalize` is a linear map that
  does not clip (Diffusion Policy's reference normaliser), because an observation outside the
  training range is what a generalisation protocol tests: clipping it (the stand of Adjust G
  starts 2-4 cm above any training height) hands the policy a training-range input for a state
  it has never seen. ``normalize(x, clip=True)`` clips, for models trained that way.

The statistics are plain ``{"min": [...], "max": [...]}`` dicts (the format of the data layer's
``norm_stats.json``), so they travel as JSON inside checkpoints. Works on numpy arrays and torch
tensors alike, over the last axis, computing in float64 and returning the input's float dtype;
it is applied to data, outside the network, so no gradient flows through it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Ranges below this count as constant dimensions.
ZERO_RANGE = 1e-8


class MinMaxNormalizer:
    """Maps each dimension's [min, max] onto [-1, 1]; constant dimensions onto 0."""

    def __init__(self, low, high):
        lo = np.asarray(low, np.float64).reshape(-1)
        hi = np.asarray(high, np.float64).reshape(-1)
        if lo.shape != hi.shape:
            raise ValueError(f"min and max differ in length: {lo.size} vs {hi.size}")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError("normalisation statistics must be finite")
        if (hi < lo).any():
            bad = np.flatnonzero(hi < lo).tolist()
            raise ValueError(f"max < min in dimensions {bad}")
        self.low, self.high = lo, hi
        self.constant = (hi - lo) < ZERO_RANGE
        self._scale = np.where(self.constant, 1.0, hi - lo)

    @classmethod
    def fit(cls, data) -> MinMaxNormalizer:
        """From samples, shape (..., dim): the min and max over every leading axis."""
        x = np.asarray(data, np.float64)
        x = x.reshape(-1, x.shape[-1])
        if len(x) == 0:
            raise ValueError("cannot fit normalisation statistics on no samples")
        return cls(x.min(0), x.max(0))

    @classmethod
    def from_stats(cls, stats: dict[str, Any]) -> MinMaxNormalizer:
        """From ``{"min": [...], "max": [...]}`` (e.g. one key of ``norm_stats.json``)."""
        try:
            return cls(stats["min"], stats["max"])
        except KeyError as exc:
            raise ValueError(
                f"min-max statistics need 'min' and 'max', got {sorted(stats)}"
            ) from exc

    def stats(self) -> dict[str, list[float]]:
        """The JSON-able statistics (:meth:`from_stats` inverts this exactly)."""
        return {"min": self.low.tolist(), "max": self.high.tolist()}

    @property
    def dim(self) -> int:
        return self.low.size

    def normalize(self, x, clip: bool = False):
        """Raw values -> [-1, 1] over the training range, linearly beyond it (``clip``: clipped)."""
        return self._apply(x, self._normalize_clipped if clip else self._normalize)

    def unnormalize(self, y):
        """[-1, 1] -> raw values; the input is clipped to [-1, 1], constant dims give the constant."""
        return self._apply(y, self._unnormalize)

    def select(self, columns) -> MinMaxNormalizer:
        """The normaliser of a subset of the dimensions (e.g. chosen fields of a state vector)."""
        idx = np.asarray(columns, int)
        return MinMaxNormalizer(self.low[idx], self.high[idx])

    def _normalize(self, x: np.ndarray) -> np.ndarray:
        y = 2.0 * (x - self.low) / self._scale - 1.0
        return np.where(self.constant, 0.0, y)

    def _normalize_clipped(self, x: np.ndarray) -> np.ndarray:
        return self._normalize(x).clip(-1.0, 1.0)

    def _unnormalize(self, y: np.ndarray) -> np.ndarray:
        x = (y.clip(-1.0, 1.0) + 1.0) * 0.5 * self._scale + self.low
        return np.where(self.constant, self.low, x).clip(self.low, self.high)

    def _apply(self, x, fn):
        """``fn`` on float64 values, returned as ``x``'s kind (numpy / torch), dtype and device."""
        if hasattr(x, "detach"):  # a torch tensor
            import torch

            dtype = x.dtype if x.is_floating_point() else torch.float32
            out = self._apply(x.detach().cpu().double().numpy(), fn)
            return torch.from_numpy(out).to(device=x.device, dtype=dtype)
        x = np.asarray(x)
        if x.shape[-1:] != (self.dim,):
            raise ValueError(f"expected last dimension {self.dim}, got shape {x.shape}")
        dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.dtype(np.float32)
        return np.ascontiguousarray(fn(x.astype(np.float64)), dtype=dtype)
