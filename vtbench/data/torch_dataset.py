"""PyTorch training windows, sampled the way the paper's policies see their inputs.

One sample is anchored at a camera frame (control step t, a multiple of the camera period, 4 at
15 Hz camera / 60 Hz control) and holds (the paper's "Parameter settings", and the schedule of
``vtbench.agents.runtime.ChunkedAgent`` / ``ObservationHistory``):

* ``rgb_wrist``: 2 frames, the current and the previous 15 Hz frame (steps t - 4, t), float in
  [0, 1], shape (2, 3, H, W);
* ``tactile_left`` / ``tactile_right``: the 8 tactile frames of that window at 60 Hz (steps t - 7
  .. t), shape (8, rows, cols, 3); a slower sensor's field is held between publications, as the
  observation holds it;
* ``proprio``: 2 samples at the two visual frames (steps t - 4, t), shape (2, 10);
* ``action``: a chunk of the next 6 actions at 15 Hz, i.e. the 60 Hz actions at steps t, t + 4,
  .., t + 20 (``ChunkedAgent`` executes ``chunk[i]`` at ``t + i / 15`` s, interpolated in between),
  shape (6, 7), with ``action_is_pad`` marking entries past the episode's end (holding the last
  action); Diffusion Policy's padding convention. ``action_key="expert_action"`` reads the
  expert's label of a DART set instead of the executed action (same units and statistics);
* ``tactile_left_at_actions`` / ``tactile_right_at_actions`` (``tactile_at_actions=True``): the
  fields observed at the chunk's action steps (the touch a control-rate decoder reads when it
  emits each action; RDP), standardised like the window's, the last one held past the end;
* ``object_state`` (when ``state_columns`` is given): the chosen columns of the ``privileged``
  stream (the task's observable object state, ``Task.observable_fields``) at the proprio steps,
  shape (2, k), min-max normalised like proprio: the input of the state-oracle policies;
* ``force`` (``force_key="wrench"``): that per-step stream at the step after each action of the
  chunk (the force the action leads to), min-max normalised, the last one held past the end: the
  force label of policies that predict force with their actions (KineDex);
* ``*_steps``: the control step of every entry, ``out_of_band`` / ``recovery`` labels at the 8
  tactile steps (when the dataset is labelled), and ``episode`` (index into ``dataset.files``).

Before the episode start the earliest sample is repeated (the runtime's padding).

Normalisation (``normalize=True``): actions and proprioception are mapped from their per-dimension
[min, max] to [-1, 1] (a constant dimension maps to 0; linearly, unclipped, beyond the range),
tactile fields are standardised with per-channel (x, y, z) mean / std. With
``relative_gripper=True`` the chunk's gripper commands are first taken relative to the finger width
measured at the anchor step (``gripper_width`` in the sample), and mapped with the range of that
offset over the chunk's own lags (its 0.5% / 99.5% quantiles; beyond them clipped, see
:class:`Normalizer`). The statistics are computed once over the *train* split and saved
beside the data as ``norm_stats.json`` with a fingerprint of the episode files they came from;
later datasets (any split) load that file instead of recomputing, and recompute only if the
dataset's train files changed. ``stats_path`` points at another file (e.g. a training set's stats
for an evaluation set) which is then used as is.

Split: an episode belongs to ``test`` if a hash of its file name falls in the lowest
``test_fraction`` (default 10%, the paper's 90/10 split), else to ``train``; ``split=None`` uses all.
"""

from __future__ import annotations

import copy
import hashlib
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from vtbench.data import episode_file, store
from vtbench.learning.normalize import MinMaxNormalizer

STATS_NAME = "norm_stats.json"
STATS_VERSION = 1
OBJECT_STATE_KEY = "object_state"  # the sample key of the observable object state
FORCE_KEY = "force"  # the sample key of a force stream at the chunk's steps (force_key)
# Per-step streams some sets record and whose min/max the statistics keep when they do.
OPTIONAL_MINMAX_STREAMS = ("privileged", "wrench")
AT_ACTIONS = "_at_actions"  # suffix of a tactile key's fields at the chunk's action steps
GRIPPER_ACTION = 6  # the action's gripper width command, in [-1, 1] (2 x width - 1)
GRIPPER_PROPRIO = 7 + 2  # proprio's measured finger width, in [0, 1] (after position and 2 axes)
GRIPPER_OFFSET = "gripper_offset"  # the range a relative gripper command is mapped with
# Statistics key of the gripper offset's range at every lag (control steps between the width's
# measurement and the command) up to GRIPPER_OFFSET_HORIZON, the longest chunk of any agent (20
# actions at 15 Hz, 80 steps): a dataset takes the range over its own chunk's lags from it.
GRIPPER_OFFSET_BY_LAG = "gripper_offset_by_lag"
GRIPPER_OFFSET_HORIZON = 80
# The offset's range is its 0.5% / 99.5% quantiles, not its min / max: the extremes are the few
# steps where the fingers swing open or shut (a grasp's close: -1.2, a 0.004 quantile), which a
# min / max range would make as wide as the absolute command's and which clipping only slows
# (the next plan takes its offset from the width the fingers reached).
GRIPPER_OFFSET_QUANTILE = 0.005
GRIPPER_WIDTH_KEY = "gripper_width"  # the sample key of the measured width at the anchor step


def split_of(relpath: str, test_fraction: float) -> str:
    h = int(hashlib.sha256(relpath.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return "test" if h < test_fraction else "train"


def dataset_files(
    root: str | Path,
    split: str | None = "train",
    test_fraction: float = 0.1,
    failures: bool = False,
) -> list[Path]:
    root = Path(root)
    files = store.episode_files(root, failures=failures)
    if split is None:
        return files
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train', 'test' or None, got {split!r}")
    return [p for p in files if split_of(p.relative_to(root).as_posix(), test_fraction) == split]


def fingerprint(root: str | Path, files: list[Path]) -> str:
    root = Path(root)
    h = hashlib.sha256()
    for p in files:
        st = p.stat()
        h.update(f"{p.relative_to(root).as_posix()}:{st.st_size}\n".encode())
    return h.hexdigest()


def compute_stats(
    files: list[Path], tactile_keys=None, proprio_key: str = "proprio"
) -> dict[str, Any]:
    """min/max of actions, proprio and (where recorded) the privileged vector and the wrist
    wrench, per-channel mean/std of each tactile key (float64 sums).

    ``tactile_keys=None``: every ``tactile*`` stream the episodes hold, so that the statistics
    saved beside a dataset serve any later choice of keys."""
    if not files:
        raise ValueError("no episodes to compute normalisation statistics from")
    lo: dict[str, np.ndarray] = {}
    hi: dict[str, np.ndarray] = {}
    sums: dict[str, np.ndarray] = {}
    sqs: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    offsets: dict[int, list[np.ndarray]] = {}
    for path in files:
        with episode_file.EpisodeFile(path) as ef:
            for key in ("action", proprio_key, *OPTIONAL_MINMAX_STREAMS):
                if key in OPTIONAL_MINMAX_STREAMS and not ef.has(key):
                    continue
                x = ef.file["streams"][key]["data"][()].astype(np.float64)
                lo[key] = np.minimum(lo[key], x.min(0)) if key in lo else x.min(0)
                hi[key] = np.maximum(hi[key], x.max(0)) if key in hi else x.max(0)
            lagged = gripper_offsets(
                ef.file["streams"]["action"]["data"][()],
                ef.file["streams"][proprio_key]["data"][()],
            )
            for d, x in enumerate(lagged):
                offsets.setdefault(d, []).append(x.astype(np.float32))
            keys = tactile_keys
            if keys is None:
                keys = [k for k in ef.file["streams"] if k.startswith("tactile")]
            for key in keys:
                if not ef.has(key):
                    continue
                x = ef.file["streams"][key]["data"][()].astype(np.float64).reshape(-1, 3)
                sums[key] = sums.get(key, 0.0) + x.sum(0)
                sqs[key] = sqs.get(key, 0.0) + (x * x).sum(0)
                counts[key] = counts.get(key, 0) + len(x)
    q = GRIPPER_OFFSET_QUANTILE
    bounds = [np.quantile(np.concatenate(offsets[d]), [q, 1.0 - q]) for d in sorted(offsets)]
    stats: dict[str, Any] = {
        "action": {"min": lo["action"].tolist(), "max": hi["action"].tolist()},
        "proprio": {"min": lo[proprio_key].tolist(), "max": hi[proprio_key].tolist()},
        GRIPPER_OFFSET_BY_LAG: {
            "quantile": q,
            "low": [float(b[0]) for b in bounds],
            "high": [float(b[1]) for b in bounds],
        },
    }
    for key in OPTIONAL_MINMAX_STREAMS:
        if key in lo:
            stats[key] = {"min": lo[key].tolist(), "max": hi[key].tolist()}
    for key in sums:
        mean = sums[key] / counts[key]
        var = np.maximum(sqs[key] / counts[key] - mean * mean, 0.0)
        stats[key] = {"mean": mean.tolist(), "std": np.sqrt(var).tolist(), "count": counts[key]}
    return stats


def gripper_offsets(actions: np.ndarray, proprio: np.ndarray) -> list[np.ndarray]:
    """An episode's gripper commands relative to the width measured ``d`` steps before each, for
    every lag ``d`` in 0..``GRIPPER_OFFSET_HORIZON`` the episode is long enough for (element
    ``d``; action units: command - (2 x width - 1)).

    ``actions`` (n, 7) and ``proprio`` (n + 1, 10): action t is taken after proprio t."""
    cmd = np.asarray(actions, np.float64)[:, GRIPPER_ACTION]
    width = 2.0 * np.asarray(proprio, np.float64)[: len(cmd), GRIPPER_PROPRIO] - 1.0
    n = len(cmd)
    return [cmd[d:] - width[: n - d] for d in range(min(GRIPPER_OFFSET_HORIZON, n - 1) + 1)]


def gripper_offset_range(stats: dict[str, Any], lags) -> dict[str, list[float]]:
    """The ``gripper_offset`` statistics of a chunk whose commands lie ``lags`` steps after
    its plan: the union of the per-lag quantile ranges (0 included, the command that holds the
    width)."""
    if GRIPPER_OFFSET_BY_LAG not in stats:
        raise KeyError(
            f"no {GRIPPER_OFFSET_BY_LAG!r} statistics for a relative gripper command (have "
            f"{sorted(stats)}); a norm_stats.json written before them is recomputed when a "
            f"dataset with relative_gripper=True loads it, a given stats_path is not"
        )
    by_lag = stats[GRIPPER_OFFSET_BY_LAG]
    longest = len(by_lag["low"]) - 1
    idx = [min(int(d), longest) for d in lags]
    low = min(0.0, *(by_lag["low"][d] for d in idx))
    high = max(0.0, *(by_lag["high"][d] for d in idx))
    return {"min": [low], "max": [high], "lags": sorted(set(idx))}


def load_or_compute_stats(
    root: str | Path,
    test_fraction: float = 0.1,
    stats_path: str | Path | None = None,
    tactile_keys=("tactile_left", "tactile_right"),
    minmax_keys: tuple[str, ...] = (),
) -> tuple[dict, str]:
    """(stats, source) with source "loaded", "computed" or "given"; ``minmax_keys``: optional
    streams (:data:`OPTIONAL_MINMAX_STREAMS`) whose statistics the caller needs (a file written
    before they were kept is redone)."""
    if stats_path is not None:
        data = json.loads(Path(stats_path).read_text())
        return data["stats"], "given"
    root = Path(root)
    path = root / STATS_NAME
    train = dataset_files(root, "train", test_fraction)
    if not train:  # a tiny dataset may hash every file into test: use them all
        train = dataset_files(root, None)
    fp = fingerprint(root, train)
    if path.exists():
        data = json.loads(path.read_text())
        needed = {*tactile_keys, *minmax_keys}
        missing = sorted(needed - set(data.get("stats", {})))
        if data.get("fingerprint") != fp or data.get("version") != STATS_VERSION:
            warnings.warn(
                f"{path} was computed from other episode files; recomputing it", stacklevel=3
            )
        elif missing:  # written for fewer keys (before statistics covered every tactile stream)
            warnings.warn(f"{path} has no statistics of {missing}; recomputing it", stacklevel=3)
        else:
            return data["stats"], "loaded"
    stats = compute_stats(train)
    episode_file.write_json_atomic(
        path,
        {
            "version": STATS_VERSION,
            "fingerprint": fp,
            "episodes": len(train),
            "split": "train",
            "test_fraction": test_fraction,
            "stats": stats,
            "how": "action/proprio: per-dimension min/max -> [-1, 1]; tactile: per-channel mean/std",
        },
    )
    return stats, "computed"


class Normalizer:
    """Applies (and inverts) the saved statistics (min-max: :class:`MinMaxNormalizer`).

    ``clip_observations``: clip min-max inputs to the training range, as the learning core did
    before observations were mapped linearly; only models trained that way ask for it, so that
    their committed rows reproduce.

    ``relative_gripper``: the gripper command of an action is learned as its offset from the
    finger width measured when the chunk was planned, mapped with the offset's own range
    (``gripper_offset`` statistics: the quantile range over the lags of the dataset's chunk,
    :func:`gripper_offset_range`; an offset beyond it is clipped). Why: the finger servo's
    force is proportional to that offset, so the grip a task needs is a few hundredths of the
    width range (holding a 6 g object turning in the hand: a squeeze of 0.02 in action units
    against a width range of 0.4); an absolute command puts that within the policy's error. Models trained before it
    read absolute commands.
    """

    def __init__(
        self, stats: dict[str, Any], clip_observations: bool = False, relative_gripper=False
    ):
        self.stats = stats
        self.clip = bool(clip_observations)
        self.relative_gripper = bool(relative_gripper)
        keys = [k for k in ("action", "proprio", *OPTIONAL_MINMAX_STREAMS) if k in stats]
        self._mm = {key: MinMaxNormalizer.from_stats(stats[key]) for key in keys}
        if self.relative_gripper:
            if GRIPPER_OFFSET not in stats:
                raise KeyError(
                    f"no {GRIPPER_OFFSET!r} statistics for a relative gripper command (have "
                    f"{sorted(stats)}); statistics written before it are recomputed when a "
                    f"dataset with relative_gripper=True asks for them"
                )
            action = {k: list(v) for k, v in stats["action"].items()}
            for k in ("min", "max"):
                action[k][GRIPPER_ACTION] = stats[GRIPPER_OFFSET][k][0]
            self._mm["action"] = MinMaxNormalizer.from_stats(action)
        self._selected: dict[tuple, MinMaxNormalizer] = {}
        self._ms = {
            k: (
                np.asarray(v["mean"], np.float32),
                np.maximum(np.asarray(v["std"], np.float32), 1e-6),
            )
            for k, v in stats.items()
            if k.startswith("tactile")
        }

    def _minmax_of(self, key: str, columns=None):
        if key not in self._mm:
            raise KeyError(
                f"no min-max statistics of {key!r} (have {sorted(self._mm)}); statistics written "
                f"before the privileged vector was kept are recomputed when a dataset asks for it"
            )
        if columns is None:
            return self._mm[key]
        cols = tuple(int(c) for c in columns)
        norm = self._selected.get((key, cols))
        if norm is None:
            norm = self._selected[(key, cols)] = self._mm[key].select(cols)
        return norm

    def minmax(self, key: str, x: np.ndarray, columns=None) -> np.ndarray:
        """``x`` min-max normalised with ``key``'s statistics (of ``columns`` only, when given:
        ``x`` then holds just those columns)."""
        return self._minmax_of(key, columns).normalize(np.asarray(x, np.float32), clip=self.clip)

    def unminmax(self, key: str, y: np.ndarray, columns=None) -> np.ndarray:
        return self._minmax_of(key, columns).unnormalize(np.asarray(y, np.float32))

    def standardize(self, key: str, x: np.ndarray) -> np.ndarray:
        mean, std = self._ms[key]
        return ((x - mean) / std).astype(np.float32)

    def normalize_action(self, a: np.ndarray, width=None) -> np.ndarray:
        """Actions (..., 7) in env units -> the policy's space; ``width``: the measured finger
        width (proprio, [0, 1]) the gripper offset is taken from, broadcastable to
        ``a[..., 6]``; needed with ``relative_gripper``."""
        a = np.array(a, np.float32)
        if not self.relative_gripper:
            return self.minmax("action", a)
        a[..., GRIPPER_ACTION] -= self._gripper_base(width)
        y = self.minmax("action", a)
        # An offset beyond its quantile range is clipped (an action may be, an input not).
        y[..., GRIPPER_ACTION] = np.clip(y[..., GRIPPER_ACTION], -1.0, 1.0)
        return y

    def unnormalize_action(self, y: np.ndarray, width=None) -> np.ndarray:
        """The inverse of :meth:`normalize_action` (env units)."""
        a = self.unminmax("action", y)
        if self.relative_gripper:
            a[..., GRIPPER_ACTION] += self._gripper_base(width)
        return a

    @staticmethod
    def _gripper_base(width) -> np.ndarray:
        if width is None:
            raise ValueError(
                "this model's gripper command is relative to the measured finger width: pass "
                "the width (proprio[..., 9]) at the planning step"
            )
        return 2.0 * np.asarray(width, np.float32) - 1.0


class WindowDataset(Dataset):
    """A ``torch.utils.data.Dataset`` of multi-rate training windows (see the module docstring).

    Every episode's window streams (``visual_keys``, ``tactile_keys``, ``proprio_key``,
    ``action``) and its labels are read once, at construction, into memory in the dtypes the file
    stores (camera frames stay uint8 and become float only per sample; tactile fields stay as
    stored), and every sample is cut from there: opening an HDF5 file per window cost 5-32 ms,
    most of it in decompressing whole chunks for a few rows. Loading at construction rather than on
    first touch per episode: the DataLoader's forked workers then share the parent's arrays
    (copy-on-write) instead of each decompressing every episode its shuffled indices reach, and an
    unreadable file fails before training starts rather than mid-epoch.

    Memory: about 20 kB per control step with a 64 px camera, 17 kB of it the two float32 tactile
    fields (35 x 20 x 3 each); a 150-episode grasp set of ~220 steps each holds about 0.7 GB.

    Measured (one thread; construction with ``norm_stats.json`` already written, then ``ds[i]`` for
    every window, split=None), before -> after::

        vtbench collect --task probe --objects box --episodes 8 --image-size 64 --out runs/probe64
        vtbench collect --task grasp --episodes 2 --image-size 64 --out runs/grasp64

        probe, 8 episodes, 330 windows:  0.04 s + 2.3-2.5 s (7 ms / window) -> 0.18 s + 0.21 s
        grasp, 10 episodes, 556 windows: 0.03 s + 2.8 s (5 ms / window)     -> 0.36 s + 0.51 s
    """

    def __init__(
        self,
        root: str | Path,
        split: str | None = "train",
        visual_keys: tuple[str, ...] = ("rgb_wrist",),
        tactile_keys: tuple[str, ...] = ("tactile_left", "tactile_right"),
        proprio_key: str = "proprio",
        visual_frames: int = 2,
        tactile_frames: int = 8,
        proprio_samples: int = 2,
        action_chunk: int = 6,
        chunk_hz: float = 15.0,
        normalize: bool = True,
        stats_path: str | Path | None = None,
        test_fraction: float = 0.1,
        failures: bool = False,
        state_columns: tuple[int, ...] | None = None,
        action_key: str = "action",
        tactile_at_actions: bool = False,
        force_key: str | None = None,
        point_cloud=None,
        point_cloud_key: str = "point_cloud",
        relative_gripper: bool = False,
    ):
        self.root = Path(root)
        self.relative_gripper = bool(relative_gripper)
        self.action_key = action_key
        self.force_key = force_key
        # A vtbench.sim.pointcloud.PointCloudConfig: clouds of the wrist depth frames.
        self.point_cloud, self.point_cloud_key = point_cloud, point_cloud_key
        self._clouds: dict[tuple[int, int], np.ndarray] = {}
        self.tactile_at_actions = bool(tactile_at_actions)
        self.files = dataset_files(self.root, split, test_fraction, failures)
        if not self.files:
            raise ValueError(f"no {split or ''} episodes under {self.root}")
        self.visual_keys = tuple(visual_keys)
        self.tactile_keys = tuple(tactile_keys)
        self.proprio_key = proprio_key
        self.counts = {
            "visual": visual_frames,
            "tactile": tactile_frames,
            "proprio": proprio_samples,
            "action": action_chunk,
        }
        self.state_columns = None if state_columns is None else tuple(map(int, state_columns))
        labels = (action_key,) if action_key != "action" else ()
        streams = (*self.visual_keys, *self.tactile_keys, proprio_key, "action", *labels)
        if self.state_columns is not None:
            streams = (*streams, "privileged")
        if force_key is not None:
            streams = (*streams, force_key)
        if point_cloud is not None:
            streams = (*streams, "depth_wrist")
        self.episodes = [episode_file.load_episode(p, streams, state=False) for p in self.files]
        first = self.episodes[0].attrs
        self.control_hz = float(first["control_hz"])
        self.camera_every = int(first["camera_every"])
        self.strides = {
            "visual": self.camera_every,
            "tactile": 1,
            "proprio": self.camera_every,
            "action": max(1, round(self.control_hz / chunk_hz)),
        }
        self.samples: list[tuple[int, int]] = []
        self.lengths = []
        for i, ep in enumerate(self.episodes):
            if int(ep.attrs["camera_every"]) != self.camera_every:
                raise ValueError(f"{ep.path}: camera period differs from the first episode's")
            self.lengths.append(ep.n_steps)
            self.samples.extend((i, t) for t in range(0, ep.n_steps, self.camera_every))
            if action_key not in ep.streams:
                raise ValueError(
                    f"{ep.path} has no {action_key!r} stream to train on (an expert_action label "
                    f"is recorded by DART collection: vtbench collect --dart-noise S)"
                )
            if force_key is not None and force_key not in ep.streams:
                raise ValueError(
                    f"{ep.path} has no {force_key!r} stream, the force this policy learns to "
                    f"predict; re-render the set with it: vtbench data replay {self.root} "
                    f"--obs-mode all --out NEW_DIR"
                )
            if point_cloud is not None and "depth_wrist" not in ep.streams:
                raise ValueError(
                    f"{ep.path} has no depth_wrist stream to build point clouds from; re-render "
                    f"the set with it: vtbench data replay {self.root} --obs-mode all --out NEW_DIR"
                )
            if self.state_columns is not None and "privileged" not in ep.streams:
                raise ValueError(
                    f"{ep.path} has no privileged stream; the object state is read from it "
                    f"(collect with privileged=True, as vtbench data build does)"
                )
        self.normalize = normalize
        self.stats, self.stats_source = None, None
        self.normalizer = None
        if normalize:
            self.stats, self.stats_source = load_or_compute_stats(
                self.root,
                test_fraction,
                stats_path,
                self.tactile_keys,
                minmax_keys=(
                    *(("privileged",) if self.state_columns is not None else ()),
                    *((force_key,) if force_key is not None else ()),
                    *((GRIPPER_OFFSET_BY_LAG,) if self.relative_gripper else ()),
                ),
            )
            if self.relative_gripper:
                lags = self.strides["action"] * np.arange(action_chunk)
                self.stats = {**self.stats, GRIPPER_OFFSET: gripper_offset_range(self.stats, lags)}
            self.normalizer = Normalizer(self.stats, relative_gripper=self.relative_gripper)

    def __len__(self) -> int:
        return len(self.samples)

    def without_images(self) -> WindowDataset:
        """The same windows without the camera frames (shares the loaded episodes): for a stage
        of training that reads no image, e.g. RDP's tokenizer, whose batches then cost the
        touch and the actions only."""
        view = copy.copy(self)
        view.visual_keys = ()
        return view

    def cloud(self, i: int, step: int) -> np.ndarray:
        """The point cloud of episode ``i``'s wrist depth frame at ``step`` (cached), built as
        the runtime builds it: :func:`vtbench.sim.pointcloud.episode_cloud`."""
        key = (i, step)
        if key not in self._clouds:
            from vtbench.sim.pointcloud import episode_cloud

            ep = self.episodes[i]
            depth = ep.streams["depth_wrist"].at(np.array([step]))[0]
            proprio = ep.streams[self.proprio_key].at(np.array([step]))[0]
            self._clouds[key] = episode_cloud(
                depth,
                proprio,
                ep.attrs.get("wrist_camera") or {},
                int(ep.attrs["seed"]),
                step,
                self.point_cloud,
            )
        return self._clouds[key]

    def steps(self, stream: str, t: int, n_steps: int) -> np.ndarray:
        """Control steps of the window entries of ``stream`` anchored at step ``t``."""
        k, s = self.counts[stream], self.strides[stream]
        if stream == "action":
            return t + s * np.arange(k)
        return np.maximum(t - s * np.arange(k - 1, -1, -1), 0)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        i, t = self.samples[idx]
        ep = self.episodes[i]
        n = self.lengths[i]
        out: dict[str, Any] = {"episode": torch.tensor(i), "anchor_step": torch.tensor(t)}
        vsteps = self.steps("visual", t, n)
        for key in self.visual_keys:
            if key in ep.streams:
                img = ep.streams[key].at(vsteps)
                if img.ndim == 4:  # (V, H, W, C) -> (V, C, H, W)
                    img = np.ascontiguousarray(img.transpose(0, 3, 1, 2))
                x = img.astype(np.float32) / 255.0 if img.dtype == np.uint8 else img
                out[key] = torch.from_numpy(np.ascontiguousarray(x))
        if self.point_cloud is not None:
            clouds = [self.cloud(i, int(s)) for s in vsteps]
            out[self.point_cloud_key] = torch.from_numpy(np.stack(clouds))
        tsteps = self.steps("tactile", t, n)
        for key in self.tactile_keys:
            if key in ep.streams:
                x = ep.streams[key].at(tsteps)
                if self.normalizer is not None:
                    x = self.normalizer.standardize(key, x)
                out[key] = torch.from_numpy(np.ascontiguousarray(x))
        psteps = self.steps("proprio", t, n)
        p = ep.streams[self.proprio_key].at(psteps)
        width = p[-1, GRIPPER_PROPRIO]  # the anchor step's (psteps ends at t), before normalising
        if self.normalizer is not None:
            p = self.normalizer.minmax("proprio", p)
        out[self.proprio_key] = torch.from_numpy(np.ascontiguousarray(p))
        if self.state_columns is not None:
            x = ep.streams["privileged"].at(psteps)[:, self.state_columns]
            if self.normalizer is not None:
                x = self.normalizer.minmax("privileged", x, self.state_columns)
            out[OBJECT_STATE_KEY] = torch.from_numpy(np.ascontiguousarray(x, np.float32))
        asteps = self.steps("action", t, n)
        pad = asteps > n - 1
        a = ep.streams[self.action_key].data[np.minimum(asteps, n - 1)]
        if self.normalizer is not None:
            a = self.normalizer.normalize_action(a, width)
        out["action"] = torch.from_numpy(np.ascontiguousarray(a))
        out[GRIPPER_WIDTH_KEY] = torch.tensor(float(width))
        out["action_is_pad"] = torch.from_numpy(pad)
        if self.force_key is not None:
            # The force each action of the chunk leads to: the stream's sample after it.
            f = ep.streams[self.force_key].at(np.minimum(asteps + 1, n))
            if self.normalizer is not None:
                f = self.normalizer.minmax(self.force_key, f)
            out[FORCE_KEY] = torch.from_numpy(np.ascontiguousarray(f, np.float32))
        if self.tactile_at_actions:
            for key in self.tactile_keys:
                x = ep.streams[key].at(np.minimum(asteps, n - 1))
                if self.normalizer is not None:
                    x = self.normalizer.standardize(key, x)
                out[f"{key}{AT_ACTIONS}"] = torch.from_numpy(np.ascontiguousarray(x))
        for name in ("out_of_band", "recovery"):
            lab = ep.labels.get(name)
            if lab is not None:
                out[name] = torch.from_numpy(lab[tsteps].astype(np.bool_))
        out["visual_steps"] = torch.from_numpy(vsteps.astype(np.int64))
        out["tactile_steps"] = torch.from_numpy(tsteps.astype(np.int64))
        out["proprio_steps"] = torch.from_numpy(psteps.astype(np.int64))
        out["action_steps"] = torch.from_numpy(asteps.astype(np.int64))
        return out
