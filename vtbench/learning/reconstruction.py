"""How well a model reproduces tactile fields: the paper's L2 and cosine, and a trainer metric.

The paper measures reconstructed (and predicted) marker fields with "the L2 distance and cosine
similarity ... L2 computed over the entire deformation field, cosine similarity over non-zero
deformation regions only". Here, per frame of (rows, cols, 3) displacements in mm:

- ``l2``: the root mean square over the frame's markers of the length of the 3-D error vector,
  in mm (so 0.05 means markers are off by about 50 microns; a field predicted as zero scores
  the RMS displacement of the true field);
- ``cos``: the mean, over the markers whose true displacement exceeds
  :data:`vtbench.data.tactile_clips.CONTACT_MM` (ten times the marker noise), of the cosine
  between predicted and true 3-D displacement (undefined for a frame with no such marker, which
  is left out of the mean).

Any model with ``reconstruct(frames) -> frames`` on (B, T, rows, cols, 3) mm tensors is measured
the same way (the TactileVAE, PCA, a PointNet autoencoder).
"""

from __future__ import annotations

import numpy as np
import torch

from vtbench.data.tactile_clips import CONTACT_MM
from vtbench.learning.trainer import HeldOutMetric, collate


def channel_spread(fields) -> torch.Tensor:
    """Per-channel (x, y, z) standard deviation of training displacements (..., 3), floored at
    1e-6: the input scale of a field model, so that a sensor whose fields are ten times larger is
    not ten times louder in its loss."""
    spread = np.asarray(fields, np.float64).reshape(-1, 3).std(axis=0)
    return torch.as_tensor(np.maximum(spread, 1e-6), dtype=torch.float32)


def clip_weighted(batch, term) -> torch.Tensor:
    """``term(frames)`` averaged over a batch's sensor groups, weighted by their clips: ``batch``
    is one (B, T, rows, cols, 3) tensor or a dict of them, one per lattice
    (:meth:`vtbench.data.tactile_clips.TactileClips.collate`)."""
    groups = list(batch.values()) if isinstance(batch, dict) else [batch]
    total = sum(len(g) for g in groups)
    return sum(term(g) * (len(g) / total) for g in groups)


def frame_errors(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame (leading axes flattened): ``l2`` (mm) and ``cos`` (nan with no touching marker)."""
    pred = np.asarray(pred, np.float64).reshape(-1, np.prod(true.shape[-3:-1]), 3)
    true = np.asarray(true, np.float64).reshape(pred.shape)
    err = np.linalg.norm(pred - true, axis=-1)
    l2 = np.sqrt((err**2).mean(axis=-1))
    norm_t = np.linalg.norm(true, axis=-1)
    norm_p = np.linalg.norm(pred, axis=-1)
    cos = (pred * true).sum(-1) / np.maximum(norm_t * norm_p, 1e-12)
    mask = norm_t > CONTACT_MM
    with np.errstate(invalid="ignore"):
        per_frame_cos = np.where(mask.any(-1), (cos * mask).sum(-1) / mask.sum(-1), np.nan)
    return l2, per_frame_cos


class FieldScores:
    """Accumulates :func:`frame_errors` over batches; ``l2`` and ``cos`` are the means."""

    def __init__(self):
        self.l2: list[np.ndarray] = []
        self.cos: list[np.ndarray] = []

    def add(self, pred, true) -> None:
        l2, cos = frame_errors(pred, true)
        self.l2.append(l2)
        self.cos.append(cos)

    @property
    def frames(self) -> int:
        return int(sum(len(x) for x in self.l2))

    def result(self) -> dict[str, float]:
        l2, cos = np.concatenate(self.l2), np.concatenate(self.cos)
        return {
            "l2": float(l2.mean()),
            "cos": float(np.nanmean(cos)) if np.isfinite(cos).any() else float("nan"),
            "frames": len(l2),
        }


@torch.no_grad()
def reconstruction_scores(model, dataset, indices, batch_size: int = 32) -> dict[str, dict]:
    """Per sensor, :class:`FieldScores` results of ``model.reconstruct`` on the clips
    ``indices`` of a :class:`vtbench.data.tactile_clips.TactileClips`, plus the zero field's."""
    if hasattr(model, "eval"):
        model.eval()
    scores: dict[str, FieldScores] = {}
    zero: dict[str, FieldScores] = {}
    for start in range(0, len(indices), batch_size):
        batch = collate(dataset, indices[start : start + batch_size])
        for sensor, frames in batch.items():
            pred = model.reconstruct(frames)
            scores.setdefault(sensor, FieldScores()).add(pred.numpy(), frames.numpy())
            zero.setdefault(sensor, FieldScores()).add(np.zeros(frames.shape), frames.numpy())
    return {s: {**scores[s].result(), "zero_l2": zero[s].result()["l2"]} for s in sorted(scores)}


class ReconstructionError(HeldOutMetric):
    """The trainer's held-out metric of a tactile autoencoder: per sensor, the field L2 (mm)
    of its reconstructions beside the L2 of predicting no displacement at all."""

    value_key = "l2_mm"
    reference_key = "zero_l2_mm"
    title = "held-out field L2 / L2 of a zero field"

    def __init__(self, sensors: tuple[str, ...]):
        self.names = tuple(sensors)

    def __call__(self, model, dataset, indices, seed: int) -> tuple[np.ndarray, np.ndarray]:
        got = reconstruction_scores(model, dataset, indices)
        value = [got[s]["l2"] if s in got else np.nan for s in self.names]
        reference = [got[s]["zero_l2"] if s in got else np.nan for s in self.names]
        return np.array(value), np.array(reference)
