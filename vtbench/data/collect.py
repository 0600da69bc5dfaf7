"""Expert demonstration collection: ``vtbench collect --task wipe --objects train --episodes 150``.

Work is a list of *slots* ``(object, embodiment, episode index)``: ``--episodes N`` per object of the
chosen set (``train`` = the task's ``train_objects``, ``eval``, ``all`` or a comma list). With
``--embodiment both`` the slots of an object alternate xarm7 (even index) and tacumi (odd index), the
paper's dual-embodiment collection. A slot is filled by its first *successful* attempt: attempt ``a``
of a slot runs seed ``collection_seed(slot, a)``, so a failed attempt is replaced by the next seed of
the same slot, deterministically (independent of workers and of interruptions). ``--keep-failures``
also stores the failed attempts under ``failures/`` (they never fill a slot).

Files: ``episodes/<object>/<embodiment>/<index>.h5`` (one per slot, written atomically, see
``vtbench.data.episode_file``), ``failures/<object>/<embodiment>/<index>_a<attempt>.h5``,
``index.jsonl``, ``dataset.json`` (collection settings, tactile bands). Resuming = running the
same command again: the index is rebuilt from the files, finished slots are skipped, and a slot
interrupted mid-episode is re-run from its first attempt (its temporary file is removed), so nothing is duplicated or lost.
A slot that failed all its ``max_attempts`` seeds is recorded in ``dataset.json``
(``exhausted_slots``) and skipped by later runs with the same or fewer attempts: its seeds are
fixed, so it would fail again.

Seeds: ``seed_base + sha256("vtbench-collect/v1/<env>/<object>/<embodiment>/<index>/<attempt>") mod
10**8``, i.e. in [0, 10**8) by default. Every seed is checked before any work starts against the
evaluation seeds (``vtbench.eval.protocols.is_evaluation_seed`` and the explicit seed lists of every
registered protocol); an overlap raises :class:`SeedOverlapError`.

Recovery data for the reflexive controller (``--recovery-fraction F``): exactly ``floor(F * n)`` of
the first n slots of each (object, embodiment) sequence are perturbed, alternating the P protocol's
``VerticalDisplacement`` (2 cm over 0.1 s, up and down alternating) and a horizontal ``Push`` (a
force of about 1.5 times the perturbed body's weight, clipped to [0.5, 10] N, in a direction drawn
from the seed, for 0.2 s), each triggered after 20-60 control steps in contact (drawn from the seed).
``vtbench.data.labels`` then labels ``out_of_band`` and ``recovery`` steps (run at the end of
collection).

Workers: ``--workers N`` > 1 runs N worker processes of the shared pool (:mod:`vtbench.workers`:
``forkserver`` start, one slot in flight per worker); each worker keeps its env(s) alive across
slots (at most two, one per embodiment) and writes its episode files itself; the parent only appends
to the index and drives the progress bar. A worker that dies (segfault, OOM kill, ``os._exit``) has
its slot retried once on a fresh worker; if that one dies too the slot is recorded as an error with
the end of the worker's stderr (``CollectSummary.errors``, ``dataset.json`` ``last_collect``) and
the collection goes on; running the command again retries it.

DART collection (``--dart-noise S``; Laskey et al., CoRL 2017, "DART: Noise Injection for Robust
Imitation Learning"): the env executes the expert's action with zero-mean Gaussian noise of std S
added to its translation (normalised action units, clipped to [-1, 1]; drawn from the episode
seed), so the recorded states wander off the expert's path, and the expert's own action at each
of those states is recorded beside the executed one as the ``expert_action`` stream: the label a
policy learns the correction from (``TrainConfig.action_key``). ``action`` stays the executed
action, which replay feeds back bitwise. ``--dart-gripper-noise S`` adds noise of std S to the
executed gripper command too (the same stream): a grip held a little too firm or too loose
shows the states a grip-force task goes wrong in (an object that stops turning in the hand, a
fruit that slides) with the expert's correction as their label.

Interruption: SIGINT and SIGTERM (turned into ``KeyboardInterrupt`` while :func:`collect` runs in the
main thread) stop the workers, remove the temporary file of the episode being written, keep every
finished episode file and exit with a message; run the same command again to finish.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import math
import os
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from vtbench import atomic
from vtbench.data import episode_file, recorder, store
from vtbench.eval.protocols import (
    P_DISTANCE_M,
    P_DURATION_S,
    PROTOCOLS,
    build_work_list,
    is_evaluation_seed,
    object_kwarg,
)
from vtbench.workers import interrupt_on_signals

EMBODIMENTS = ("xarm7", "tacumi")
COLLECT_SEED_SPAN = 10**8
SEED_SCHEME = "vtbench-collect/v1"
PERTURB_KINDS = ("vertical_displacement", "push")
LOCK_NAME = ".collect.lock"


class SeedOverlapError(ValueError):
    """A collection seed is also an evaluation seed."""


# --------------------------------------------------------------------------------------------------
# Seeds


@functools.lru_cache(maxsize=1)
def protocol_seeds() -> frozenset[int]:
    """The explicit seeds of every registered evaluation protocol."""
    seeds: set[int] = set()
    for name, proto in PROTOCOLS.items():
        try:
            work = build_work_list(name, tasks=proto.tasks)
        except Exception:  # a protocol that cannot expand here still has its range checked
            continue
        seeds.update(int(item.seed) for item in work.items)
    return frozenset(seeds)


def check_collection_seeds(seeds) -> None:
    """Raises :class:`SeedOverlapError` if any seed is an evaluation seed."""
    reserved = protocol_seeds()
    bad = sorted({int(s) for s in seeds if is_evaluation_seed(s) or int(s) in reserved})
    if bad:
        shown = ", ".join(map(str, bad[:5])) + (" ..." if len(bad) > 5 else "")
        raise SeedOverlapError(
            f"{len(bad)} collection seed(s) overlap the evaluation seeds ({shown}); collection "
            f"seeds must stay outside the evaluation range: lower --seed-base (default 0 keeps "
            f"every collection seed in [0, {COLLECT_SEED_SPAN}))"
        )


def collection_seed(
    env_id: str, obj: str, embodiment: str, index: int, attempt: int, seed_base: int = 0
) -> int:
    key = f"{SEED_SCHEME}/{env_id}/{obj}/{embodiment}/{int(index)}/{int(attempt)}"
    h = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "big") % COLLECT_SEED_SPAN
    return int(seed_base) + h


# --------------------------------------------------------------------------------------------------
# Configuration and slots


@dataclass(frozen=True)
class CollectConfig:
    task: str
    out: str
    objects: tuple[str, ...] | str = "train"
    episodes: int = 150
    workers: int = 1
    embodiment: str = "xarm7"
    recovery_fraction: float = 0.0
    keep_failures: bool = False
    max_attempts: int = 20
    sensor: str = "xense"
    image_size: int = 96
    obs_mode: str = "rgb_tactile"
    max_episode_steps: int | None = None
    seed_base: int = 0
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    start_method: str = "forkserver"
    progress: bool = True
    label: bool = True
    dart_noise: float = 0.0  # std of the noise added to the executed translation (DART)
    dart_gripper_noise: float = 0.0  # ... and to the executed gripper command
    limit: int | None = None  # at most this many slots now (a partial run, finish by resuming)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["objects"] = list(self.objects) if not isinstance(self.objects, str) else self.objects
        return d


@dataclass(frozen=True)
class Slot:
    task: str
    env_id: str
    object: str
    embodiment: str
    index: int
    perturb: str | None = None  # perturbation kind of this slot, None: a normal episode
    perturb_count: int = 0  # how many perturbed slots precede it in its sequence

    @property
    def key(self) -> str:
        return f"{self.object}/{self.embodiment}/{self.index:05d}"

    @property
    def relpath(self) -> str:
        return f"{store.EPISODES_DIR}/{self.object}/{self.embodiment}/{self.index:05d}{episode_file.EPISODE_SUFFIX}"

    def failure_relpath(self, attempt: int) -> str:
        return (
            f"{store.FAILURES_DIR}/{self.object}/{self.embodiment}/"
            f"{self.index:05d}_a{attempt:03d}{episode_file.EPISODE_SUFFIX}"
        )

    def seed(self, attempt: int, seed_base: int = 0) -> int:
        return collection_seed(
            self.env_id, self.object, self.embodiment, self.index, attempt, seed_base
        )


def resolve_objects(task_cls, objects) -> tuple[str, ...]:
    from vtbench.core.errors import unknown_name

    if isinstance(objects, str):
        if objects == "train":
            return tuple(task_cls.train_objects)
        if objects == "eval":
            return tuple(task_cls.eval_objects)
        if objects == "all":
            seen = dict.fromkeys(
                [*task_cls.train_objects, *task_cls.eval_objects, *task_cls.objects]
            )
            return tuple(seen)
        objects = [o for o in objects.replace(" ", "").split(",") if o]
    valid = dict.fromkeys([*task_cls.objects, *task_cls.train_objects, *task_cls.eval_objects])
    for o in objects:
        if o not in valid:
            raise unknown_name("object", o, list(valid))
    if not objects:
        raise ValueError("no objects selected")
    return tuple(objects)


def _perturbed(sub: int, fraction: Fraction) -> bool:
    """Exactly floor(F * n) of the first n indices are perturbed, spread evenly."""
    return math.floor((sub + 1) * fraction) > math.floor(sub * fraction)


def plan_slots(
    task_cls, objects, episodes: int, embodiment: str = "xarm7", recovery_fraction: float = 0.0
) -> list[Slot]:
    if embodiment not in (*EMBODIMENTS, "both"):
        from vtbench.core.errors import unknown_name

        raise unknown_name("embodiment", embodiment, [*EMBODIMENTS, "both"])
    if not 0.0 <= recovery_fraction <= 1.0:
        raise ValueError(f"recovery fraction must lie in [0, 1], got {recovery_fraction}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    frac = Fraction(recovery_fraction).limit_denominator(1000)
    slots = []
    for obj in objects:
        for i in range(episodes):
            if embodiment == "both":
                emb, sub = EMBODIMENTS[i % 2], i // 2
            else:
                emb, sub = embodiment, i
            kind, count = None, 0
            if frac > 0 and _perturbed(sub, frac):
                count = math.floor(sub * frac)
                kind = PERTURB_KINDS[count % len(PERTURB_KINDS)]
            slots.append(Slot(task_cls.name, task_cls.env_id(), obj, emb, i, kind, count))
    return slots


def perturbation_specs(slot: Slot, seed: int, body_mass_kg: float) -> list[dict[str, Any]]:
    """The perturbation of a perturbed slot's attempt (a pure function of slot, seed and mass)."""
    if slot.perturb is None:
        return []
    rng = np.random.default_rng([seed, 0x5EED])
    after = int(rng.integers(20, 61))
    if slot.perturb == "vertical_displacement":
        direction = "up" if (slot.perturb_count // len(PERTURB_KINDS)) % 2 == 0 else "down"
        return [
            {
                "kind": "vertical_displacement",
                "distance_m": P_DISTANCE_M,  # the P protocol's displacement
                "direction": direction,
                "after_contact_steps": after,
                "duration_s": P_DURATION_S,
            }
        ]
    theta = float(rng.uniform(0.0, 2.0 * math.pi))
    magnitude = float(np.clip(1.5 * body_mass_kg * 9.81, 0.5, 10.0))
    force = [round(magnitude * math.cos(theta), 6), round(magnitude * math.sin(theta), 6), 0.0]
    return [{"kind": "push", "force": force, "after_contact_steps": after, "duration_s": 0.2}]


# --------------------------------------------------------------------------------------------------
# Running episodes (in a worker or in-process)


def make_env(env_id: str, kwargs: dict[str, Any], max_episode_steps: int | None = None):
    import gymnasium as gym

    import vtbench  # noqa: F401  (registers the envs)

    extra = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    return gym.make(env_id, **kwargs, **extra)


def env_kwargs_for(cfg: CollectConfig, task_cls, obj: str, embodiment: str) -> dict[str, Any]:
    kw: dict[str, Any] = {
        "embodiment": embodiment,
        "sensor": cfg.sensor,
        "obs_mode": cfg.obs_mode,
        "image_size": cfg.image_size,
        "privileged": True,  # the scripted experts plan with the privileged object state
        **cfg.env_kwargs,
    }
    okw = object_kwarg(task_cls)
    if okw is not None:
        kw[okw] = obj
    return kw


def perturbation_body_mass(env) -> float:
    base = env.unwrapped
    name = base.task.perturbation_body
    if not name:
        return 0.0
    try:
        return float(base.model.body_subtreemass[base.model.body(name).id])
    except KeyError:
        return 0.0


DART_SEED = 0xDA27  # the noise stream of a DART episode: default_rng([seed, DART_SEED])


def run_expert_episode(
    env,
    seed: int,
    perturbations: list[dict],
    attrs: dict[str, Any],
    dart_noise: float = 0.0,
    dart_gripper_noise: float = 0.0,
):
    """Runs the task's scripted expert for one episode and returns the recorded Episode; with
    ``dart_noise`` (``dart_gripper_noise``) the executed translation (gripper command) is
    perturbed and the expert's action recorded as ``expert_action`` (module docstring)."""
    from vtbench.agents.protocol import episode_spec

    rec = recorder.EpisodeRecorder(env, attrs)
    obs, info = env.reset(seed=int(seed), options={"perturbations": perturbations})
    expert = env.unwrapped.task.expert()
    expert.reset(episode_spec(env), int(seed))
    rec.reset(obs, info)
    dart = dart_noise > 0 or dart_gripper_noise > 0
    rng = np.random.default_rng([int(seed), DART_SEED]) if dart else None
    while True:
        label = np.asarray(expert.act(obs), dtype=np.float32)
        action = label
        if rng is not None:
            noisy = label.astype(np.float64)
            if dart_noise > 0:
                noisy[:3] += rng.normal(0.0, dart_noise, 3)
            if dart_gripper_noise > 0:
                noisy[6] += rng.normal(0.0, dart_gripper_noise)
            action = np.clip(noisy, -1.0, 1.0).astype(np.float32)
        # The exact float32 array given to the env is what is stored: replay feeds it back bitwise.
        obs, reward, terminated, truncated, info = env.step(action)
        rec.step(action, obs, reward, terminated, truncated, info, None if rng is None else label)
        if terminated or truncated:
            break
    expert_info = {
        "class": f"{type(expert).__module__}.{type(expert).__qualname__}",
        "seed": int(seed),
        **({"dart_noise": float(dart_noise)} if dart_noise > 0 else {}),
        **({"dart_gripper_noise": float(dart_gripper_noise)} if dart_gripper_noise > 0 else {}),
    }
    return rec.finish({"expert": expert_info})


class _Worker:
    """Per-process state: the config and an LRU of at most two envs (one per embodiment)."""

    def __init__(self, cfg: CollectConfig):
        from vtbench.core.registry import get_task

        self.cfg = cfg
        self.root = Path(cfg.out)
        self.task_cls = get_task(cfg.task)
        self.envs: OrderedDict[tuple, Any] = OrderedDict()
        self.kwargs: dict[tuple, dict[str, Any]] = {}

    def env(self, obj: str, embodiment: str):
        key = (obj, embodiment)
        if key in self.envs:
            self.envs.move_to_end(key)
            return self.envs[key]
        while len(self.envs) >= 2:
            _, old = self.envs.popitem(last=False)
            old.close()
        kwargs = env_kwargs_for(self.cfg, self.task_cls, obj, embodiment)
        env = make_env(self.task_cls.env_id(), kwargs, self.cfg.max_episode_steps)
        self.envs[key] = env
        self.kwargs[key] = kwargs
        return env

    def run(self, slot: Slot) -> dict[str, Any]:
        cfg = self.cfg
        env = self.env(slot.object, slot.embodiment)
        mass = perturbation_body_mass(env)
        written: list[dict[str, Any]] = []
        t0 = time.perf_counter()
        steps = 0
        for attempt in range(cfg.max_attempts):
            seed = slot.seed(attempt, cfg.seed_base)
            check_collection_seeds([seed])  # also checked up front; cheap, and guards workers
            perts = perturbation_specs(slot, seed, mass)
            attrs = {
                "object": slot.object,
                "episode_index": slot.index,
                "attempt": attempt,
                "seed": seed,
                "slot": slot.key,
                "env_kwargs": self.kwargs[(slot.object, slot.embodiment)],
                "max_episode_steps": int(env.spec.max_episode_steps or 0),
                "perturbations_requested": perts,
                "collection": {
                    "seed_scheme": SEED_SCHEME,
                    "seed_base": cfg.seed_base,
                    "recovery_kind": slot.perturb,
                },
            }
            attrs = recorder.base_attrs(env, **attrs)
            episode = run_expert_episode(
                env, seed, perts, attrs, cfg.dart_noise, cfg.dart_gripper_noise
            )
            steps += episode.n_steps
            if episode.outcome["success"]:
                path = episode_file.write_episode(self.root / slot.relpath, episode)
                written.append(store.index_entry(self.root, path, episode.attrs))
                return {
                    "slot": slot.key,
                    "ok": True,
                    "attempts": attempt + 1,
                    "files": written,
                    "steps": steps,
                    "seconds": time.perf_counter() - t0,
                }
            if cfg.keep_failures:
                path = episode_file.write_episode(
                    self.root / slot.failure_relpath(attempt), episode
                )
                written.append(store.index_entry(self.root, path, episode.attrs))
        return {
            "slot": slot.key,
            "ok": False,
            "attempts": cfg.max_attempts,
            "files": written,
            "steps": steps,
            "seconds": time.perf_counter() - t0,
        }

    def close(self):
        for env in self.envs.values():
            env.close()
        self.envs.clear()


# --------------------------------------------------------------------------------------------------
# The collection driver


@dataclass
class CollectSummary:
    out: str
    slots: int
    already_done: int
    new: int
    gave_up: list[str]
    attempts: int
    failures_kept: int
    seconds: float
    steps: int
    errors: dict[str, str] = field(default_factory=dict)  # slot -> why its worker died (twice)
    exhausted: list[str] = field(default_factory=list)  # given up by an earlier run, skipped

    @property
    def episodes_per_minute(self) -> float:
        return 60.0 * self.new / self.seconds if self.seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "episodes_per_minute": self.episodes_per_minute}


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` still runs. A killed process stays in the process table as a zombie
    until its parent reaps it (a collection worker killed with its forkserver waits for init);
    on Linux that counts as dead. Without ``/proc`` only ``os.kill`` is asked, which cannot tell
    a zombie from a running process."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


def temp_file_pid(path: Path) -> int:
    """The pid in a temporary episode file's name (``<name>.tmp-<pid>-<token>``); 0 if none."""
    try:
        return int(path.name.split(atomic.TMP_MARK, 1)[1].split("-", 1)[0])
    except (IndexError, ValueError):
        return 0


def _acquire_lock(root: Path) -> Path:
    lock = root / LOCK_NAME
    if lock.exists():
        try:
            pid = int(lock.read_text().strip() or 0)
        except (OSError, ValueError):
            pid = 0
        if pid and pid != os.getpid() and _pid_alive(pid):
            raise RuntimeError(
                f"another collection (pid {pid}) is writing {root}; wait for it or stop it "
                f"first (if no collection runs, remove {lock})"
            )
    lock.write_text(str(os.getpid()))
    return lock


def remove_stale_temp_files(root: Path) -> list[Path]:
    """Removes temporary files of processes that no longer run (an interrupted episode write)."""
    removed = []
    for p in store.temp_files(root):
        pid = temp_file_pid(p)
        if pid and _pid_alive(pid) and pid != os.getpid():
            continue
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


def done_slots(entries: list[dict[str, Any]]) -> set[str]:
    """Slot keys with a finished, successful episode file."""
    out = set()
    for e in entries:
        if e.get("kind") == "episode" and e.get("success"):
            f = e["file"]
            parts = f.split("/")
            if len(parts) == 4 and parts[0] == store.EPISODES_DIR:
                out.add(f"{parts[1]}/{parts[2]}/{parts[3][: -len(episode_file.EPISODE_SUFFIX)]}")
    return out


# Settings that decide what an episode is: a resumed collection must not change them.
FIXED_SETTINGS = (
    "task",
    "sensor",
    "image_size",
    "obs_mode",
    "max_episode_steps",
    "seed_base",
    "recovery_fraction",
    "env_kwargs",
    "dart_noise",
    "dart_gripper_noise",
)


def check_compatible(previous: dict[str, Any] | None, cfg: CollectConfig) -> None:
    """Raises if ``cfg`` would add episodes of other settings to an existing dataset."""
    if not previous:
        return
    now = cfg.to_dict()
    changed = {
        k: (previous.get(k), now[k])
        for k in FIXED_SETTINGS
        if k in previous and previous.get(k) != now[k]
    }
    if changed:
        what = ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in changed.items())
        raise ValueError(
            f"{cfg.out} was collected with other settings ({what}); resume with the original "
            f"settings or collect into another --out"
        )


def collect(cfg: CollectConfig) -> CollectSummary:
    """Collects (or resumes collecting) expert demonstrations into ``cfg.out``."""
    from vtbench.core.registry import get_task

    task_cls = get_task(cfg.task)
    if cfg.workers < 1:
        raise ValueError(f"workers must be >= 1, got {cfg.workers}")
    if cfg.max_attempts < 1:
        raise ValueError(f"max_attempts must be >= 1, got {cfg.max_attempts}")
    for name in ("dart_noise", "dart_gripper_noise"):
        if not getattr(cfg, name) >= 0:
            raise ValueError(f"{name} is a standard deviation (>= 0), got {getattr(cfg, name)}")
    objects = resolve_objects(task_cls, cfg.objects)
    cfg = dataclasses.replace(cfg, objects=objects)
    slots = plan_slots(task_cls, objects, cfg.episodes, cfg.embodiment, cfg.recovery_fraction)
    # Check every seed any slot may use before any work starts: an overlap raises here.
    check_collection_seeds(s.seed(a, cfg.seed_base) for s in slots for a in range(cfg.max_attempts))
    root = Path(cfg.out)
    root.mkdir(parents=True, exist_ok=True)
    lock = _acquire_lock(root)
    try:
        with interrupt_on_signals():
            check_compatible(store.load_dataset_meta(root).get("collection"), cfg)
            remove_stale_temp_files(root)
            entries = store.rebuild_index(root)
            done = done_slots(entries)
            # A slot that used up its seeds fails the same way again (its seeds are fixed): skip
            # it unless more attempts are allowed now.
            exhausted = dict(store.load_dataset_meta(root).get("exhausted_slots") or {})
            skipped = [
                s.key
                for s in slots
                if s.key not in done and exhausted.get(s.key, 0) >= cfg.max_attempts
            ]
            pending = [s for s in slots if s.key not in done and s.key not in skipped]
            if cfg.limit is not None:
                pending = pending[: max(0, cfg.limit)]
            store.update_dataset_meta(
                root,
                task=task_cls.name,
                env_id=task_cls.env_id(),
                collection={**cfg.to_dict(), "objects": list(objects), "seed_scheme": SEED_SCHEME},
            )
            summary = CollectSummary(
                str(root),
                len(slots),
                len(slots) - len([s for s in slots if s.key not in done]),
                0,
                [],
                0,
                0,
                0.0,
                0,
                exhausted=skipped,
            )
            t0 = time.perf_counter()
            bar = _progress(cfg, len(slots), summary.already_done)
            try:
                for result in _results(cfg, pending):
                    for entry in result["files"]:
                        store.append_index(root, entry)
                        if entry["kind"] == "failure":
                            summary.failures_kept += 1
                    summary.attempts += result["attempts"]
                    summary.steps += result["steps"]
                    if result.get("error"):
                        summary.errors[result["slot"]] = result["error"]
                    elif result["ok"]:
                        summary.new += 1
                    else:
                        summary.gave_up.append(result["slot"])
                        exhausted[result["slot"]] = cfg.max_attempts
                        store.update_dataset_meta(root, exhausted_slots=exhausted)
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(
                            new=summary.new, gave_up=len(summary.gave_up), refresh=False
                        )
            except KeyboardInterrupt:
                remove_stale_temp_files(root)  # the workers are stopped: their temp files go
                print(
                    f"collection interrupted: {summary.already_done + summary.new} of "
                    f"{len(slots)} episode(s) are on disk in {root}; run the same command again "
                    f"to finish",
                    file=sys.stderr,
                )
                raise
            finally:
                if bar is not None:
                    bar.close()
            if summary.errors:
                print(
                    f"warning: {len(summary.errors)} slot(s) recorded as errors (their worker died "
                    f"twice; run the same command again to retry them): "
                    + ", ".join(sorted(summary.errors)[:20]),
                    file=sys.stderr,
                )
            summary.seconds = time.perf_counter() - t0
            store.rebuild_index(root)
            if cfg.label and summary.new + summary.failures_kept > 0:
                from vtbench.data.labels import label_dataset

                label_dataset(root)
            store.update_dataset_meta(root, last_collect=summary.to_dict())
            return summary
    finally:
        lock.unlink(missing_ok=True)


def _progress(cfg: CollectConfig, total: int, initial: int):
    if not cfg.progress:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="ep",
        desc=f"collect {cfg.task}",
        dynamic_ncols=True,
        file=sys.stderr,
    )


def _results(cfg: CollectConfig, pending: list[Slot]):
    if not pending:
        return
    if cfg.workers == 1:
        worker = _Worker(cfg)
        try:
            for slot in pending:
                yield worker.run(slot)
        finally:
            worker.close()
        return
    yield from _process_results(cfg, pending)


def _error_result(slot: Slot, why: str) -> dict[str, Any]:
    return {
        "slot": slot.key,
        "ok": False,
        "error": why,
        "attempts": 0,
        "files": [],
        "steps": 0,
        "seconds": 0.0,
    }


def _process_results(cfg: CollectConfig, pending: list[Slot]):
    """The shared worker pool (:mod:`vtbench.workers`), each worker a :class:`_Worker`: a dead
    worker's slot is retried once on a fresh worker, then yielded as an error result
    (``"error"`` set). A slot that raises in a worker re-raises here (as a local run would)."""
    from vtbench.workers import ItemFailed, Lost, PoolConfig, run_pool

    pool_cfg = PoolConfig(
        workers=cfg.workers,
        start_method=cfg.start_method,
        preload=("vtbench", "vtbench.data.collect"),
        noun="slot",
    )
    jobs = [(slot,) for slot in pending]
    try:
        with contextlib.closing(
            run_pool(functools.partial(_Worker, cfg), jobs, pool_cfg, key=lambda j: j[0].key)
        ) as pool:
            for result in pool:
                if isinstance(result, Lost):
                    result = _error_result(result.item[0], result.reason)
                yield result
    except ItemFailed as exc:
        print(str(exc), file=sys.stderr)
        if exc.exception is None:
            raise RuntimeError(str(exc)) from None
        raise exc.exception from None
