"""Recovery labels for the Reflexive Latent Tactile Controller (the paper's RLTC training data).

The paper trains the RLTC on "abnormal recovery samples and normal-contact samples": for each task
category a valid tactile distribution is estimated from normal expert trajectories; observations
outside it (excessively large or small contact forces) are abnormal, and the recovery segments drive
the system from an abnormal state back into the valid distribution.

Here, per (task, sensor):

* Tactile statistics per control step, from the stored fields (a slower sensor's field is held
  between publications, as the observation holds it): ``tactile_load`` = the summed normal marker
  displacement of both pads above the 0.03 mm noise floor (mm, ``vtbench.agents.scripted.normal_load``),
  ``tactile_shear`` = the larger of the two pads' mean tangential displacement magnitudes (mm).
* The valid band: percentiles (default 2.5 and 97.5) of ``tactile_load`` and the upper percentile
  of ``tactile_shear`` over the in-contact steps of the successful, unperturbed expert episodes of
  the dataset. It is stored in ``dataset.json`` (``tactile_bands``) and in every labelled file.
* ``out_of_band[k]`` = 1 when step k lies in the episode's interaction window (first to last
  in-contact step, extended over the recovery segments) and the step is not inside the band: not
  in contact, load below or above the band, or shear above it.
* ``recovery[k]`` = 1 for the expert's steps from a perturbation until the signal is back inside the
  band: from the first step after the perturbation triggered, through its active duration, until
  the first step at which the signal has been inside the band for ``settle_steps`` consecutive
  steps (or the end of the episode if it never is).

Labels are 60 Hz streams (``n_steps + 1`` samples, steps 0..n) under ``/labels``. Labelling rewrites
an episode file atomically (temporary copy + rename) and updates the index; it is idempotent (a file
already labelled with the same band is left alone).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.data import episode_file, store

NOISE_FLOOR_MM = 0.03  # the floor vtbench.agents.scripted.normal_load uses
DEFAULT_PERCENTILES = (2.5, 97.5)
SETTLE_STEPS = 3
MIN_BAND_SAMPLES = 20


def field_load(fields: np.ndarray, floor_mm: float = NOISE_FLOOR_MM) -> np.ndarray:
    """Normal load proxy of a stack of fields (..., rows, cols, 3): sum of u_z above the floor."""
    z = fields[..., 2]
    return np.where(z > floor_mm, z, 0.0).sum(axis=(-2, -1))


def field_shear(fields: np.ndarray) -> np.ndarray:
    """|mean tangential displacement| of a stack of fields (..., rows, cols, 3), mm."""
    mean_xy = fields[..., :2].mean(axis=(-3, -2))
    return np.sqrt((mean_xy**2).sum(axis=-1))


def step_statistics(ep: episode_file.Episode) -> tuple[np.ndarray, np.ndarray]:
    """Per control step (0..n) tactile load and shear, fields held between publications."""
    steps = np.arange(ep.n_steps + 1)
    left, right = ep.streams["tactile_left"], ep.streams["tactile_right"]
    load_l, load_r = field_load(left.data), field_load(right.data)
    shear_l, shear_r = field_shear(left.data), field_shear(right.data)
    il, ir = left.index_at(steps), right.index_at(steps)
    load = (load_l[il] + load_r[ir]).astype(np.float32)
    shear = np.maximum(shear_l[il], shear_r[ir]).astype(np.float32)
    return load, shear


def band_key(task: str, sensor: str) -> str:
    return f"{task}/{sensor}"


def band_hash(band: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(band, sort_keys=True).encode()).hexdigest()[:16]


def estimate_band(
    loads: np.ndarray, shears: np.ndarray, percentiles=DEFAULT_PERCENTILES, episodes: int = 0
) -> dict[str, Any]:
    lo, hi = percentiles
    return {
        "load_mm": [float(np.percentile(loads, lo)), float(np.percentile(loads, hi))],
        "shear_max_mm": float(np.percentile(shears, hi)),
        "percentiles": [float(lo), float(hi)],
        "load_mean_std": [float(loads.mean()), float(loads.std())],
        "shear_mean_std": [float(shears.mean()), float(shears.std())],
        "samples": int(loads.size),
        "episodes": int(episodes),
        "statistic": "load = sum of u_z > 0.03 mm over both pads; shear = max over pads of "
        "|mean u_xy|; over in-contact steps of successful unperturbed episodes",
    }


def in_band(load, shear, contact, band) -> np.ndarray:
    lo, hi = band["load_mm"]
    return (contact > 0) & (load >= lo) & (load <= hi) & (shear <= band["shear_max_mm"])


def compute_labels(
    ep: episode_file.Episode, band: dict[str, Any], settle_steps: int = SETTLE_STEPS
):
    """(labels dict of 60 Hz arrays, segments) of one episode under ``band``."""
    n = ep.n_steps
    load, shear = step_statistics(ep)
    contact = ep.streams["contact"].data.astype(bool)
    inside = in_band(load, shear, contact, band)
    recovery = np.zeros(n + 1, np.uint8)
    segments = []
    dt = ep.control_dt
    for p in ep.attrs.get("perturbations_applied", []):
        start = int(p.get("step", 0)) + 1  # the first observation after it acted
        active = max(1, round(float(p.get("duration_s", 0.0)) / dt))
        k = min(start + active - 1, n + 1)
        end = n + 1
        run = 0
        while k <= n:
            run = run + 1 if inside[k] else 0
            if run >= settle_steps:
                end = k - settle_steps + 1
                break
            k += 1
        end = max(end, min(start + active, n + 1))
        if start <= n:
            recovery[start:end] = 1
            segments.append(
                {"kind": p.get("kind"), "start": start, "end": end, "recovered": end <= n}
            )
    window = np.zeros(n + 1, bool)
    touching = np.flatnonzero(contact)
    if touching.size:
        window[touching[0] : touching[-1] + 1] = True
    window |= recovery.astype(bool)
    out_of_band = (window & ~inside).astype(np.uint8)
    labels = {
        "out_of_band": out_of_band,
        "recovery": recovery,
        "tactile_load": load,
        "tactile_shear": shear,
    }
    return labels, segments


def _normal(entry: dict[str, Any]) -> bool:
    return entry.get("kind") == "episode" and entry.get("success") and not entry.get("perturbed")


def estimate_bands(root: str | Path, percentiles=DEFAULT_PERCENTILES) -> dict[str, dict]:
    """Bands per (task, sensor) from the successful unperturbed episodes of a dataset."""
    root = Path(root)
    loads: dict[str, list] = {}
    shears: dict[str, list] = {}
    counts: dict[str, int] = {}
    for e in store.load_index(root):
        if not _normal(e):
            continue
        ep = episode_file.load_episode(
            root / e["file"],
            streams=("tactile_left", "tactile_right", "contact"),
            state=False,
            labels=False,
        )
        key = band_key(ep.attrs["task"], ep.attrs["sensor_spec"]["name"])
        load, shear = step_statistics(ep)
        c = ep.streams["contact"].data.astype(bool)
        loads.setdefault(key, []).append(load[c])
        shears.setdefault(key, []).append(shear[c])
        counts[key] = counts.get(key, 0) + 1
    bands = {}
    for key in loads:
        lo = np.concatenate(loads[key])
        sh = np.concatenate(shears[key])
        if lo.size >= MIN_BAND_SAMPLES:
            bands[key] = estimate_band(lo, sh, percentiles, counts[key])
    return bands


def label_dataset(
    root: str | Path,
    percentiles=DEFAULT_PERCENTILES,
    bands: dict | None = None,
    settle_steps: int = SETTLE_STEPS,
) -> dict[str, Any]:
    """Estimates the bands and writes the label streams into every episode file of ``root``."""
    root = Path(root)
    if bands is None:
        bands = estimate_bands(root, percentiles)
    store.update_dataset_meta(root, tactile_bands=bands)
    summary = {
        "bands": bands,
        "labelled": 0,
        "unchanged": 0,
        "no_band": 0,
        "recovery_steps": 0,
        "out_of_band_steps": 0,
        "steps": 0,
    }
    changed: list[Path] = []
    for e in store.load_index(root):
        path = root / e["file"]
        attrs = episode_file.read_attrs(path)
        key = band_key(attrs["task"], attrs["sensor_spec"]["name"])
        band = bands.get(key)
        if band is None:
            summary["no_band"] += 1
            continue
        h = band_hash(band)
        ep = episode_file.load_episode(path)
        if ep.label_attrs.get("band_hash") == h and set(episode_file.LABEL_STREAMS) <= set(
            ep.labels
        ):
            summary["unchanged"] += 1
            labels = ep.labels
        else:
            labels, segments = compute_labels(ep, band, settle_steps)
            ep.labels = labels
            ep.label_attrs = {
                "band_hash": h,
                "band": band,
                "band_key": key,
                "settle_steps": settle_steps,
                "segments": json.dumps(segments),
            }
            episode_file.write_episode(path, ep)
            summary["labelled"] += 1
            changed.append(path)
        summary["recovery_steps"] += int(labels["recovery"].sum())
        summary["out_of_band_steps"] += int(labels["out_of_band"].sum())
        summary["steps"] += len(labels["recovery"])
    if changed:
        store.update_index(root, changed)
    return summary


def fraction(x: int, n: int) -> float:
    return x / n if n else math.nan
