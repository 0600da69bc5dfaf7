"""Exports of the native store: Minari (Farama's offline-RL HDF5) and the LeRobotDataset v3 layout.

Both target formats have one time axis, so each picks one rate and resamples the others:

* **Minari** (``export_minari``): the control rate, 60 Hz, one Minari step per env step, exactly the
  observation the env returned: ``proprio``, ``privileged``, ``tactile_left`` / ``tactile_right``
  (a slower sensor's field held between publications), and with ``images=True`` the camera frames
  held between renders (the env's own observation; off by default since it stores each 15 Hz frame
  four times). Rewards, terminations / truncations from the episode outcome, ``infos`` with
  ``success``, ``contact`` and (if labelled) ``out_of_band`` / ``recovery``. The dataset id defaults
  to ``vtbench/<task>-expert-v0``; it is written under ``OUT`` (Minari's ``MINARI_DATASETS_PATH``)
  and loads with ``minari.load_dataset(id)`` once that variable points at ``OUT``.
* **LeRobotDataset v3** (``export_lerobot``): the visual rate, 15 fps, the paper's policy rate. Frame
  j is control step 4j: ``observation.state`` (proprio), ``observation.environment_state``
  (privileged), ``observation.tactile_left`` / ``_right`` as a per-frame window of the last 4 tactile
  frames (steps 4j - 3 .. 4j, shape (4, rows, cols, 3): LeRobot's workaround for multi-rate data),
  ``action`` (the 60 Hz action at step 4j, the chunk convention of ``vtbench.agents.runtime``),
  ``next.reward`` (the reward summed over the frame's 4 control steps), ``next.done``,
  ``observation.recovery`` / ``observation.out_of_band`` (labels at step 4j, when labelled), and the
  wrist camera as mp4 video. Layout: ``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet``,
  ``meta/episodes/chunk-000/file-000.parquet``, ``data/chunk-000/file-NNN.parquet`` and
  ``videos/observation.images.wrist/chunk-000/file-NNN.mp4`` (several episodes per file, located by
  ``dataset_from_index`` / ``dataset_to_index`` and ``from_timestamp`` / ``to_timestamp``). Written
  with pyarrow and OpenCV only: the ``lerobot`` package itself is not a dependency. Videos are
  MPEG-4 part 2 (``mp4v``, the encoder every OpenCV wheel has; ``video.codec`` = "mpeg4" in
  ``info.json``); LeRobot's own default is AV1, and its pyav / torchcodec decoders read mpeg4 too.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.data import episode_file, store

LEROBOT_FPS = 15
TACTILE_WINDOW = 4
CHUNKS_SIZE = 1000


def _episodes(root: Path, failures: bool) -> list[Path]:
    files = store.episode_files(root, failures=failures)
    if not files:
        raise ValueError(f"no episodes under {root}")
    return files


# --------------------------------------------------------------------------------------------------
# Minari


@contextmanager
def _minari_path(path: Path):
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _per_step(ep: episode_file.Episode, name: str) -> np.ndarray:
    s = ep.streams[name]
    return s.at(np.arange(ep.n_steps + 1))


def export_minari(
    root: str | Path,
    out: str | Path,
    dataset_id: str | None = None,
    images: bool = False,
    failures: bool = False,
    overwrite: bool = False,
) -> str:
    """Writes a Minari dataset under ``out``; returns its id."""
    import minari
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    from vtbench.data.collect import make_env

    root, out = Path(root), Path(out)
    files = _episodes(root, failures)
    first = episode_file.load_episode(files[0], state=False, labels=False)
    task = first.attrs["task"]
    dataset_id = dataset_id or f"vtbench/{task}-expert-v0"
    env = make_env(first.attrs["env_id"], first.attrs["env_kwargs"])
    full = env.unwrapped.observation_space
    keys = [
        k
        for k in ("proprio", "privileged", "tactile_left", "tactile_right")
        if k in full.spaces and k in first.streams
    ]
    if images:
        keys += [k for k in episode_file.IMAGE_STREAMS if k in full.spaces and k in first.streams]
    obs_space = spaces.Dict({k: full.spaces[k] for k in keys})
    env_spec = env.spec
    env.close()

    buffers = []
    for i, path in enumerate(files):
        ep = episode_file.load_episode(path, state=False)
        n = ep.n_steps
        obs = {k: _per_step(ep, k) for k in keys}
        for k in ("tactile_left", "tactile_right"):
            if k in obs:  # the env clips the published field to its observation bounds
                b = full.spaces[k]
                obs[k] = np.clip(obs[k], b.low, b.high).astype(np.float32)
        out_ = ep.outcome
        terminations = np.zeros(n, bool)
        truncations = np.zeros(n, bool)
        terminations[-1] = bool(out_.get("terminated", False))
        truncations[-1] = bool(out_.get("truncated", False)) or not terminations[-1]
        infos = {
            "success": np.r_[np.zeros(n, bool), [bool(out_.get("success"))]],
            "contact": ep.streams["contact"].data.astype(bool),
        }
        for name in ("out_of_band", "recovery"):
            if name in ep.labels:
                infos[name] = ep.labels[name].astype(bool)
        buffers.append(
            EpisodeBuffer(
                id=i,
                seed=int(ep.attrs["seed"]),
                # Minari stores options as HDF5 attributes: the perturbation list goes in as JSON.
                options={"perturbations": json.dumps(ep.attrs.get("perturbations_requested", []))},
                observations=obs,
                actions=ep.streams["action"].data.astype(np.float32),
                rewards=ep.streams["reward"].data.astype(np.float64).tolist(),
                terminations=terminations.tolist(),
                truncations=truncations.tolist(),
                infos=infos,
            )
        )
    out.mkdir(parents=True, exist_ok=True)
    with _minari_path(out), warnings.catch_warnings():
        # Minari warns about unset optional metadata (permalink, e-mail, eval env).
        warnings.simplefilter("ignore", UserWarning)
        target = out / dataset_id
        if target.exists():
            if not overwrite:
                raise FileExistsError(f"{target} exists; pass overwrite=True (--overwrite)")
            shutil.rmtree(target)
        minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=env_spec,
            observation_space=obs_space,
            action_space=spaces.Box(-1.0, 1.0, (7,), np.float32),
            algorithm_name=f"vtbench scripted expert ({task})",
            author="vtbench",
            description=(
                f"vtbench {first.attrs['env_id']} expert demonstrations exported from the native "
                f"multi-rate store at the {first.attrs['control_hz']:g} Hz control rate"
                + (" (camera frames held between 15 Hz renders)" if images else "")
            ),
            jpeg_encoding=False,
        )
    return dataset_id


def load_minari(out: str | Path, dataset_id: str):
    """``minari.load_dataset`` with ``MINARI_DATASETS_PATH`` pointed at ``out``."""
    import minari

    with _minari_path(Path(out)):
        return minari.load_dataset(dataset_id)


# --------------------------------------------------------------------------------------------------
# LeRobot v3 layout


def _fixed_list(values: np.ndarray, shape: tuple[int, ...]):
    """A pyarrow array of nested fixed-size lists holding rows of ``shape`` (row-major)."""
    import pyarrow as pa

    flat = pa.array(np.ascontiguousarray(values).reshape(-1))
    arr = flat
    for size in reversed(shape):
        arr = pa.FixedSizeListArray.from_arrays(arr, size)
    return arr


def _hf_feature(dtype: str, shape: tuple[int, ...]) -> dict[str, Any]:
    """The Hugging Face ``datasets`` feature of a column (kept in the parquet schema metadata)."""
    if shape in ((), (1,)):
        return {"dtype": dtype, "_type": "Value"}
    if len(shape) == 1:
        return {
            "feature": {"dtype": dtype, "_type": "Value"},
            "length": shape[0],
            "_type": "Sequence",
        }
    return {"shape": list(shape), "dtype": dtype, "_type": f"Array{len(shape)}D"}


def _video_writer(path: Path, fps: int, size: tuple[int, int]):
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    # MPEG-4 part 2: the encoder every OpenCV wheel ships (H.264 needs a system ffmpeg/openh264).
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (size[1], size[0]))
    if not w.isOpened():
        raise RuntimeError(f"OpenCV cannot write an mp4v video to {path}")
    return w, "mpeg4"


def _stats(x: np.ndarray, axis) -> dict[str, Any]:
    x = x.astype(np.float64)
    return {
        "min": x.min(axis).tolist(),
        "max": x.max(axis).tolist(),
        "mean": x.mean(axis).tolist(),
        "std": x.std(axis).tolist(),
        "count": [int(x.shape[0])],
    }


def export_lerobot(
    root: str | Path,
    out: str | Path,
    fps: int = LEROBOT_FPS,
    tactile_window: int = TACTILE_WINDOW,
    episodes_per_file: int = 50,
    failures: bool = False,
    overwrite: bool = False,
    task_text: str | None = None,
) -> Path:
    """Writes the LeRobotDataset v3 layout of the dataset at ``root`` into ``out``."""
    import cv2
    import pyarrow as pa
    import pyarrow.parquet as pq

    root, out = Path(root), Path(out)
    files = _episodes(root, failures)
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{out} is not empty; pass overwrite=True (--overwrite)")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    first = episode_file.read_attrs(files[0])
    every = round(float(first["control_hz"]) / fps)
    if every != int(first["camera_every"]):
        raise ValueError(
            f"fps {fps} does not match the dataset's camera rate {first['camera_hz']:g} Hz"
        )
    task = first["task"]
    task_text = task_text or f"{task}: {first['env_id']} expert demonstration"
    video_key = "observation.images.wrist"
    features: dict[str, dict[str, Any]] = {}
    all_cols: dict[str, list[np.ndarray]] = {}
    episodes_rows: list[dict[str, Any]] = []
    per_ep_stats: list[dict[str, Any]] = []
    global_index = 0
    writer = None
    codec = None
    video_t = 0.0
    file_index = -1
    data_rows: dict[str, list] = {}

    def flush_data():
        if not data_rows or not data_rows.get("index"):
            return
        arrays, fields = [], []
        hf = {}
        for name, chunks in data_rows.items():
            x = np.concatenate(chunks)
            shape = tuple(features[name]["shape"])
            if shape == (1,):
                arr = pa.array(x.reshape(-1))
            else:
                arr = _fixed_list(x, shape)
            arrays.append(arr)
            fields.append(name)
            hf[name] = _hf_feature(features[name]["dtype"], shape)
        table = pa.Table.from_arrays(arrays, names=fields)
        meta = {b"huggingface": json.dumps({"info": {"features": hf}}).encode()}
        table = table.replace_schema_metadata(meta)
        path = out / "data" / f"chunk-000/file-{file_index:03d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        data_rows.clear()

    for e, path in enumerate(files):
        if e % episodes_per_file == 0:
            flush_data()
            if writer is not None:
                writer.release()
                writer = None
            file_index += 1
            video_t = 0.0
        ep = episode_file.load_episode(path, state=False)
        n = ep.n_steps
        steps = np.arange(0, n, every)  # frames that have an action
        nf = len(steps)
        cols: dict[str, np.ndarray] = {}
        cols["observation.state"] = ep.streams["proprio"].at(steps).astype(np.float32)
        if "privileged" in ep.streams:
            cols["observation.environment_state"] = (
                ep.streams["privileged"].at(steps).astype(np.float32)
            )
        for side in ("left", "right"):
            s = ep.streams[f"tactile_{side}"]
            win = np.maximum(steps[:, None] - np.arange(tactile_window - 1, -1, -1)[None], 0)
            cols[f"observation.tactile_{side}"] = (
                s.at(win.reshape(-1))
                .reshape(nf, tactile_window, *s.data.shape[1:])
                .astype(np.float32)
            )
        cols["action"] = ep.streams["action"].data[steps].astype(np.float32)
        rewards = ep.streams["reward"].data.astype(np.float32)
        cols["next.reward"] = np.add.reduceat(rewards, steps).astype(np.float32)
        done = np.zeros(nf, bool)
        done[-1] = True
        cols["next.done"] = done
        for name in ("recovery", "out_of_band"):
            if name in ep.labels:
                cols[f"observation.{name}"] = ep.labels[name][steps].astype(bool)
        cols["timestamp"] = (np.arange(nf) / fps).astype(np.float32)
        cols["frame_index"] = np.arange(nf, dtype=np.int64)
        cols["episode_index"] = np.full(nf, e, np.int64)
        cols["index"] = np.arange(global_index, global_index + nf, dtype=np.int64)
        cols["task_index"] = np.zeros(nf, np.int64)
        if e == 0:
            for name, x in cols.items():
                shape = tuple(x.shape[1:]) or (1,)
                dtype = "bool" if x.dtype == np.bool_ else str(x.dtype)
                features[name] = {"dtype": dtype, "shape": list(shape), "names": None}
        for name, x in cols.items():
            data_rows.setdefault(name, []).append(x)
            all_cols.setdefault(name, []).append(x)
        row: dict[str, Any] = {
            "episode_index": e,
            "tasks": [task_text],
            "length": nf,
            "data/chunk_index": 0,
            "data/file_index": file_index,
            "dataset_from_index": global_index,
            "dataset_to_index": global_index + nf,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
            "source_file": path.relative_to(root).as_posix(),
            "seed": int(ep.attrs["seed"]),
            "success": bool(ep.outcome.get("success")),
            "embodiment": ep.attrs["embodiment"],
            "object": ep.attrs.get("object"),
        }
        if "rgb_wrist" in ep.streams:
            frames = ep.streams["rgb_wrist"].at(steps)
            if writer is None:
                vpath = out / "videos" / video_key / f"chunk-000/file-{file_index:03d}.mp4"
                writer, codec = _video_writer(vpath, fps, frames.shape[1:3])
                features[video_key] = {
                    "dtype": "video",
                    "shape": list(frames.shape[1:]),
                    "names": ["height", "width", "channels"],
                    "info": {
                        "video.height": int(frames.shape[1]),
                        "video.width": int(frames.shape[2]),
                        "video.codec": codec,
                        "video.pix_fmt": "yuv420p",
                        "video.is_depth_map": False,
                        "video.fps": fps,
                        "video.channels": int(frames.shape[3]),
                        "has_audio": False,
                    },
                }
            for f in frames:
                writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
            row[f"videos/{video_key}/chunk_index"] = 0
            row[f"videos/{video_key}/file_index"] = file_index
            row[f"videos/{video_key}/from_timestamp"] = video_t
            video_t += nf / fps
            row[f"videos/{video_key}/to_timestamp"] = video_t
            per_ep_stats.append({"frames_mean": frames.reshape(-1, 3).mean(0) / 255.0})
        episodes_rows.append(row)
        global_index += nf
    flush_data()
    if writer is not None:
        writer.release()

    # meta/episodes, meta/tasks
    ep_path = out / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in episodes_rows for k in r))
    pq.write_table(pa.table({k: [r.get(k) for r in episodes_rows] for k in keys}), ep_path)
    pq.write_table(
        pa.table({"task_index": [0], "task": [task_text]}), out / "meta" / "tasks.parquet"
    )

    # meta/stats.json: per feature over all frames (tactile: per channel over window and taxels)
    stats: dict[str, Any] = {}
    for name, chunks in all_cols.items():
        x = np.concatenate(chunks)
        if x.dtype == np.bool_:
            x = x.astype(np.float64)
        if name.startswith("observation.tactile"):
            stats[name] = _stats(x.reshape(-1, x.shape[-1]), 0)
            stats[name]["count"] = [int(x.shape[0])]
        else:
            stats[name] = _stats(x.reshape(len(x), -1) if x.ndim > 1 else x[:, None], 0)
    if video_key in features:
        mean = np.mean([s["frames_mean"] for s in per_ep_stats], axis=0)
        stats[video_key] = {"mean": [[[float(m)]] for m in mean], "count": [global_index]}

    info = {
        "codebase_version": "v3.0",
        "robot_type": first["embodiment"],
        "total_episodes": len(files),
        "total_frames": global_index,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(files)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": (
            "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
            if video_key in features
            else None
        ),
        "features": features,
        "vtbench": {
            "source": str(root),
            "env_id": first["env_id"],
            "control_hz": first["control_hz"],
            "tactile_hz": first["tactile_hz"],
            "tactile_window": tactile_window,
            "tactile_window_steps": "observation.tactile_* frame j holds control steps "
            f"{every}j-{tactile_window - 1} .. {every}j (60 Hz)",
            "action": "the 60 Hz action at control step 4j (vtbench.agents.runtime chunk entries)",
        },
    }
    episode_file.write_json_atomic(out / "meta" / "info.json", info)
    episode_file.write_json_atomic(out / "meta" / "stats.json", stats)
    return out
