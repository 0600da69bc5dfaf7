"""The evaluation runner: one work list, three interchangeable backends, resumable records.

Each episode is a pure function of (work item, agent name, agent checkpoint, agent options): the
env is reset with the item's seed and perturbations, the agent is reset with the same seed, and
nothing else (wall clock, worker, order) enters. So the outcome of an episode does not depend on
the backend, the number of workers or which worker ran it; ``tests/eval`` checks local ==
process(2) == ray.

Backends:

- ``local``: in this process, one env at a time.
- ``process``: N worker processes of the shared pool (:mod:`vtbench.workers`: forkserver start,
  one item in flight per worker, so a worker that dies is known with the episode it was running
  and the end of its stderr instead of hanging the run: :func:`evaluate` retries that episode
  once on a fresh worker and then records it as an error, ``"error": reason``, success false,
  fail ``"worker_error"``, counted in the tables' ``errors``); each worker builds its agent once
  and keeps its env alive across items of the same env config; renderers are created inside the
  worker, never pickled. A script that uses it needs the ``if __name__ == "__main__":`` guard
  (workers re-run the script); started from unguarded top-level code it raises at once.
- ``ray``: N Ray actors doing the same; ``ray.init()`` starts a local Ray by default, or connects to
  ``ray_address``. Ray is imported only when this backend is used.

Work is dispatched in env-config order, so consecutive items of a worker mostly reuse its env.
Records are appended to ``<out>/records.jsonl`` by this (the main) process as episodes finish, each
line flushed and fsynced; ``resume=True`` skips the item keys already recorded.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import json
import math
import os
import re
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vtbench.eval.protocols import WorkItem, WorkList
from vtbench.eval.records import OUTCOME_FIELDS, RecordWriter, read_records
from vtbench.workers import THREAD_VARS, single_thread

BACKENDS = ("local", "process", "ray")
RECORDS_FILE = "records.jsonl"
RESULTS_FILE = "results.json"
WORKER_ERROR = "worker_error"  # the fail reason of an episode whose worker died twice
FORMAT = 1


class EvaluationError(RuntimeError):
    """An evaluation cannot go on (an episode raised, incompatible records, missing backend)."""


# -- one episode -----------------------------------------------------------------------------------
def merge_env_kwargs(agent_kwargs: dict[str, Any], item_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env kwargs of one episode: the agent's needs plus the item's; a conflict is an error."""
    clash = {k for k in agent_kwargs if k in item_kwargs and agent_kwargs[k] != item_kwargs[k]}
    if clash:
        raise EvaluationError(
            f"the agent needs env kwargs { ({k: agent_kwargs[k] for k in sorted(clash)}) } but the "
            f"work item sets { ({k: item_kwargs[k] for k in sorted(clash)}) }"
        )
    return {**agent_kwargs, **item_kwargs}


def env_config_key(env_id: str, kwargs: dict[str, Any]) -> str:
    return json.dumps([env_id, kwargs], sort_keys=True, default=str)


def _mean(values: list[float]) -> float | None:
    return float(sum(values) / len(values)) if values else None


def run_episode(env, agent, item: WorkItem, observer=None) -> dict[str, Any]:
    """Runs one episode of ``item`` with ``agent`` on ``env`` and returns its record.

    ``observer``: an object whose ``capture(force=False)`` is called after the reset (with
    ``force=True``) and after every step, e.g. :class:`vtbench.eval.video.EpisodeVideo` or
    :class:`vtbench.eval.trace.EpisodeTrace`.

    Besides the outcome it records the contact statistics every family shares (the effective
    contact ratio, the peak pad normal force, the counts of contact steps per decile of the pad's
    contact area) and, under ``stats``, the task's own (:meth:`vtbench.core.task.Task.episode_stats`,
    read when the episode ends).
    """
    from vtbench.agents.protocol import episode_spec
    from vtbench.data.stats import decile_counts

    t0 = time.perf_counter()
    options = None
    if item.perturbations:
        options = {"perturbations": [dict(p) for p in item.perturbations]}
    obs, info = env.reset(seed=item.seed, options=options)
    spec = episode_spec(env)
    if item.transfer:
        spec = dataclasses.replace(spec, extra={**spec.extra, "transfer": tuple(item.transfer)})
    agent.reset(spec, item.seed)
    missing = sorted(set(getattr(agent, "features", ())) - set(obs))
    if missing:
        raise EvaluationError(
            f"the agent consumes observation keys {missing} that {item.env_id} with "
            f"obs_mode={env.unwrapped.obs_mode!r} does not provide (it has {sorted(obs)}); "
            f"declare the env kwargs it needs in its env_kwargs attribute"
        )
    if observer is not None:
        observer.capture(force=True)
    tangential, deformation, areas = [], [], []
    peak_force = 0.0
    total = 0.0
    steps = 0
    p_step = broke_at = recovered_at = None
    terminated = truncated = False
    while not (terminated or truncated):
        action = agent.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total += float(reward)
        contact = bool(info["contact"])
        peak_force = max(peak_force, *info["normal_force"])
        if contact:
            tangential.append(float(info["tangential_deformation"]))
            deformation.append(float(info["deformation"]))
            areas.append(float(info["contact_area"]))
        if p_step is None and info.get("perturbations"):
            p_step = int(info["perturbations"][0]["step"])
        if p_step is not None:
            if broke_at is None and not contact:
                broke_at = int(info["step"])
            elif broke_at is not None and recovered_at is None and contact:
                recovered_at = int(info["step"])
        if observer is not None:
            observer.capture()
    applied = [{k: v for k, v in p.items() if k != "body"} for p in info.get("perturbations", [])]
    return {
        "type": "episode",
        **item.to_dict(),
        "success": bool(info["success"]),
        "fail": info["fail"] or None,
        "progress": float(info["progress"]),
        "steps": steps,
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "return": total,
        "contact_steps": len(tangential),
        "tangential_deformation_mean": _mean(tangential),
        "tangential_deformation_max": max(tangential) if tangential else None,
        "deformation_mean": _mean(deformation),
        "deformation_max": float(info["max_deformation"]),
        "contact_ratio": len(tangential) / steps if steps else None,
        "peak_pad_force_n": float(peak_force),
        "contact_area_deciles": decile_counts(areas).tolist(),
        "stats": dict(env.unwrapped.task.episode_stats()),
        "perturbations_applied": applied,
        "perturbation_step": p_step,
        "contact_broken": None if p_step is None else broke_at is not None,
        "recovery_steps": None if recovered_at is None else recovered_at - p_step,
        "wall_time_s": time.perf_counter() - t0,
        "video": None,
    }


class EpisodeWorker:
    """Builds the agent once and keeps up to ``max_envs`` envs alive, by env config.

    ``max_envs=0`` builds a fresh env for every episode: slower, but immune to a task whose reset
    does not restore everything a previous episode changed.
    """

    def __init__(
        self,
        agent: str,
        checkpoint: str | None = None,
        agent_options: dict[str, Any] | None = None,
        max_envs: int = 2,
        agent_obj=None,
    ):
        single_thread()
        import vtbench  # noqa: F401  (registers the envs in this process)
        from vtbench.agents.protocol import agent_env_kwargs
        from vtbench.agents.registry import make_agent

        self.agent = agent_obj or make_agent(agent, checkpoint, **(agent_options or {}))
        self.agent_kwargs = agent_env_kwargs(self.agent)
        self.max_envs = max_envs
        self._envs: collections.OrderedDict[str, Any] = collections.OrderedDict()

    def _env(self, item: WorkItem, video: bool):
        import gymnasium as gym

        from vtbench.agents.protocol import attach_env

        kwargs = merge_env_kwargs(self.agent_kwargs, item.env_kwargs)
        key = env_config_key(item.env_id, kwargs)
        env = self._envs.pop(key, None)
        if env is None:
            while self._envs and len(self._envs) >= self.max_envs:
                _, old = self._envs.popitem(last=False)
                old.close()
            env = gym.make(item.env_id, **kwargs)
        if self.max_envs > 0:
            self._envs[key] = env
        attach_env(self.agent, env)
        return env

    def run(self, item: WorkItem | dict, want_video: bool = False) -> tuple[dict, bytes | None]:
        if isinstance(item, dict):
            item = WorkItem.from_dict(item)
        env = self._env(item, want_video)
        video = None
        if want_video:
            from vtbench.eval.video import EpisodeVideo

            video = EpisodeVideo(env, caption=f"{item.env_id} {item.setting} {item.object}")
        try:
            record = run_episode(env, self.agent, item, video)
        finally:
            if self.max_envs <= 0:
                env.close()
        return record, (video.finish() if video is not None else None)

    def run_safe(self, item: dict, want_video: bool) -> tuple[str, Any, Any]:
        try:
            record, blob = self.run(item, want_video)
            return "ok", record, blob
        except Exception:
            return "error", item.get("key"), traceback.format_exc()

    def close(self) -> None:
        while self._envs:
            _, env = self._envs.popitem()
            env.close()


# -- backends --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AgentRef:
    """What a worker needs to build the agent: name, checkpoint and options."""

    name: str
    checkpoint: str | None = None
    options: dict[str, Any] = field(default_factory=dict)


def _dispatch_order(items: list[WorkItem]) -> list[WorkItem]:
    return sorted(items, key=lambda i: env_config_key(i.env_id, i.env_kwargs))


def _local(
    items, ref: AgentRef, videos: set[str], agent_obj=None, max_envs: int = 2, **_
) -> Iterator:
    worker = EpisodeWorker(ref.name, ref.checkpoint, ref.options, max_envs, agent_obj=agent_obj)
    try:
        for item in _dispatch_order(items):
            try:
                result = worker.run(item, item.key in videos)
            except (EvaluationError, KeyboardInterrupt):
                raise
            except Exception as exc:
                raise EvaluationError(
                    f"episode {item.key} failed:\n{traceback.format_exc()}"
                ) from exc
            yield result
    finally:
        worker.close()


def worker_error_record(item: dict[str, Any], reason: str, attempts: int) -> dict[str, Any]:
    """The record of an episode whose worker died on every try: a failure with ``error`` set."""
    rec: dict[str, Any] = {"type": "episode", **item}
    rec.update({k: None for k in OUTCOME_FIELDS})
    rec.update(
        {
            "success": False,
            "fail": WORKER_ERROR,
            "error": reason,
            "attempts": int(attempts),
            "perturbations_applied": [],
            "wall_time_s": None,
            "video": None,
        }
    )
    return rec


def _process(
    items,
    ref: AgentRef,
    videos: set[str],
    workers: int = 2,
    max_envs: int = 2,
    worker_errors: str = "raise",
    **_,
) -> Iterator:
    """The shared worker pool (:mod:`vtbench.workers`), each worker an :class:`EpisodeWorker`.

    A worker that dies names the episode it was running and the end of its stderr: with
    ``worker_errors="raise"`` that is an :class:`EvaluationError`; with ``"record"`` the episode
    is retried once on a fresh worker and, if that one dies too, yielded as an error record
    (:func:`worker_error_record`)."""
    from vtbench.workers import (
        ItemFailed,
        Lost,
        PoolConfig,
        UnguardedMainError,
        WorkerDied,
        run_pool,
    )

    cfg = PoolConfig(
        workers=workers,
        preload=("vtbench", "vtbench.eval.runner"),
        on_lost=worker_errors,
        noun="episode",
    )
    jobs = [(i.to_dict(), i.key in videos) for i in _dispatch_order(items)]
    setup = functools.partial(EpisodeWorker, ref.name, ref.checkpoint, ref.options, max_envs)
    try:
        with contextlib.closing(run_pool(setup, jobs, cfg, key=lambda job: job[0]["key"])) as pool:
            for result in pool:
                if isinstance(result, Lost):
                    item = result.item[0]
                    yield worker_error_record(item, result.reason, result.attempts), None
                else:
                    yield result
    except (WorkerDied, UnguardedMainError) as exc:
        raise EvaluationError(str(exc)) from None
    except ItemFailed as exc:
        raise EvaluationError(str(exc) + _registered_hint(ref.name, exc)) from None


def _registered_hint(name: str, exc) -> str:
    """What to do when a worker cannot build an agent that register_agent made here."""
    from vtbench.agents.registry import is_registered

    if not (exc.setup and is_registered(name)):
        return ""
    return (
        f"\nagent {name!r} was registered with register_agent in this process; a worker "
        f"process re-imports the main script, so call register_agent at its module level "
        f'(outside `if __name__ == "__main__":`) or install the agent as an entry point'
    )


def _ray(
    items,
    ref: AgentRef,
    videos: set[str],
    workers: int = 2,
    ray_address: str | None = None,
    max_envs: int = 2,
    worker_errors: str = "raise",
    **_,
) -> Iterator:
    try:
        import ray
    except ImportError as exc:
        raise EvaluationError(
            "the ray backend needs Ray, which is not installed: pip install 'ray' "
            "(or use --backend process)"
        ) from exc
    started = False
    if not ray.is_initialized():
        single_thread()
        env_vars = {v: os.environ[v] for v in (*THREAD_VARS, "MUJOCO_GL") if v in os.environ}
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if ray_address:
            # Workers of an existing cluster get our thread/GL settings through the runtime env;
            # a local Ray inherits them from this process's environment (cheaper to start).
            kwargs["address"] = ray_address
            kwargs["runtime_env"] = {"env_vars": env_vars}
        else:
            kwargs["num_cpus"] = max(1, int(workers))
        ray.init(**kwargs)
        started = True
    actors: list[Any] = []
    try:
        from ray.exceptions import RayActorError

        from vtbench.workers import Retries

        actor_cls = ray.remote(num_cpus=1)(EpisodeWorker)

        def new_actor():
            actor = actor_cls.remote(ref.name, ref.checkpoint, ref.options, max_envs)
            actors.append(actor)
            return actor

        for _ in range(max(1, int(workers))):
            new_actor()
        queue = collections.deque(_dispatch_order(items))
        inflight: dict[Any, tuple[Any, WorkItem]] = {}
        retries = Retries()

        def submit(actor):
            if queue:
                item = queue.popleft()
                ref_ = actor.run_safe.remote(item.to_dict(), item.key in videos)
                inflight[ref_] = (actor, item)

        for actor in list(actors):
            submit(actor)
        while inflight:
            ready, _ = ray.wait(list(inflight), num_returns=1)
            actor, item = inflight.pop(ready[0])
            try:
                status, a, b = ray.get(ready[0])
            except RayActorError as exc:
                why = f"Ray worker died while running episode {item.key}: {exc}"
                if worker_errors == "raise":
                    raise EvaluationError(why) from exc
                attempts = retries.lost(item.key, why)
                if attempts is None:
                    queue.appendleft(item)
                    submit(new_actor())
                    continue
                if queue:
                    submit(new_actor())
                yield worker_error_record(item.to_dict(), why, attempts), None
                continue
            if status == "error":
                raise EvaluationError(f"episode {a} failed in a Ray worker:\n{b}")
            submit(actor)
            yield a, b
    finally:
        for actor in actors:
            ray.kill(actor)
        if started:
            ray.shutdown()


_BACKEND_FUNCS: dict[str, Callable[..., Iterator]] = {
    "local": _local,
    "process": _process,
    "ray": _ray,
}


def run_items(
    items: Iterable[WorkItem],
    agent: str | AgentRef,
    backend: str = "local",
    workers: int = 1,
    ray_address: str | None = None,
    videos: Iterable[str] = (),
    agent_obj=None,
    reuse_envs: bool = True,
    worker_errors: str = "raise",
) -> Iterator[tuple[dict, bytes | None]]:
    """Runs work items on a backend; yields (record, video bytes or None) as episodes finish.

    ``reuse_envs=False`` builds a fresh env per episode (see :class:`EpisodeWorker`).
    ``worker_errors`` decides what a worker process / Ray actor that dies does to the run:
    ``"raise"`` (an :class:`EvaluationError` naming the episode) or ``"record"`` (the episode is
    retried once on a fresh worker, then yielded as an error record with ``error`` set, success
    false and fail ``"worker_error"``; :func:`evaluate` uses this). The local backend runs in
    this process, so there is no worker to lose.
    """
    from vtbench.core.errors import unknown_name

    if backend not in _BACKEND_FUNCS:
        raise unknown_name("backend", backend, BACKENDS)
    if worker_errors not in ("raise", "record"):
        raise ValueError(f"worker_errors={worker_errors!r} must be 'raise' or 'record'")
    ref = agent if isinstance(agent, AgentRef) else AgentRef(agent)
    items = list(items)
    if not items:
        return iter(())
    return _BACKEND_FUNCS[backend](
        items,
        ref,
        set(videos),
        workers=workers,
        ray_address=ray_address,
        agent_obj=agent_obj,
        max_envs=2 if reuse_envs else 0,
        worker_errors=worker_errors,
    )


# -- a whole evaluation ----------------------------------------------------------------------------
@dataclass
class EvalRun:
    worklist: WorkList
    header: dict[str, Any]
    records: list[dict[str, Any]]
    out_dir: Path | None
    files: dict[str, Path] = field(default_factory=dict)
    new_records: int = 0

    @property
    def complete(self) -> bool:
        done = {r["key"] for r in self.records}
        return all(i.key in done for i in self.worklist.items)


def make_header(worklist: WorkList, ref: AgentRef, agent_obj=None) -> dict[str, Any]:
    from vtbench.agents.protocol import agent_env_kwargs
    from vtbench.agents.registry import checkpoint_hash
    from vtbench.eval.provenance import provenance

    ckpt_hash = checkpoint_hash(ref.checkpoint)
    default = getattr(agent_obj, "default_checkpoint", None) if ref.checkpoint is None else None
    if default is not None:  # the agent's committed checkpoints
        ckpt_hash = checkpoint_hash(default)
    training = getattr(agent_obj, "training_provenance", None)
    return {
        "type": "header",
        "format": FORMAT,
        "agent": {
            "name": ref.name,
            "checkpoint": ref.checkpoint,
            "checkpoint_sha256": ckpt_hash,
            "options": dict(ref.options),
            "env_kwargs": agent_env_kwargs(agent_obj) if agent_obj is not None else None,
            "training": training() if callable(training) else None,
        },
        "protocol": worklist.protocol.to_dict(),
        "work_list": worklist.describe(),
        "provenance": provenance(ref.name, ref.checkpoint, ckpt_hash, worklist.protocol),
    }


def _compatible(old: dict, new: dict) -> list[str]:
    problems = []
    oa, na = old.get("agent", {}), new["agent"]
    for k in ("name", "checkpoint_sha256", "options"):
        if oa.get(k) != na.get(k):
            problems.append(f"agent {k}: recorded {oa.get(k)!r}, now {na.get(k)!r}")
    if old.get("protocol", {}).get("hash") != new["protocol"]["hash"]:
        problems.append(
            f"protocol {new['protocol']['name']!r} hash: recorded "
            f"{old.get('protocol', {}).get('hash')!r}, now {new['protocol']['hash']!r}"
        )
    if old.get("work_list", {}).get("overrides") != new["work_list"]["overrides"]:
        problems.append(
            f"env overrides: recorded {old.get('work_list', {}).get('overrides')!r}, "
            f"now {new['work_list']['overrides']!r}"
        )
    return problems


def _check_resumable(rpath: Path) -> None:
    """Raises (leaving the file untouched) if ``rpath`` is not a records file to append to: no
    valid header line, or undecodable lines before its end. Only a torn last line (a run killed
    mid-write) is repaired by resuming."""
    import warnings

    from vtbench.eval.records import RecordsWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecordsWarning)
        header, _ = read_records(rpath, repair=False)
    damaged = [
        str(w.message)
        for w in caught
        if issubclass(w.category, RecordsWarning) and "torn last line" not in str(w.message)
    ]
    why = None
    if header is None:
        why = "it has no valid header line, so it is not a vtbench records file or it is corrupted"
    elif damaged:
        why = "it has undecodable lines before its end (" + "; ".join(damaged[:3]) + ")"
    if why:
        raise EvaluationError(
            f"cannot resume {rpath}: {why}; it was left as it is: restore it, or choose another "
            f"--out, or start again with --overwrite"
        )


def video_keys(worklist: WorkList, per_cell: int) -> set[str]:
    """The first ``per_cell`` items of each (task, setting) cell, in work-list order."""
    counts: collections.Counter = collections.Counter()
    keys = set()
    for item in worklist.items:
        if counts[item.cell] < per_cell:
            counts[item.cell] += 1
            keys.add(item.key)
    return keys


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key).strip("_")


def evaluate(
    worklist: WorkList,
    agent: str = "expert",
    checkpoint: str | None = None,
    agent_options: dict[str, Any] | None = None,
    backend: str = "local",
    workers: int = 1,
    out_dir: str | Path | None = None,
    resume: bool = False,
    overwrite: bool = False,
    video: int = 0,
    ray_address: str | None = None,
    limit: int | None = None,
    progress: bool = False,
    on_record: Callable[[dict, list[dict]], None] | None = None,
    write_outputs: bool = True,
    reuse_envs: bool = True,
) -> EvalRun:
    """Runs (or resumes) an evaluation and writes its records and outputs under ``out_dir``.

    ``limit`` runs at most that many new episodes (a partial run; resume it later). ``on_record``
    is called with each new record and all records so far (the progress bar uses it; tests use it
    to simulate an interruption). Without ``out_dir`` nothing is written.
    """
    from vtbench.agents.registry import make_agent

    ref = AgentRef(agent, checkpoint, dict(agent_options or {}))
    agent_obj = make_agent(agent, checkpoint, **ref.options)  # fail fast on a bad name/checkpoint
    if backend == "process":
        from vtbench.workers import UnguardedMainError, check_main_guard

        try:  # before anything is written: each worker would re-run an unguarded script
            check_main_guard("an evaluation with the process backend")
        except UnguardedMainError as exc:
            raise EvaluationError(str(exc)) from None
    header = make_header(worklist, ref, agent_obj)
    header["runner"] = {"backend": backend, "workers": int(workers), "reuse_envs": reuse_envs}
    records: list[dict] = []
    out = Path(out_dir) if out_dir is not None else None
    writer = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        rpath = out / RECORDS_FILE
        if rpath.exists() and rpath.stat().st_size > 0:
            if resume:
                _check_resumable(rpath)
                old_header, records = read_records(rpath, repair=True)
                if old_header is not None:
                    problems = _compatible(old_header, header)
                    if problems:
                        raise EvaluationError(
                            f"cannot resume {rpath}: it was recorded with other settings:\n  "
                            + "\n  ".join(problems)
                            + "\nchoose another --out or drop --resume"
                        )
                    header["provenance_at_start"] = old_header.get("provenance")
            elif overwrite:
                rpath.unlink()
                shutil.rmtree(out / "videos", ignore_errors=True)
            else:
                raise EvaluationError(
                    f"{rpath} already holds records; pass --resume to continue that run or "
                    f"--overwrite to start again, or choose another --out"
                )
        writer = RecordWriter(rpath)
        if not records and (not rpath.exists() or rpath.stat().st_size == 0):
            writer.write(header)
    done = {r["key"] for r in records}
    valid = {i.key for i in worklist.items}
    records = [r for r in records if r["key"] in valid]
    todo = [i for i in worklist.items if i.key not in done]
    if limit is not None:
        todo = todo[: max(0, int(limit))]
    vids = video_keys(worklist, video) if video else set()
    if vids and out is None:
        raise EvaluationError("videos need an output directory (out_dir)")
    bar = None
    if progress:
        bar = _progress_bar(len(todo), f"{agent} {worklist.protocol.name}", records)
    new = 0
    local_agent = agent_obj if backend == "local" else None
    results = run_items(
        todo, ref, backend, workers, ray_address, vids, local_agent, reuse_envs, "record"
    )
    try:
        for record, blob in results:
            if blob:
                vdir = out / "videos"
                vdir.mkdir(exist_ok=True)
                vpath = vdir / f"{_slug(record['key'])}.mp4"
                vpath.write_bytes(blob)
                record["video"] = str(vpath.relative_to(out))
            if writer is not None:
                writer.write(record)
            records.append(record)
            new += 1
            if bar is not None:
                _advance(bar, records)
            if on_record is not None:
                on_record(record, records)
    finally:
        close = getattr(results, "close", None)
        if close is not None:
            close()  # stops the workers at once on an interruption or an error
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    order = {i.key: n for n, i in enumerate(worklist.items)}
    records.sort(key=lambda r: order.get(r["key"], math.inf))
    run = EvalRun(worklist, header, records, out, new_records=new)
    if out is not None and write_outputs:
        run.files = write_run_outputs(out, header, records, worklist)
    return run


def _progress_bar(total: int, desc: str, records: list[dict]):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="ep", dynamic_ncols=True, file=sys.stderr)
    if records:
        bar.set_postfix_str(_rate_text(records))
    return bar


def _rate_text(records: list[dict]) -> str:
    k = sum(bool(r["success"]) for r in records)
    return f"success {k / len(records):.2f} ({k}/{len(records)})"


def _advance(bar, records: list[dict]) -> None:
    bar.set_postfix_str(_rate_text(records), refresh=False)
    bar.update(1)


def results_document(header: dict, records: list[dict], worklist: WorkList) -> dict[str, Any]:
    """The results file content: provenance, protocol, records and the tables."""
    from vtbench.eval.tables import cell_table, table_records

    table = cell_table(records, worklist.columns, worklist.notes)
    done = {r["key"] for r in records}
    return {
        "kind": "vtbench-eval-results",
        "format": FORMAT,
        "agent": header["agent"],
        "protocol": header["protocol"],
        "work_list": header["work_list"],
        "provenance": header["provenance"],
        "complete": all(i.key in done for i in worklist.items),
        "episodes": len(records),
        "table": table_records(table),
        "records": records,
    }


def write_run_outputs(
    out: Path, header: dict, records: list[dict], worklist: WorkList
) -> dict[str, Path]:
    """Writes results.json, the success table (md/csv/json), metric tables and the figure."""
    from vtbench.eval import plots, tables
    from vtbench.eval.records import dumps

    doc = results_document(header, records, worklist)
    files = {"records": out / RECORDS_FILE, "results": out / RESULTS_FILE}
    (out / RESULTS_FILE).write_text(json.dumps(json.loads(dumps(doc)), indent=1, sort_keys=True))
    cells = tables.cell_table(records, worklist.columns, worklist.notes)
    stats = tables.stats_table(records, worklist.columns)
    files.update(
        tables.write_tables(out, cells, header["agent"]["name"], header["provenance"], stats)
    )
    files["figure"] = plots.success_figure(
        {header["agent"]["name"]: cells},
        out / "success.png",
        title=f"{header['agent']['name']} on protocol {worklist.protocol.name}",
        provenance=header["provenance"],
    )
    return files


def outcome(record: dict[str, Any]) -> dict[str, Any]:
    """The simulation outcome of a record (what must not depend on backend or machine)."""
    return {k: record.get(k) for k in ("key", "seed", *OUTCOME_FIELDS)}
