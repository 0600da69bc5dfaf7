"""What a policy's inputs reveal about the demonstrations: the copycat and perception probes.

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

:func:`perception_probe` asks whether a trained camera policy's image encoder sees the object:
ridge regressions from the features of the window's current camera frame (the trained encoder,
centre crop, as at run time) to the task's observable object state at that frame, fitted on the
training windows and scored on the held-out ones, beside the same probe from proprio alone (the
arm's pose already tells much of where the object is, since the demonstrations go to it). An
image pathway that adds little above proprio has not localised the object, whatever its action
error says.
"""

from __future__ import annotations

import math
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


def ridge_predict(x_train, y_train, x_test, penalty: float = RIDGE) -> np.ndarray:
    """A ridge fit on standardised features, applied to ``x_test``."""
    mu, sd = x_train.mean(0), x_train.std(0)
    sd = np.where(sd < 1e-9, 1.0, sd)
    a, b = (x_train - mu) / sd, (x_test - mu) / sd
    ym = y_train.mean(0)
    gram = a.T @ a + penalty * len(a) * np.eye(a.shape[1])
    coef = np.linalg.solve(gram, a.T @ (y_train - ym))
    return b @ coef + ym


def ridge_r2(x_train, y_train, x_test, y_test, penalty: float = RIDGE) -> np.ndarray:
    """Held-out R^2 per target column of a ridge fit on standardised features (NaN where the
    held-out target is constant)."""
    return r2_score(y_test, ridge_predict(x_train, y_train, x_test, penalty))


def r2_score(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """R^2 per column (NaN where ``y`` is constant)."""
    var = y.var(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(var > 1e-12, 1.0 - ((y - pred) ** 2).mean(0) / var, np.nan)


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


PERCEPTION_SETS = ("proprio", "image", "image+proprio")


@torch.no_grad()
def _perception_windows(ds: WindowDataset, policy, key: str, limit: int, seed: int):
    """Per window (at most ``limit``, drawn by ``seed``): the current frame's image features,
    proprio, and the normalised object state at the current frame."""
    from vtbench.learning.augment import center_crop

    rng = np.random.default_rng([seed, 0x5EE])
    idx = np.sort(rng.choice(len(ds), min(limit, len(ds)), replace=False))
    encoder = policy.encoder.images[key]
    image, proprio, state = [], [], []
    for start in range(0, len(idx), 64):
        samples = [ds[int(i)] for i in idx[start : start + 64]]
        frames = torch.stack([s[key][-1] for s in samples])
        image.append(encoder(center_crop(frames[:, None], policy.encoder.crop)[:, 0]).numpy())
        proprio.append(np.stack([s[ds.proprio_key].numpy().ravel() for s in samples]))
        state.append(np.stack([s[OBJECT_STATE_KEY][-1].numpy() for s in samples]))
    out = {"image": image, "proprio": proprio, "state": state}
    return {k: np.concatenate(v).astype(np.float64) for k, v in out.items()}


def perception_probe(
    data: str | Path, family: str, model: str | Path, limit: int = 4000, seed: int = 0
) -> dict[str, Any]:
    """Held-out R^2 per observable object-state column from a camera policy's image features,
    from proprio, and from both (see the module docstring)."""
    from vtbench.core.registry import get_task
    from vtbench.learning.agent import LoadedPolicy

    loaded = LoadedPolicy(Path(model))
    obs = loaded.config.observation
    if not obs.visual_keys:
        raise ValueError(f"{model} reads no camera: the perception probe needs an image encoder")
    task = get_task(family)
    names = [
        f"{name}[{i}]" if math.prod(shape) > 1 else name
        for name, shape in task.privileged_layout.fields
        if name in task.observable_fields
        for i in range(math.prod(shape))
    ]
    kw = dict(
        visual_keys=obs.visual_keys[:1],
        tactile_keys=(),
        proprio_key=obs.proprio_key,
        state_columns=task.observable_columns(),
    )
    train = WindowDataset(data, "train", **kw)
    test = WindowDataset(data, "test" if dataset_files(data, "test") else "train", **kw)
    key = obs.visual_keys[0]
    wa = _perception_windows(train, loaded.policy, key, limit, seed)
    wb = _perception_windows(test, loaded.policy, key, limit, seed)
    # Min-max normalised targets back to the privileged vector's units (metres, radians).
    cols = list(task.observable_columns())
    lo = np.asarray(train.stats["privileged"]["min"])[cols]
    hi = np.asarray(train.stats["privileged"]["max"])[cols]
    half_span = np.where(hi - lo < 1e-8, 0.0, (hi - lo) / 2)
    y = wb["state"]
    r2, rmse = {}, {}
    for name in PERCEPTION_SETS:
        pred = ridge_predict(_features(wa, name), wa["state"], _features(wb, name))
        r2[name] = r2_score(y, pred)
        rmse[name] = np.sqrt(((y - pred) ** 2).mean(0)) * half_span

    def listed(v, digits):
        return [None if np.isnan(x) else round(float(x), digits) for x in v]

    return {
        "model": str(model),
        "columns": names,
        "windows": [len(wa["state"]), len(wb["state"])],
        "spread": listed(y.std(0) * half_span, 5),
        "r2": {k: listed(v, 3) for k, v in r2.items()},
        "rmse": {k: listed(v, 5) for k, v in rmse.items()},
    }


def perception_markdown(result: dict[str, Any]) -> str:
    """One row per object-state column (constant ones left out): R^2 and RMSE (the privileged
    vector's units) per feature set, beside the held-out spread."""
    sets = PERCEPTION_SETS
    head = (
        "| object state | spread | "
        + " | ".join(f"R2 {n}" for n in sets)
        + " | "
        + " | ".join(f"RMSE {n}" for n in sets)
        + " |"
    )
    lines = [head, "| --- " * (2 + 2 * len(sets)) + "|"]
    for c, name in enumerate(result["columns"]):
        r2 = [result["r2"][n][c] for n in sets]
        if all(v is None for v in r2):
            continue
        rmse = [result["rmse"][n][c] for n in sets]
        cells = [f"{result['spread'][c]:.4f}"]
        cells += ["-" if v is None else f"{v:.2f}" for v in r2]
        cells += [f"{v:.4f}" for v in rmse]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def copycat_markdown(rows: list[dict[str, Any]]) -> str:
    """The probe's rows as a Markdown table (dimensions the demonstrations never move left out)."""
    dims = [d for d, n in enumerate(ACTION_NAMES) if any(r["r2"][d] is not None for r in rows)]
    head = "| target | features | " + " | ".join(f"R2 {ACTION_NAMES[d]}" for d in dims) + " |"
    lines = [head, "| --- " * (2 + len(dims)) + "|"]
    for r in rows:
        cells = " | ".join("-" if r["r2"][d] is None else f"{r['r2'][d]:.2f}" for d in dims)
        lines.append(f"| {r['target']} action | {r['features']} | {cells} |")
    return "\n".join(lines)
