"""Replay stored episodes from their simulator states: re-render with another sensor or camera.

``vtbench data replay DIR --sensor gelsight_mini --image-size 128 --out NEWDIR`` regenerates the
observation streams of every episode into a new dataset; ``vtbench data replay DIR --check``
replays with the original settings and verifies that the stored streams come back bitwise.

How one episode is replayed (anchored re-simulation through the env's own step loop):

1. Build the env with the episode's kwargs (plus the overrides) and ``reset(seed=episode seed)``.
   Everything seeded at reset is therefore derived exactly as in the original episode, by the env
   itself: the task's randomisation, the perturbation generator and the tactile sensor's noise
   generator (``VTEnv.reset`` draws them from ``np_random``). The perturbations that were applied
   are rescheduled at the control step where they originally triggered (``at_step``), in their
   original order, so they draw the same random numbers and act at the same time even when a
   different sensor would count contact steps differently.
2. Before every control step k the simulator is set to the stored state of step k - 1
   (``mj_setState(mjSTATE_INTEGRATION)``), then ``env.step(stored action k)`` runs the step: the
   controller, the physics substeps, the task's material update, the tactile sensor (stepped with
   the same dt sequence from the episode start, so its stick-slip memory and viscoelastic lag
   evolve as in the original) and the cameras.

Why not ``mj_setState(s_k)`` + ``mj_forward`` alone: MuJoCo computes the sensor footprint, contact
forces and body velocities that the tactile model reads during the *last physics substep*, i.e. at
the state 1/600 s before s_k, and the task's material models (ink, skin, cut depth) live outside
the MuJoCo state. Re-running the control step from the stored s_{k-1} reproduces all of it, and the
anchor removes any drift: with another sensor (a different pad geometry) each step still starts
from the recorded trajectory. With the original settings the anchor is a no-op, and every stream
and every state is reproduced bitwise (checked by ``--check``; rendering is deterministic here, so
images are compared bitwise too).

The new dataset keeps the original actions and the original states (the anchors its streams were
generated from, so it passes ``--check`` itself), records ``replayed_from`` (source file, sha256,
overrides) and is relabelled with bands estimated from its own tactile data.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.data import episode_file, recorder, store
from vtbench.data.collect import make_env

# Keys a perturbation's begin() resolves at runtime, and the trigger keys the replay replaces.
STATE_KEYS = ("direction", "body", "camera", "at_step", "after_contact_steps")
# Streams that are inputs of the replay (not regenerated) or labels.
NOT_REGENERATED = ("action",)


def _norm(value):
    return json.loads(json.dumps(value))


def replay_perturbations(requested: list[dict], applied: list[dict]) -> list[dict]:
    """The requested perturbations that triggered, rescheduled at their original trigger step."""
    used: set[int] = set()
    out = []
    for spec in requested:
        spec = _norm(spec)
        for j, a in enumerate(applied):
            if j in used or a.get("kind") != spec.get("kind"):
                continue
            a = _norm(a)
            if all(a.get(k) == v for k, v in spec.items() if k not in STATE_KEYS):
                used.add(j)
                out.append({**spec, "at_step": int(a["step"]), "after_contact_steps": None})
                break
    return out


def _anchor(base, state: np.ndarray, spec: int) -> None:
    import mujoco

    mujoco.mj_setState(base.model, base.data, state, spec)


@dataclass
class StreamCheck:
    equal: bool
    samples: int
    max_abs_diff: float
    note: str = ""


@dataclass
class ReplayReport:
    file: str
    streams: dict[str, StreamCheck] = field(default_factory=dict)
    states_equal: int = 0
    states: int = 0
    perturbations_equal: bool = True
    # A re-rendered dataset stores the anchor states its streams came from, not the states its own
    # physics reached, so only the streams of such a dataset are expected back bitwise.
    states_required: bool = True

    @property
    def passed(self) -> bool:
        states_ok = self.states_equal == self.states or not self.states_required
        return (
            all(s.equal for s in self.streams.values()) and states_ok and self.perturbations_equal
        )

    def summary(self) -> str:
        bad = [
            f"{k} (max |diff| {v.max_abs_diff:.3g}{', ' + v.note if v.note else ''})"
            for k, v in self.streams.items()
            if not v.equal
        ]
        head = "OK" if self.passed else "MISMATCH"
        states = (
            f"states {self.states_equal}/{self.states} bitwise"
            if self.states_required
            else "states are the source's anchors (re-rendered dataset)"
        )
        msg = f"{head} {self.file}: {len(self.streams)} streams bitwise-checked, {states}"
        if bad:
            msg += "; differing: " + ", ".join(bad)
        if not self.perturbations_equal:
            msg += "; perturbations differ"
        return msg


def _compare(a: np.ndarray, b: np.ndarray) -> StreamCheck:
    if a.shape != b.shape:
        return StreamCheck(False, len(a), float("inf"), f"shape {b.shape} vs stored {a.shape}")
    if a.dtype != b.dtype:
        return StreamCheck(False, len(a), float("inf"), f"dtype {b.dtype} vs stored {a.dtype}")
    equal = a.tobytes() == b.tobytes()
    diff = 0.0
    if not equal and a.size:
        diff = float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64))))
    return StreamCheck(equal, len(a), diff)


class Replayer:
    """Replays episodes; keeps up to two envs alive (keyed by their kwargs)."""

    def __init__(self, overrides: dict[str, Any] | None = None):
        self.overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
        self.envs: OrderedDict[str, Any] = OrderedDict()

    def env(self, env_id: str, kwargs: dict[str, Any]):
        key = json.dumps([env_id, kwargs], sort_keys=True)
        if key in self.envs:
            self.envs.move_to_end(key)
            return self.envs[key]
        while len(self.envs) >= 2:
            self.envs.popitem(last=False)[1].close()
        # No TimeLimit: the stored episode decides the length.
        env = make_env(env_id, kwargs)
        self.envs[key] = env
        return env

    def close(self):
        for env in self.envs.values():
            env.close()
        self.envs.clear()

    def replay(
        self, path: str | Path, check: bool = False
    ) -> tuple[episode_file.Episode, ReplayReport]:
        import mujoco

        path = Path(path)
        src = episode_file.load_episode(path, labels=False)
        attrs = src.attrs
        kwargs = {**attrs["env_kwargs"], **self.overrides}
        env = self.env(attrs["env_id"], kwargs)
        base = env.unwrapped
        spec = int(src.state_attrs.get("spec", int(mujoco.mjtState.mjSTATE_INTEGRATION)))
        size = mujoco.mj_stateSize(base.model, spec)
        if src.state is None or src.state.shape[1] != size:
            raise ValueError(
                f"{path}: stored states have width {None if src.state is None else src.state.shape[1]}"
                f", the replay env's state has {size}: the overrides {self.overrides} change the "
                f"model's degrees of freedom, so the stored states cannot drive it"
            )
        perts = replay_perturbations(
            attrs.get("perturbations_requested", []), attrs.get("perturbations_applied", [])
        )
        new_attrs = recorder.base_attrs(
            env,
            **{
                k: attrs[k]
                for k in (
                    "object",
                    "episode_index",
                    "attempt",
                    "seed",
                    "slot",
                    "max_episode_steps",
                    "perturbations_requested",
                    "expert",
                    "collection",
                )
                if k in attrs
            },
            env_kwargs=kwargs,
        )
        if self.overrides:
            new_attrs["replayed_from"] = {
                "file": str(path),
                "sha256": episode_file.sha256_file(path),
                "overrides": self.overrides,
                "source_outcome": attrs.get("outcome"),
                "source_sensor": attrs.get("sensor_spec", {}).get("name"),
            }
        rec = recorder.EpisodeRecorder(env, new_attrs)
        obs, info = base.reset(seed=int(attrs["seed"]), options={"perturbations": perts})
        states = src.state
        report = ReplayReport(path.name, states_required="replayed_from" not in attrs)
        current = np.empty(size, np.float64)

        def same_state(k: int) -> None:
            mujoco.mj_getState(base.model, base.data, current, spec)
            report.states += 1
            report.states_equal += int(current.tobytes() == states[k].tobytes())

        same_state(0)
        _anchor(base, states[0], spec)
        rec.reset(obs, info)
        actions = src.streams["action"].data
        labels = src.streams["expert_action"].data if "expert_action" in src.streams else None
        for k in range(1, src.n_steps + 1):
            _anchor(base, states[k - 1], spec)
            # VTEnv refuses to step after termination; a re-render (different sensor) may judge
            # the episode over earlier than the original did, but the recorded trajectory goes on.
            base._episode_ready = True  # see the core-change note in the report
            obs, reward, terminated, truncated, info = base.step(actions[k - 1])
            same_state(k)
            label = None if labels is None else labels[k - 1]
            rec.step(actions[k - 1], obs, reward, terminated, truncated, info, label)
        new = rec.finish({"expert": attrs.get("expert")})
        new.state = states.copy()  # the anchors the streams were generated from
        if check:
            for name, s in src.streams.items():
                if name in NOT_REGENERATED:
                    continue
                if name not in new.streams:
                    report.streams[name] = StreamCheck(
                        False, len(s), float("inf"), "not regenerated"
                    )
                    continue
                c = _compare(s.data, new.streams[name].data)
                steps_ok = np.array_equal(s.step, new.streams[name].step)
                if not steps_ok:
                    c = StreamCheck(False, c.samples, c.max_abs_diff, "sample steps differ")
                report.streams[name] = c

            def strip(applied):
                return [
                    {k: v for k, v in p.items() if k not in ("at_step", "after_contact_steps")}
                    for p in _norm(applied)
                ]

            report.perturbations_equal = strip(attrs.get("perturbations_applied", [])) == strip(
                new.attrs.get("perturbations_applied", [])
            )
        return new, report


# --------------------------------------------------------------------------------------------------
# Datasets


_REPLAYER: Replayer | None = None


def _init(overrides):
    global _REPLAYER
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    _REPLAYER = Replayer(overrides)


def _job(args):
    src_root, rel, out_root, check = args
    assert _REPLAYER is not None
    new, report = _REPLAYER.replay(Path(src_root) / rel, check=check)
    entry = None
    if out_root is not None:
        out = episode_file.write_episode(Path(out_root) / rel, new)
        entry = store.index_entry(out_root, out, new.attrs)
    return rel, report, entry


def replay_dataset(
    src: str | Path,
    out: str | Path | None = None,
    sensor: str | None = None,
    image_size: int | None = None,
    obs_mode: str | None = None,
    check: bool = False,
    workers: int = 1,
    failures: bool = False,
    limit: int | None = None,
    progress: bool = True,
) -> list[ReplayReport]:
    """Replays every episode of ``src``; writes a new dataset to ``out`` (if given)."""
    src = Path(src)
    overrides = {"sensor": sensor, "image_size": image_size, "obs_mode": obs_mode}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if out is None and not check:
        raise ValueError("give --out NEWDIR (a re-rendered dataset) and/or --check")
    files = [p.relative_to(src).as_posix() for p in store.episode_files(src, failures=failures)]
    if limit is not None:
        files = files[:limit]
    todo = files
    if out is not None:
        out = Path(out)
        if out.resolve() == src.resolve():
            raise ValueError("--out must be a new directory, not the source dataset")
        out.mkdir(parents=True, exist_ok=True)
        done = {e["file"] for e in store.rebuild_index(out)} if not check else set()
        todo = [f for f in files if f not in done]
    jobs = [(str(src), rel, None if out is None else str(out), check) for rel in todo]
    reports: list[ReplayReport] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="ep", desc="replay", dynamic_ncols=True, file=sys.stderr)
    try:
        for rel, report, entry in _run(jobs, overrides, workers):
            reports.append(report)
            report.file = rel
            if entry is not None:
                store.append_index(out, entry)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    if out is not None:
        store.rebuild_index(out)
        meta = store.load_dataset_meta(src)
        meta.pop("tactile_bands", None)
        store.update_dataset_meta(
            out,
            **{k: v for k, v in meta.items() if k not in ("format", "schema_version")},
            replayed_from={"dataset": str(src), "overrides": overrides},
        )
        from vtbench.data.labels import label_dataset

        label_dataset(out)
    return reports


def _run(jobs, overrides, workers):
    if not jobs:
        return
    if workers <= 1:
        _init(overrides)
        try:
            for job in jobs:
                yield _job(job)
        finally:
            _REPLAYER.close()
        return
    try:
        ctx = mp.get_context("forkserver")
    except ValueError:
        ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(jobs)), initializer=_init, initargs=(overrides,)) as pool:
        yield from pool.imap_unordered(_job, jobs, chunksize=1)
