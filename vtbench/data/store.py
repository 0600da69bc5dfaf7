"""The native multi-rate episode store: one HDF5 file per episode, every stream at its own rate.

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
flushes and fsyncs it, then renames it onto the final name and fsyncs the folder. Readers and
:func:`verify_dataset` ignore temporary names, so a crash mid-episode leaves every finished episode
intact and the dataset readable. ``index.jsonl`` (one line per file: path, sha256, size, slot, seed,
outcome) is a cache that :func:`rebuild_index` regenerates from the files alone.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import secrets
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.sensors.specs import TIME_EPS, next_publication

FORMAT = "vtbench-episode"
SCHEMA_VERSION = 1
EPISODE_SUFFIX = ".h5"
TMP_MARK = ".tmp-"
INDEX_NAME = "index.jsonl"
DATASET_META = "dataset.json"
EPISODES_DIR = "episodes"
FAILURES_DIR = "failures"

# Root attributes stored as JSON text (decoded on read).
JSON_ATTRS = (
    "env_kwargs",
    "spec_kwargs",
    "sensor_spec",
    "perturbations_requested",
    "perturbations_applied",
    "outcome",
    "provenance",
    "expert",
    "collection",
    "replayed_from",
)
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
    "env_kwargs",
    "spec_kwargs",
    "sensor_spec",
    "perturbations_requested",
    "perturbations_applied",
    "outcome",
    "provenance",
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


# --------------------------------------------------------------------------------------------------
# Recording


def _state_spec() -> int:
    import mujoco

    return int(mujoco.mjtState.mjSTATE_INTEGRATION)


class EpisodeRecorder:
    """Buffers one episode from a live ``VTEnv`` and turns it into an :class:`Episode`.

    Call :meth:`reset` with the reset observation and info, :meth:`step` after every ``env.step``,
    then :meth:`finish`. The simulator state is read with ``mj_getState(mjSTATE_INTEGRATION)``
    after reset and after every control step. Tactile samples are kept only when the sensor
    published (its stamp moved), image samples only when the camera rendered (15 Hz).
    """

    def __init__(self, env, attrs: dict[str, Any] | None = None):
        import mujoco

        self.env = env
        self.base = env.unwrapped
        self.attrs = dict(attrs or {})
        self._spec = _state_spec()
        self._size = mujoco.mj_stateSize(self.base.model, self._spec)
        self._mujoco = mujoco
        self.dt = float(self.base.control_dt)

    # -- helpers --------------------------------------------------------------------------------
    def _state(self) -> np.ndarray:
        s = np.empty(self._size, np.float64)
        self._mujoco.mj_getState(self.base.model, self.base.data, s, self._spec)
        return s

    def _push(self, name: str, value, step: int) -> None:
        buf = self._buf.setdefault(name, ([], []))
        buf[0].append(np.array(value, copy=True))
        buf[1].append(step)

    def _observe(self, obs: dict, info: dict, step: int) -> None:
        for key in ("proprio", "privileged"):
            if key in obs:
                self._push(key, obs[key], step)
        stamp = float(self.base.sensor.stamp)
        if "tactile_left" in obs and (self._tactile_stamp is None or stamp != self._tactile_stamp):
            self._tactile_stamp = stamp
            tstep = round(stamp / self.dt)
            self._push("tactile_left", obs["tactile_left"], tstep)
            self._push("tactile_right", obs["tactile_right"], tstep)
        rgb_stamp = float(obs["timestamps"][2])
        images = [k for k in IMAGE_STREAMS if k in obs]
        if images and (self._rgb_stamp is None or rgb_stamp != self._rgb_stamp):
            self._rgb_stamp = rgb_stamp
            istep = round(rgb_stamp / self.dt)
            for k in images:
                self._push(k, obs[k], istep)
        self._push("contact", np.uint8(bool(info["contact"])), step)
        self._push("contact_area", np.float32(info["contact_area"]), step)
        self._push("deformation", np.float32(info["deformation"]), step)
        self._push("tangential_deformation", np.float32(info["tangential_deformation"]), step)
        self._push("normal_force", np.asarray(info["normal_force"], np.float32), step)
        self._push("progress", np.float32(info["progress"]), step)
        self._states.append(self._state())

    # -- protocol -------------------------------------------------------------------------------
    def reset(self, obs: dict, info: dict) -> None:
        self._buf: dict[str, tuple[list, list]] = {}
        self._states: list[np.ndarray] = []
        self._tactile_stamp = None
        self._rgb_stamp = None
        self._step = 0
        self._return = 0.0
        self._last_info = info
        self._observe(obs, info, 0)

    def step(self, action, obs, reward, terminated, truncated, info) -> None:
        self._push("action", np.asarray(action, np.float32), self._step)
        self._step += 1
        self._push("reward", np.float32(reward), self._step)
        self._return += float(reward)
        self._terminated, self._truncated = bool(terminated), bool(truncated)
        self._last_info = info
        self._observe(obs, info, self._step)

    def finish(self, extra_attrs: dict[str, Any] | None = None) -> Episode:
        info = self._last_info
        n = self._step
        streams = {}
        for name, (values, steps) in self._buf.items():
            step = np.asarray(steps, np.int32)
            streams[name] = Stream(np.stack(values), step * self.dt, step)
        outcome = {
            "success": bool(info.get("success", False)),
            "fail": str(info.get("fail", "")),
            "progress": float(info.get("progress", 0.0)),
            "steps": n,
            "terminated": bool(getattr(self, "_terminated", False)),
            "truncated": bool(getattr(self, "_truncated", False)),
            "return": self._return,
            "max_deformation": float(info.get("max_deformation", 0.0)),
        }
        attrs = {**self.attrs, **(extra_attrs or {})}
        attrs.update(
            n_steps=n,
            outcome=outcome,
            perturbations_applied=[dict(p) for p in info.get("perturbations", [])],
        )
        import mujoco

        state_attrs = {"spec": self._spec, "size": self._size, "mujoco": mujoco.__version__}
        return Episode(attrs, streams, np.stack(self._states), state_attrs)


def base_attrs(env, **extra) -> dict[str, Any]:
    """Root attributes describing the env an episode ran in (shared by collection and replay)."""
    base = env.unwrapped
    spec = base.tactile_spec
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "env_id": base.task.env_id(),
        "env_version": int(base.task.version),
        "task": base.task.name,
        "embodiment": base.spec_kwargs["embodiment"],
        "control_hz": float(1.0 / base.control_dt),
        "camera_hz": float(1.0 / (base.control_dt * base.camera_every)),
        "camera_every": int(base.camera_every),
        "tactile_hz": float(spec.rate_hz),
        "spec_kwargs": _jsonable(dict(base.spec_kwargs)),
        "sensor_spec": dataclasses.asdict(spec),
        "provenance": provenance(),
        **extra,
    }


def provenance() -> dict[str, Any]:
    """vtbench version, git commit and library versions of the process writing an episode."""
    import platform

    import mujoco

    import vtbench
    from vtbench.eval.provenance import git_commit

    return {
        "vtbench": vtbench.__version__,
        "git_commit": git_commit(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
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


def tmp_path_for(path: Path) -> Path:
    return path.with_name(f"{path.name}{TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}")


def is_tmp(path: Path) -> bool:
    return TMP_MARK in path.name


def write_episode(path: str | Path, episode: Episode) -> Path:
    """Writes ``episode`` to ``path`` atomically (temporary file, fsync, rename, fsync folder)."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_path_for(path)
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            _write_into(f, episode)
            f.attrs["complete"] = True
            f.flush()
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)
    episode.path = path
    return path


def _write_into(f, episode: Episode) -> None:
    for key, value in episode.attrs.items():
        if key == "complete":
            continue
        if key in JSON_ATTRS:
            f.attrs[key] = json.dumps(_jsonable(value), sort_keys=True)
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
            labels.attrs[k] = json.dumps(_jsonable(v), sort_keys=True) if isinstance(v, dict) else v


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def write_json_atomic(path: str | Path, obj: Any) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_path_for(path)
    tmp.write_text(json.dumps(_jsonable(obj), indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------------
# Reading


def _decode_attrs(attrs) -> dict[str, Any]:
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
        return _decode_attrs(f.attrs)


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
        attrs = _decode_attrs(f.attrs)
        names = list(f["streams"]) if streams is None else [s for s in streams if s in f["streams"]]
        out = {}
        for name in names:
            g = f["streams"][name]
            out[name] = Stream(g["data"][()], g["timestamps"][()], g["step"][()])
        st, st_attrs = None, {}
        if state and "sim" in f:
            st = f["sim/state"][()]
            st_attrs = _decode_attrs(f["sim/state"].attrs)
        lab, lab_attrs = {}, {}
        if labels and "labels" in f:
            lab = {k: f["labels"][k][()] for k in f["labels"]}
            lab_attrs = {
                k: (json.loads(v) if isinstance(v, str) and v[:1] in "{[" else v)
                for k, v in _decode_attrs(f["labels"].attrs).items()
            }
    return Episode(attrs, out, st, st_attrs, lab, lab_attrs, path)


class EpisodeFile:
    """Lazy, sliceable access to one episode file (for training loaders): keeps the file open."""

    def __init__(self, path: str | Path):
        import h5py

        self.path = Path(path)
        self.file = h5py.File(self.path, "r")
        self.attrs = _decode_attrs(self.file.attrs)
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

    def label(self, name: str) -> np.ndarray | None:
        if "labels" in self.file and name in self.file["labels"]:
            return self.file["labels"][name][()]
        return None

    def close(self) -> None:
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------------------------------
# Dataset folder: files, index, verification


def episode_files(root: str | Path, failures: bool = False) -> list[Path]:
    """Finished episode files under ``root`` (temporary files excluded), sorted."""
    root = Path(root)
    dirs = [root / EPISODES_DIR] + ([root / FAILURES_DIR] if failures else [])
    files: list[Path] = []
    for d in dirs:
        if d.is_dir():
            files.extend(p for p in d.rglob(f"*{EPISODE_SUFFIX}") if p.is_file() and not is_tmp(p))
    return sorted(files)


def temp_files(root: str | Path) -> list[Path]:
    return sorted(p for p in Path(root).rglob(f"*{TMP_MARK}*") if p.is_file())


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def index_entry(root: str | Path, path: str | Path, attrs: dict | None = None) -> dict[str, Any]:
    """The index line of one episode file (computed from the file alone)."""
    root, path = Path(root), Path(path)
    attrs = attrs if attrs is not None else read_attrs(path)
    outcome = attrs.get("outcome", {})
    st = path.stat()
    return {
        "file": path.relative_to(root).as_posix(),
        "sha256": sha256_file(path),
        "bytes": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "kind": "failure" if FAILURES_DIR in path.relative_to(root).parts[:1] else "episode",
        "env_id": attrs.get("env_id"),
        "task": attrs.get("task"),
        "object": attrs.get("object"),
        "embodiment": attrs.get("embodiment"),
        "sensor": (attrs.get("sensor_spec") or {}).get("name"),
        "index": attrs.get("episode_index"),
        "attempt": attrs.get("attempt"),
        "seed": attrs.get("seed"),
        "perturbed": bool(attrs.get("perturbations_requested")),
        "success": bool(outcome.get("success", False)),
        "steps": int(attrs.get("n_steps", 0)),
    }


def load_index(root: str | Path) -> list[dict[str, Any]]:
    """Index entries (last entry per file wins; lines from an interrupted append are skipped)."""
    path = Path(root) / INDEX_NAME
    if not path.exists():
        return []
    entries: dict[str, dict] = {}
    for line in path.read_text().splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            continue  # a torn last line
        if isinstance(e, dict) and "file" in e:
            entries[e["file"]] = e
    return [entries[k] for k in sorted(entries)]


def append_index(root: str | Path, entry: dict[str, Any]) -> None:
    with open(Path(root) / INDEX_NAME, "a") as fh:
        fh.write(json.dumps(entry, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def update_index(root: str | Path, paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Recomputes the index entries of ``paths`` (rewritten files) and rewrites the index."""
    root = Path(root)
    entries = {e["file"]: e for e in load_index(root)}
    for p in paths:
        p = Path(p)
        entries[p.relative_to(root).as_posix()] = index_entry(root, p)
    out = [entries[k] for k in sorted(entries)]
    write_index(root, out)
    return out


def write_index(root: str | Path, entries: list[dict[str, Any]]) -> None:
    root = Path(root)
    tmp = tmp_path_for(root / INDEX_NAME)
    tmp.write_text("".join(json.dumps(e, sort_keys=True) + "\n" for e in entries))
    os.replace(tmp, root / INDEX_NAME)


def rebuild_index(root: str | Path, reuse: bool = True) -> list[dict[str, Any]]:
    """Regenerates ``index.jsonl`` from the episode files alone.

    With ``reuse``, an existing entry whose size and mtime still match is kept without re-hashing the
    file. Files that cannot be opened are left out (``vtbench data verify`` names them).
    """
    root = Path(root)
    old = {e["file"]: e for e in load_index(root)} if reuse else {}
    entries = []
    for path in episode_files(root, failures=True):
        rel = path.relative_to(root).as_posix()
        e = old.get(rel)
        st = path.stat()
        if e is not None and e.get("bytes") == st.st_size and e.get("mtime_ns") == st.st_mtime_ns:
            entries.append(e)
            continue
        try:
            entries.append(index_entry(root, path))
        except Exception:  # unreadable file: verify reports it
            continue
    write_index(root, entries)
    return entries


def load_dataset_meta(root: str | Path) -> dict[str, Any]:
    path = Path(root) / DATASET_META
    return json.loads(path.read_text()) if path.exists() else {}


def update_dataset_meta(root: str | Path, **changes) -> dict[str, Any]:
    meta = load_dataset_meta(root)
    meta.setdefault("format", "vtbench-dataset")
    meta.setdefault("schema_version", SCHEMA_VERSION)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(meta.get(k), dict):
            meta[k] = {**meta[k], **v}
        else:
            meta[k] = v
    write_json_atomic(Path(root) / DATASET_META, meta)
    return meta


@dataclass
class VerifyReport:
    checked: int = 0
    ok: list[str] = field(default_factory=list)
    problems: dict[str, list[str]] = field(default_factory=dict)
    ignored_temp: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.problems

    def lines(self) -> Iterator[str]:
        for p in self.ignored_temp:
            yield f"ignored temporary file (unfinished episode): {p}"
        for name, msgs in self.problems.items():
            for m in msgs:
                yield f"CORRUPT {name}: {m}"
        verdict = "OK" if self.passed else "FAILED"
        yield f"{verdict}: {self.checked} file(s) checked, {len(self.problems)} with problems"


def expected_publications(n_steps: int, dt: float, rate_hz: float) -> int:
    """How many fields a sensor of ``rate_hz`` publishes over ``n_steps`` control steps.

    The sensor publishes at reset and then at the first control step at or after each time of its
    grid k / rate_hz (:func:`vtbench.sensors.specs.next_publication`), so its mean rate is the
    spec's (a 25 Hz GelSight Mini on a 60 Hz loop: 25 fields a second, two or three steps apart).
    """
    period = 1.0 / rate_hz
    count, next_publish = 1, next_publication(0.0, period)
    for k in range(1, n_steps + 1):
        t = k * dt
        if t + TIME_EPS >= next_publish:
            count += 1
            next_publish = next_publication(t, period)
    return count


def verify_episode(
    path: str | Path, expected_sha256: str | None = None, full: bool = True
) -> list[str]:
    """Problems found in one episode file (empty list: it is sound)."""
    import h5py

    path = Path(path)
    problems: list[str] = []
    if expected_sha256 is not None and sha256_file(path) != expected_sha256:
        problems.append("sha256 differs from the index (file changed or corrupted)")
    try:
        f = h5py.File(path, "r")
    except Exception as exc:
        return [*problems, f"cannot open as HDF5 (truncated or corrupt): {exc}"]
    try:
        try:
            attrs = _decode_attrs(f.attrs)
        except Exception as exc:
            return [*problems, f"unreadable attributes: {exc}"]
        missing = [a for a in REQUIRED_ATTRS if a not in attrs]
        if missing:
            problems.append(f"missing attributes {missing}")
        if attrs.get("format") != FORMAT:
            problems.append(f"format attribute is {attrs.get('format')!r}, expected {FORMAT!r}")
        if attrs.get("complete") is not True and attrs.get("complete") != 1:
            problems.append("not marked complete")
        for group in ("streams", "sim"):
            if group not in f:
                problems.append(f"missing group /{group}")
        if problems:
            return problems
        n = int(attrs["n_steps"])
        dt = 1.0 / float(attrs["control_hz"])
        streams = f["streams"]
        expect = {name: n + 1 for name in PER_STEP_STREAMS}
        expect.update(action=n, reward=n)
        if "privileged" in streams:
            expect["privileged"] = n + 1
        for name in expect:
            if name not in streams:
                problems.append(f"missing stream {name!r}")
        for name in streams:
            g = streams[name]
            if not all(k in g for k in ("data", "timestamps", "step")):
                problems.append(f"stream {name!r} lacks data/timestamps/step")
                continue
            lens = {k: g[k].shape[0] for k in ("data", "timestamps", "step")}
            if len(set(lens.values())) != 1:
                problems.append(f"stream {name!r}: lengths differ {lens}")
                continue
            if name in expect and lens["data"] != expect[name]:
                problems.append(f"stream {name!r}: {lens['data']} samples, expected {expect[name]}")
            try:
                ts, st = g["timestamps"][()], g["step"][()]
            except Exception as exc:
                problems.append(f"stream {name!r}: unreadable timestamps/steps: {exc}")
                continue
            if len(st) and (np.any(np.diff(st) < 0) or st[0] < 0 or st[-1] > n):
                problems.append(f"stream {name!r}: steps not monotonic within [0, {n}]")
            if len(ts) and not np.allclose(ts, st * dt, atol=1e-9, rtol=0):
                problems.append(f"stream {name!r}: timestamps do not match step * dt")
            if name in TACTILE_STREAMS and len(st):
                rate = float(attrs["tactile_hz"])
                expected = expected_publications(n, dt, rate)
                if abs(len(st) - expected) > 1:
                    problems.append(
                        f"stream {name!r}: {len(st)} samples, {expected} expected at {rate:g} Hz "
                        f"on the {1 / dt:g} Hz control grid"
                    )
            if name in IMAGE_STREAMS:
                every = int(attrs["camera_every"])
                if lens["data"] != n // every + 1:
                    problems.append(
                        f"stream {name!r}: {lens['data']} frames, expected {n // every + 1} "
                        f"(one per {every} control steps)"
                    )
            if full:
                try:
                    g["data"][()]
                except Exception as exc:
                    problems.append(
                        f"stream {name!r}: data unreadable (checksum/truncation): {exc}"
                    )
        if "state" not in f["sim"]:
            problems.append("missing /sim/state")
        else:
            ds = f["sim/state"]
            if ds.shape[0] != n + 1:
                problems.append(f"/sim/state has {ds.shape[0]} rows, expected {n + 1}")
            size = ds.attrs.get("size")
            if size is not None and ds.shape[1] != int(size):
                problems.append(f"/sim/state width {ds.shape[1]} != recorded size {size}")
            if full:
                try:
                    ds[()]
                except Exception as exc:
                    problems.append(f"/sim/state unreadable (checksum/truncation): {exc}")
        if "labels" in f:
            for name in f["labels"]:
                ds = f["labels"][name]
                if ds.shape[0] != n + 1:
                    problems.append(f"label {name!r}: {ds.shape[0]} samples, expected {n + 1}")
                elif full:
                    try:
                        ds[()]
                    except Exception as exc:
                        problems.append(f"label {name!r} unreadable: {exc}")
    except Exception as exc:  # any other read error is a corrupt file
        problems.append(f"read error: {exc}")
    finally:
        f.close()
    return problems


def verify_dataset(root: str | Path, full: bool = True, checksums: bool = True) -> VerifyReport:
    """Checks every episode file under ``root`` (episodes/ and failures/)."""
    root = Path(root)
    report = VerifyReport()
    if not root.is_dir():
        report.problems[str(root)] = ["not a directory"]
        return report
    index = {e["file"]: e for e in load_index(root)} if checksums else {}
    report.ignored_temp = [p.relative_to(root).as_posix() for p in temp_files(root)]
    for path in episode_files(root, failures=True):
        rel = path.relative_to(root).as_posix()
        entry = index.get(rel)
        expected = entry.get("sha256") if entry else None
        probs = verify_episode(path, expected, full=full)
        report.checked += 1
        if probs:
            report.problems[rel] = probs
        else:
            report.ok.append(rel)
    return report
