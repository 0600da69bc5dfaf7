"""The episode file format: one HDF5 file per episode, every stream at its own rate (write, read).

Why HDF5 (h5py) and not zarr
----------------------------
* One file per episode. A zarr store is a directory of many small chunk files; an HDF5 episode is a
  single file, so "write to a temporary name, then ``os.replace``" makes an episode appear complete
  or not at all (a directory cannot be renamed over an existing one atomically, and copying or
  checksumming one episode means walking hundreds of files).
* Built-in integrity: every dataset is written with HDF5's ``fletcher32`` chunk checksum, so a flipped
  byte is reported by the library when the chunk is read, on top of the file-level sha256 in the
  index.
* The ecosystem's formats are HDF5 already: Minari (the Gymnasium offline-data standard) and
  robomimic store HDF5, so one reader library serves the native store and the Minari export.
* Chunked + compressed (gzip with the byte-shuffle filter, readable by any HDF5 build, unlike lzf or
  blosc plugins), random access by slice for training windows, no extra dependency beyond h5py.

Layout of one episode file (``schema_version`` 1)::

    /                      attrs: format, schema_version, env_id, env_version, task, object,
                           embodiment, seed, episode_index, attempt, n_steps, control_hz,
                           camera_hz, tactile_hz, camera_every, complete and the JSON attrs
                           (env_kwargs, spec_kwargs, sensor_spec, perturbations_requested,
                           perturbations_applied, outcome, provenance, expert, collection)
    /streams/<name>/data        the samples (first axis: time)
    /streams/<name>/timestamps  float64 seconds since the episode start, one per sample
    /streams/<name>/step        int32 control step of each sample
    /sim/state                  (n_steps + 1, S) float64 mj_getState(mjSTATE_INTEGRATION) after
                                reset and after every control step; attrs spec, size, mujoco
    /labels/<name>              60 Hz label streams written by ``vtbench.data.labels`` (optional)

Streams and their rates (60 Hz control, xense sensor, 15 Hz camera):

* ``proprio``, ``privileged`` and the per-step info streams (``contact``, ``contact_area``,
  ``deformation``, ``tangential_deformation``, ``normal_force``, ``progress``): every control step,
  the reset observation included (``n_steps + 1`` samples, steps 0..n).
* ``action``: ``n_steps`` samples; the action at step k was chosen from the observation of step k
  (its timestamp is that observation's time). ``reward``: steps 1..n.
* ``tactile_left`` / ``tactile_right``: one sample per *publication* of the sensor (its own rate:
  60 Hz for xense, 25 Hz for GelSight Mini, 30 Hz for Tac3D), stamped with the publication time.
* ``rgb_wrist`` (and ``rgb_third`` / ``depth_wrist`` in obs_mode "all"): one sample per camera frame
  (15 Hz), never one per control step.

A stream value at any control step is the latest sample at or before it (the observation holds the
last field / frame between publications): :meth:`Stream.index_at`.

Atomicity: :func:`write_episode` writes ``<name>.tmp-<pid>-<token>`` in the destination folder,
flushes and fsyncs it, then renames it onto the final name and fsyncs the folder. The dataset folder
(:mod:`vtbench.data.store`) and the verifier (:mod:`vtbench.data.verify`) ignore temporary names, so
a crash mid-episode leaves every finished episode intact and the dataset readable. Episodes are made
by :class:`vtbench.data.recorder.EpisodeRecorder`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.atomic import atomic_path, write_bytes_atomic

FORMAT = "vtbench-episode"
SCHEMA_VERSION = 1
EPISODE_SUFFIX = ".h5"

# Root attributes stored as JSON text (decoded on read); the first ones every episode has.
REQUIRED_JSON_ATTRS = (
    "env_kwargs",
    "spec_kwargs",
    "sensor_spec",
    "perturbations_requested",
    "perturbations_applied",
    "outcome",
    "provenance",
)
JSON_ATTRS = (*REQUIRED_JSON_ATTRS, "expert", "collection", "replayed_from", "wrist_camera")
REQUIRED_ATTRS = (
    "format",
    "schema_version",
    "env_id",
    "env_version",
    "task",
    "object",
    "embodiment",
    "seed",
    "n_steps",
    "control_hz",
    "camera_hz",
    "tactile_hz",
    "camera_every",
    "complete",
    *REQUIRED_JSON_ATTRS,
)
# Streams every episode has, with their expected sample counts (None: checked against the rate).
PER_STEP_STREAMS = (
    "proprio",
    "contact",
    "contact_area",
    "deformation",
    "tangential_deformation",
    "normal_force",
    "progress",
)
TACTILE_STREAMS = ("tactile_left", "tactile_right")
IMAGE_STREAMS = ("rgb_wrist", "rgb_third", "depth_wrist")
LABEL_STREAMS = ("out_of_band", "recovery", "tactile_load", "tactile_shear")

_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True, "fletcher32": True}


# --------------------------------------------------------------------------------------------------
@dataclass
class Stream:
    """One stream: samples, their times (s) and the control step of each sample."""

    data: np.ndarray
    timestamps: np.ndarray
    step: np.ndarray

    def __len__(self) -> int:
        return len(self.data)

    def index_at(self, steps) -> np.ndarray:
        """Index of the latest sample at or before each control step (clamped to the first)."""
        idx = np.searchsorted(self.step, np.asarray(steps), side="right") - 1
        return np.maximum(idx, 0)

    def at(self, steps) -> np.ndarray:
        return self.data[self.index_at(steps)]


@dataclass
class Episode:
    """An episode in memory: root attributes, streams, simulator states and labels."""

    attrs: dict[str, Any]
    streams: dict[str, Stream]
    state: np.ndarray | None = None
    state_attrs: dict[str, Any] = field(default_factory=dict)
    labels: dict[str, np.ndarray] = field(default_factory=dict)
    label_attrs: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def n_steps(self) -> int:
        return int(self.attrs["n_steps"])

    @property
    def control_dt(self) -> float:
        return 1.0 / float(self.attrs["control_hz"])

    @property
    def outcome(self) -> dict[str, Any]:
        return self.attrs.get("outcome", {})


def jsonable(obj):
    """``obj`` with numpy scalars and arrays (and tuples) turned into JSON types."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


# --------------------------------------------------------------------------------------------------
# Writing


def _create(group, name: str, data: np.ndarray, chunk_rows: int) -> None:
    data = np.ascontiguousarray(data)
    if data.shape[0] == 0 or data.size == 0:
        group.create_dataset(name, data=data)
        return
    chunks = (min(chunk_rows, data.shape[0]), *data.shape[1:])
    group.create_dataset(name, data=data, chunks=chunks, **_COMPRESSION)


def _chunk_rows(name: str) -> int:
    if name in TACTILE_STREAMS:
        return 16
    if name in IMAGE_STREAMS:
        return 4
    return 256


def write_episode(path: str | Path, episode: Episode) -> Path:
    """Writes ``episode`` to ``path`` atomically (temporary file, fsync, rename, fsync folder)."""
    import h5py

    path = Path(path)
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        _write_into(f, episode)
        f.attrs["complete"] = True
    episode.path = path
    return path


def _write_into(f, episode: Episode) -> None:
    for key, value in episode.attrs.items():
        if key == "complete":
            continue
        if key in JSON_ATTRS:
            f.attrs[key] = json.dumps(jsonable(value), sort_keys=True)
        elif value is None:
            f.attrs[key] = "null"
        else:
            f.attrs[key] = value
    streams = f.create_group("streams")
    for name, s in episode.streams.items():
        g = streams.create_group(name)
        _create(g, "data", s.data, _chunk_rows(name))
        _create(g, "timestamps", np.asarray(s.timestamps, np.float64), 4096)
        _create(g, "step", np.asarray(s.step, np.int32), 4096)
    if episode.state is not None:
        sim = f.create_group("sim")
        _create(sim, "state", np.asarray(episode.state, np.float64), 64)
        for k, v in episode.state_attrs.items():
            sim["state"].attrs[k] = v
    if episode.labels:
        labels = f.create_group("labels")
        for name, arr in episode.labels.items():
            _create(labels, name, np.asarray(arr), 4096)
        for k, v in episode.label_attrs.items():
            labels.attrs[k] = json.dumps(jsonable(v), sort_keys=True) if isinstance(v, dict) else v


def write_json_atomic(path: str | Path, obj: Any) -> None:
    write_bytes_atomic(path, (json.dumps(jsonable(obj), indent=2, sort_keys=True) + "\n").encode())


# --------------------------------------------------------------------------------------------------
# Reading


def decode_attrs(attrs) -> dict[str, Any]:
    """HDF5 attributes as Python values: JSON attributes decoded, numpy scalars unwrapped."""
    out = {}
    for k, v in attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        if k in JSON_ATTRS and isinstance(v, str):
            v = json.loads(v)
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def read_attrs(path: str | Path) -> dict[str, Any]:
    import h5py

    with h5py.File(path, "r") as f:
        return decode_attrs(f.attrs)


def load_episode(
    path: str | Path,
    streams: Iterable[str] | None = None,
    state: bool = True,
    labels: bool = True,
) -> Episode:
    """Reads an episode file into memory (``streams`` restricts which streams are read)."""
    import h5py

    path = Path(path)
    with h5py.File(path, "r") as f:
        attrs = decode_attrs(f.attrs)
        names = list(f["streams"]) if streams is None else [s for s in streams if s in f["streams"]]
        out = {}
        for name in names:
            g = f["streams"][name]
            out[name] = Stream(g["data"][()], g["timestamps"][()], g["step"][()])
        st, st_attrs = None, {}
        if state and "sim" in f:
            st = f["sim/state"][()]
            st_attrs = decode_attrs(f["sim/state"].attrs)
        lab, lab_attrs = {}, {}
        if labels and "labels" in f:
            lab = {k: f["labels"][k][()] for k in f["labels"]}
            lab_attrs = {
                k: (json.loads(v) if isinstance(v, str) and v[:1] in "{[" else v)
                for k, v in decode_attrs(f["labels"].attrs).items()
            }
    return Episode(attrs, out, st, st_attrs, lab, lab_attrs, path)


class EpisodeFile:
    """Lazy, sliceable access to one episode file (for passes that read a few windows of each)."""

    def __init__(self, path: str | Path):
        import h5py

        self.path = Path(path)
        self.file = h5py.File(self.path, "r")
        self.attrs = decode_attrs(self.file.attrs)
        self._steps: dict[str, np.ndarray] = {}

    def has(self, name: str) -> bool:
        return name in self.file["streams"]

    def steps(self, name: str) -> np.ndarray:
        if name not in self._steps:
            self._steps[name] = self.file["streams"][name]["step"][()]
        return self._steps[name]

    def index_at(self, name: str, steps) -> np.ndarray:
        idx = np.searchsorted(self.steps(name), np.asarray(steps), side="right") - 1
        return np.maximum(idx, 0)

    def read(self, name: str, indices) -> np.ndarray:
        """Samples at ``indices`` (any order, repeats allowed)."""
        indices = np.asarray(indices)
        uniq, inverse = np.unique(indices, return_inverse=True)
        ds = self.file["streams"][name]["data"]
        if len(uniq) and uniq[-1] - uniq[0] + 1 <= 4 * len(uniq):
            block = ds[int(uniq[0]) : int(uniq[-1]) + 1]  # one contiguous read
            return block[uniq - uniq[0]][inverse]
        return ds[uniq][inverse]

    def at(self, name: str, steps) -> np.ndarray:
        return self.read(name, self.index_at(name, steps))

    def close(self) -> None:
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
