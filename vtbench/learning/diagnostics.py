"""What a policy's inputs reveal about the demonstrations: the copycat probe.

Imitation from observation histories has a known failure (Wen et al., NeurIPS 2020, "Fighting
Copycat Agents in Behavioral Cloning from Observation Histories"): when the expert's actions are
correlated in time and the history reveals the previous action, an imitator learns to repeat it,
which fits the demonstrations well and stalls in closed loop, where nothing but the policy itself
produced that previous action. A touch window is such a history: while the pads press, the
marker field integrates what the gripper and arm commands have been doing.

:func:`copycat_probe` measures it on a demonstration set with linear probes: ridge regressions,
fitted on the training windows and scored (R^2 per action dimension) on the held-out ones, that
predict (a) the *previous* 60 Hz action, the one executed just before the window's anchor step,
and (b) the action to take at the anchor, from the inputs a policy sees: proprio (its two
samples), the task's observable object state, and both pads' tactile features (the policy's
PCA, fitted the same way, over the window's 8 frames). Touch that adds more R^2 for the previous
action than for the next one carries a shortcut to copy; touch that adds little to either is not
what a policy leans on. The probe is linear, so it bounds from below what a network can extract.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vtbench.data.torch_dataset import OBJECT_STATE_KEY, WindowDataset, dataset_files
from vtbench.learning.config import PCAConfig
from vtbench.learning.encoders import PCAEncoder, encode_frames
from vtbench.learning.trainer import ACTION_NAMES

TACTILE_KEYS = ("tactile_left", "tactile_right")
FEATURE_SETS = ("proprio", "proprio+state", "proprio+state+tactile", "tactile")
RIDGE = 1e-3  # ridge penalty per window, on standardised features


def _windows(ds: WindowDataset, pcas: dict[str, PCAEncoder]) -> dict[str, np.ndarray]:
    """Per window: each input block flattened, the previous and the anchor action (raw units)."""
    blocks: dict[str, list[np.ndarray]] = {"proprio": [], "state": [], "tactile": []}
    previous, current = [], []
    for idx, (i, t) in enumerate(ds.samples):
        if t == 0:  # no previous action at the episode's first step
            continue
        s = ds[idx]
        blocks["proprio"].append(s[ds.proprio_key].numpy().ravel())
        blocks["state"].append(s[OBJECT_STATE_KEY].numpy().ravel())
        with torch.no_grad():
            f = [encode_frames(pcas[k], s[k][None], 3)[0].numpy() for k in TACTILE_KEYS]
        blocks["tactile"].append(np.concatenate(f))
        actions = ds.episodes[i].streams["action"].data
        previous.append(actions[t - 1])
        current.append(actions[t])
    out = {k: np.asarray(v, np.float64) for k, v in blocks.items()}
    out["previous"] = np.asarray(previous, np.float64)
    out["current"] = np.asarray(current, np.float64)
    return out


def _features(w: dict[str, np.ndarray], name: str) -> np.ndarray:
    return np.concatenate([w[part] for part in name.split("+")], axis=1)


def ridge_r2(x_train, y_train, x_test, y_test, penalty: float = RIDGE) -> np.ndarray:
    """Held-out R^2 per target column of a ridge fit on standardised features (NaN where the
    held-out target is constant)."""
    mu, sd = x_train.mean(0), x_train.std(0)
    sd = np.where(sd < 1e-9, 1.0, sd)
    a, b = (x_train - mu) / sd, (x_test - mu) / sd
    ym = y_train.mean(0)
    gram = a.T @ a + penalty * len(a) * np.eye(a.shape[1])
    coef = np.linalg.solve(gram, a.T @ (y_train - ym))
    pred = b @ coef + ym
    var = y_test.var(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(var > 1e-12, 1.0 - ((y_test - pred) ** 2).mean(0) / var, np.nan)


def copycat_probe(data: str | Path, family: str, seed: int = 0) -> list[dict[str, Any]]:
    """Rows of (features, target, R^2 per action dimension) on ``data``'s held-out windows."""
    from vtbench.core.registry import get_task
    from vtbench.learning.agent import tactile_fit_frames

    cols = get_task(family).observable_columns()
    kw = dict(visual_keys=(), tactile_keys=TACTILE_KEYS, state_columns=cols)
    train = WindowDataset(data, "train", **kw)
    if not dataset_files(data, "test"):
        warnings.warn(f"{data} has no held-out episodes; R^2 is on training windows", stacklevel=2)
    test = WindowDataset(data, "test" if dataset_files(data, "test") else "train", **kw)
    frames = tactile_fit_frames(train, seed)
    pcas = {
        k: PCAEncoder(int(np.prod(frames[k].shape[1:])), PCAConfig()).fit(frames[k])
        for k in TACTILE_KEYS
    }
    wa, wb = _windows(train, pcas), _windows(test, pcas)
    rows = []
    for target in ("previous", "current"):
        for name in FEATURE_SETS:
            r2 = ridge_r2(_features(wa, name), wa[target], _features(wb, name), wb[target])
            rows.append(
                {
                    "features": name,
                    "target": target,
                    "r2": [None if np.isnan(v) else round(float(v), 3) for v in r2],
                    "windows": [len(wa[target]), len(wb[target])],
                }
            )
    return rows


def copycat_markdown(rows: list[dict[str, Any]]) -> str:
    """The probe's rows as a Markdown table (dimensions the demonstrations never move left out)."""
    dims = [d for d, n in enumerate(ACTION_NAMES) if any(r["r2"][d] is not None for r in rows)]
    head = "| target | features | " + " | ".join(f"R2 {ACTION_NAMES[d]}" for d in dims) + " |"
    lines = [head, "| --- " * (2 + len(dims)) + "|"]
    for r in rows:
        cells = " | ".join("-" if r["r2"][d] is None else f"{r['r2'][d]:.2f}" for d in dims)
        lines.append(f"| {r['target']} action | {r['features']} | {cells} |")
    return "\n".join(lines)
