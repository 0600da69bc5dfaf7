"""``vtbench bench``: throughput and memory of every registered env, against bare MuJoCo and
against the reference env.

Everything is measured in one run, in one process pinned to one thread, so the ratios compare
like with like on a noisy machine:

1. control steps/s of every env in every observation mode under two workloads:

   * ``random``: small random motions that keep the gripper command (a held tool stays held);
     the reference probe's pads stay empty under it, the held-tool families' pads are loaded;
   * ``expert``: each env's scripted expert doing its task (recorded once, replayed), so every
     env, the probe included, has its pads loaded the way its task loads them. This is the
     workload a policy produces, and the one the families are compared on.

   The envs step in interleaved rounds (see :func:`interleaved_steps_per_s`), so the ratio to the
   reference env (``--reference``, default the probe) and to the same compiled model's bare
   ``mj_step`` (same substeps, no sensors: the physical limit) come from the same minutes;
2. reset time, and resident memory of one env and its growth over N short episodes (must be 0);
3. the elastomer model's cost per pad update for each sensor spec (microseconds);
4. render cost per frame at 96 x 96 and 224 x 224;
5. evaluation throughput of the expert on the ``quick`` protocol with 1 and 2 workers, when the
   evaluation package is installed (``--eval``);
6. every trained agent's costs per family (:func:`agent_costs`): parameters, checkpoint size,
   training time on one core (recorded in the checkpoint), plan latency, control-step cost and
   memory.

Prints the tables and writes JSON with the machine, versions and commit. ``--short`` is the CI
smoke test: a few hundred steps, no assertions on timings (timings belong here, never in unit
tests).
"""

from __future__ import annotations

import argparse
import copy
import gc
import json
import os
import resource
import time
from pathlib import Path

import numpy as np

from vtbench.workers import single_thread

OBS_MODES = ("state", "tactile", "rgb_tactile", "all")


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench", help="measure env throughput against bare MuJoCo, render and memory"
    )
    p.add_argument("--short", action="store_true", help="smoke-test sizes (CI)")
    p.add_argument("--envs", default="", help="comma-separated env ids (default: all registered)")
    p.add_argument(
        "--steps",
        type=int,
        default=600,
        help="control steps of each env's workload, replayed in every round",
    )
    p.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="interleaved repeats of every workload (each block's time is its median over them)",
    )
    p.add_argument(
        "--reference",
        default="VT-Probe-v0",
        help="env the others' throughput is compared with (the core's simplest scene)",
    )
    p.add_argument("--episodes", type=int, default=200, help="episodes for the memory check")
    p.add_argument("--eval", action="store_true", help="also time the expert on the quick protocol")
    p.add_argument(
        "--agents",
        default=None,
        help="comma-separated learned agents to cost (default: every agent with checkpoints)",
    )
    p.add_argument("--agents-only", action="store_true", help="only the learned agents' costs")
    p.add_argument("--out", type=Path, default=Path("bench.json"))
    p.set_defaults(func=run_bench)


def _pin_threads() -> None:
    single_thread()
    try:
        import torch  # agents timed later import it: pin it now

        torch.set_num_threads(1)
    except ImportError:
        pass


def bare_steps_per_s(model, substeps: int, steps: int) -> float:
    """Control steps/s of plain mj_step (sensors off) on a copy of the env's compiled model."""
    import mujoco

    model = copy.deepcopy(model)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    t = time.perf_counter()
    for _ in range(steps * substeps):
        mujoco.mj_step(model, data)
    return steps / (time.perf_counter() - t)


class RandomMotions:
    """Small random motions that keep the gripper command, so a held tool stays held."""

    name = "random"

    def __init__(self, env_id: str, steps: int, seed: int = 0):
        self.motions = np.random.default_rng(seed).uniform(-0.1, 0.1, (steps, 6))

    def start(self, env, index: int) -> None:
        env.reset(seed=index)

    def action(self, env, t: int) -> np.ndarray:
        a = env.unwrapped.hold_action()
        a[:6] = self.motions[t % len(self.motions)]
        return a


class ExpertReplay:
    """The env's own scripted expert doing its task, recorded once and replayed.

    The expert runs first (tactile observations and privileged state, which it plans with) and its
    actions are stored per seeded episode; the timed env replays them from the same seeds. Physics
    and sensor noise do not depend on the observation mode, so every mode steps through the same
    trajectory, with the pads loaded as the task loads them, and the expert's own thinking is not
    timed.
    """

    name = "expert"

    def __init__(self, env_id: str, steps: int, seed: int = 0):
        import gymnasium as gym

        from vtbench.agents.protocol import episode_spec

        env = gym.make(env_id, obs_mode="tactile", privileged=True)
        expert = env.unwrapped.task.expert()
        self.episodes: list[tuple[int, list[np.ndarray]]] = []
        recorded = 0
        while recorded < steps:
            ep_seed = seed + len(self.episodes)
            obs, _ = env.reset(seed=ep_seed)
            expert.reset(episode_spec(env), ep_seed)
            actions = []
            done = False
            while not done:
                a = np.asarray(expert.act(obs), np.float32)
                obs, _, terminated, truncated, _ = env.step(a)
                actions.append(a)
                done = terminated or truncated
            self.episodes.append((ep_seed, actions))
            recorded += len(actions)
        env.close()
        self._actions: list[np.ndarray] = []

    def start(self, env, index: int) -> None:
        ep_seed, self._actions = self.episodes[index % len(self.episodes)]
        env.reset(seed=ep_seed)

    def action(self, env, t: int) -> np.ndarray:
        return self._actions[min(t, len(self._actions) - 1)]


WORKLOADS = {w.name: w for w in (RandomMotions, ExpertReplay)}


class _TimedEnv:
    """One env stepping through its workload; resets are not timed."""

    def __init__(self, env_id: str, obs_mode: str, workload):
        import gymnasium as gym

        self.env = gym.make(env_id, obs_mode=obs_mode, image_size=96)
        self.workload = workload
        self.restart()

    def restart(self) -> None:
        """Back to the workload's first step (its first episode, same seed)."""
        self.episode, self.t = 0, 0
        self.workload.start(self.env, self.episode)

    def advance(self, steps: int) -> float:
        """Seconds spent in ``env.step`` over the workload's next ``steps`` steps."""
        elapsed = 0.0
        for _ in range(steps):
            a = self.workload.action(self.env, self.t)
            start = time.perf_counter()
            *_, terminated, truncated, _ = self.env.step(a)
            elapsed += time.perf_counter() - start
            self.t += 1
            if terminated or truncated:
                self.episode += 1
                self.t = 0
                self.workload.start(self.env, self.episode)
        return elapsed


def interleaved_steps_per_s(
    workloads: dict, obs_mode: str, rounds: int, steps: int, block: int = 100
) -> dict[str, float]:
    """Control steps/s of every env over its workload's first ``steps`` steps.

    The workload is split into blocks of ``block`` steps, and the envs take turns block by block,
    so a drift in the machine's speed (other jobs, frequency) hits all envs alike. The whole
    workload is replayed ``rounds`` times from its start (same seeds, same actions, hence the same
    work in every round). Each block's time is its median over the rounds, which drops a block
    that a burst of machine noise slowed down, and an env's rate is ``steps`` over the sum of its
    block medians: every step of the workload counts, the cheap ones (free motion) and the dear
    ones (loaded pads) alike, so the rates do not depend on which slice of it a round happened
    to time.
    """
    timed = {env_id: _TimedEnv(env_id, obs_mode, w) for env_id, w in workloads.items()}
    sizes = [min(block, steps - start) for start in range(0, steps, block)]
    samples = {env_id: np.zeros((rounds, len(sizes))) for env_id in timed}
    for r in range(rounds):
        for t in timed.values():
            t.restart()
        for k, size in enumerate(sizes):
            for env_id, t in timed.items():
                samples[env_id][r, k] = t.advance(size)
    for t in timed.values():
        t.env.close()
    return {env_id: steps / float(np.median(v, axis=0).sum()) for env_id, v in samples.items()}


def reset_ms(env_id: str, repeats: int) -> float:
    import gymnasium as gym

    env = gym.make(env_id, obs_mode="tactile")
    env.reset(seed=0)
    t = time.perf_counter()
    for seed in range(repeats):
        env.reset(seed=seed)
    env.close()
    return (time.perf_counter() - t) / repeats * 1e3


def tactile_update_us(repeats: int) -> dict[str, float]:
    """Elastomer update cost per pad for each sensor spec: both pads of a gripper in one bank (as
    the env runs them), each under a pressed-sphere footprint that slides."""
    from vtbench.sensors.elastomer import GelBank
    from vtbench.sensors.specs import SENSORS
    from vtbench.sensors.tactile import gel_params

    out = {}
    for name, spec in SENSORS.items():
        bank = GelBank(gel_params(spec), 2)
        rng = np.random.default_rng(0)
        bank.reset(rng)
        r, c = np.mgrid[: spec.rows, : spec.cols]
        d2 = ((r - spec.rows / 2) ** 2 + (c - spec.cols / 2) ** 2) * spec.pitch_m**2
        depth = np.stack([np.clip(0.0004 - d2 / (2 * 0.006), 0, None)] * 2)
        vel = np.zeros((2, spec.rows, spec.cols, 2))
        vel[..., 0] = 0.01
        normal, force = np.full(2, 2.0), np.array([[0.3, 0.0], [0.3, 0.0]])
        for _ in range(10):
            bank.update(depth, normal, force, vel, 1 / 60, rng)
        t = time.perf_counter()
        for _ in range(repeats):
            bank.update(depth, normal, force, vel, 1 / 60, rng)
        out[name] = (time.perf_counter() - t) / repeats / 2 * 1e6
    return out


def render_ms(env_id: str, repeats: int) -> dict[str, float]:
    import gymnasium as gym
    import mujoco

    env = gym.make(env_id, obs_mode="state")
    env.reset(seed=0)
    model, data = env.unwrapped.model, env.unwrapped.data
    out = {}
    for size in (96, 224):
        renderer = mujoco.Renderer(model, height=size, width=size)
        renderer.update_scene(data, camera="third_cam")
        renderer.render()
        t = time.perf_counter()
        for _ in range(repeats):
            renderer.update_scene(data, camera="third_cam")
            renderer.render()
        out[f"{size}x{size}"] = (time.perf_counter() - t) / repeats * 1e3
        renderer.close()
    env.close()
    return out


def rss_mb() -> float:
    """Current resident set size in MiB (from /proc where available)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory_growth(env_id: str, episodes: int) -> dict[str, float]:
    """RSS after creating one env, and growth over ``episodes`` short rendered episodes after a
    warm-up of five."""
    import gymnasium as gym

    gc.collect()
    before_env = rss_mb()
    env = gym.make(env_id, obs_mode="rgb_tactile", image_size=96)

    def episode(seed: int) -> None:
        env.reset(seed=seed)
        for _ in range(5):
            *_, terminated, truncated, _ = env.step(env.unwrapped.hold_action())
            if terminated or truncated:
                break

    for ep in range(5):  # warm-up: allocator pools and library caches fill on the first episodes
        episode(ep)
    warm = rss_mb()
    for ep in range(episodes):
        episode(ep)
    gc.collect()
    after = rss_mb()
    env.close()
    return {"env_mb": warm - before_env, "rss_mb": warm, "growth_mb": after - warm}


def eval_throughput(short: bool) -> dict[str, float] | None:
    try:
        from vtbench.eval.runner import episodes_per_minute
    except ImportError:
        return None
    return {
        f"{w}_workers": episodes_per_minute("expert", "quick", workers=w, short=short)
        for w in (1, 2)
    }


def trained_agents() -> list[str]:
    """Installed agents that ship checkpoints (a ``checkpoint_dir`` holding ``*.pt`` files)."""
    from vtbench.agents.registry import available_agents, get_agent_factory

    names = []
    for name in available_agents():
        try:
            folder = getattr(get_agent_factory(name), "checkpoint_dir", None)
        except ImportError:
            continue
        if folder is not None and any(Path(folder).glob("*.pt")):
            names.append(name)
    return names


def agent_costs(name: str, plans: int) -> dict[str, dict]:
    """Per family of a trained agent: size, training time, plan latency, control-step cost.

    The plan latency is the median time of ``plan`` on a real observation window (one 15 Hz
    chunk); the control-step cost is the mean time of ``act`` over whole plan periods (the plan
    amortised over its 4 control steps plus the interpolation), env stepping excluded; the fast
    step is the median time of ``act`` at the steps between plans, i.e. what an agent does at
    the control rate (a decoder step, a force loop, a reflex; the interpolation alone for an
    open-loop chunk); memory is the resident set of the process running the env and the agent
    (torch included).
    """
    import gymnasium as gym

    from vtbench.agents.protocol import episode_spec
    from vtbench.agents.registry import make_agent
    from vtbench.core.registry import get_task
    from vtbench.learning.agent import total_train_seconds

    agent = make_agent(name)
    rows = {}
    for family, model in sorted(agent.models.items()):
        env = gym.make(get_task(family).env_id(), **agent.env_kwargs)
        obs, _ = env.reset(seed=0)
        agent.reset(episode_spec(env), 0)
        act_times, plan_times, fast_times = [], [], []
        for i in range(4 * plans):
            planned = agent.plans
            t0 = time.perf_counter()
            action = agent.act(obs)
            act_times.append(time.perf_counter() - t0)
            if agent.plans == planned:
                fast_times.append(act_times[-1])
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:  # a failed episode: start the next one
                obs, _ = env.reset(seed=i + 1)
                agent.reset(episode_spec(env), i + 1)
        window = agent.history.window()
        for _ in range(plans):
            t0 = time.perf_counter()
            agent.plan(window)
            plan_times.append(time.perf_counter() - t0)
        env.close()
        ckpt = model.checkpoint
        rows[family] = {
            "parameters": sum(p.numel() for p in model.policy.parameters()),
            "checkpoint_mb": ckpt.path.stat().st_size / 1e6,
            "train_minutes": (total_train_seconds(ckpt.extra) or 0.0) / 60.0,
            "train_steps": ckpt.extra.get("step"),
            "plan_ms": 1e3 * float(np.median(plan_times)),
            "control_step_ms": 1e3 * float(np.mean(act_times)),
            "fast_step_ms": 1e3 * float(np.median(fast_times)) if fast_times else float("nan"),
            "process_rss_mb": rss_mb(),
        }
    return rows


def provenance() -> dict:
    from vtbench.eval.provenance import cpu_info, git_commit, library_versions, uncommitted_changes

    cpu, flags = cpu_info()
    return {
        **library_versions(),
        "commit": git_commit(),
        "uncommitted_changes": uncommitted_changes(),
        "cpu": cpu,
        "avx2": "avx2" in flags.split(),
        "avx512f": "avx512f" in flags.split(),
        "threads": 1,
    }


def run_bench(args) -> int:
    _pin_threads()
    import gymnasium as gym

    import vtbench

    envs = [e for e in args.envs.split(",") if e] or vtbench.env_ids()
    steps = 120 if args.short else args.steps
    episodes = 10 if args.short else args.episodes
    rounds = 2 if args.short else args.rounds
    result = {"provenance": provenance(), "envs": {}, "short": bool(args.short)}
    result["method"] = {"rounds": rounds, "workload_steps": steps, "reference": args.reference}

    if args.agents_only:
        envs = []
    for env_id in envs:
        env = gym.make(env_id, obs_mode="state")
        env.reset(seed=0)
        u = env.unwrapped
        row = {"bare_steps_per_s": bare_steps_per_s(u.model, u.physics.substeps, steps)}
        env.close()
        row["reset_ms"] = reset_ms(env_id, 5 if args.short else 20)
        row["memory"] = memory_growth(env_id, episodes)
        print(
            f"{env_id:<18} bare {row['bare_steps_per_s']:.0f} steps/s, reset "
            f"{row['reset_ms']:.1f} ms, env {row['memory']['env_mb']:.1f} MiB, growth over "
            f"{episodes} episodes {row['memory']['growth_mb']:+.1f} MiB"
        )
        result["envs"][env_id] = row

    reference = args.reference if args.reference in envs else None
    result["steps_per_s"] = {}
    for name, workload_cls in WORKLOADS.items() if envs else ():
        workloads = {env_id: workload_cls(env_id, steps) for env_id in envs}
        table = result["steps_per_s"][name] = {}
        print(f"\nworkload {name}: control steps/s (x {reference or 'reference'}, x bare)")
        print(f"{'env':<18}" + "".join(f" {m:>22}" for m in OBS_MODES))
        for mode in OBS_MODES:
            table[mode] = interleaved_steps_per_s(workloads, mode, rounds, steps)
        for env_id in envs:
            cells = ""
            for mode in OBS_MODES:
                rate = table[mode][env_id]
                bare = result["envs"][env_id]["bare_steps_per_s"]
                ref = f"{rate / table[mode][reference]:.2f}" if reference else "-"
                cells += f" {rate:>8.0f} (x{ref}, x{rate / bare:.2f})"
            print(f"{env_id:<18}{cells}")

    if envs:
        result["tactile_update_us"] = tactile_update_us(50 if args.short else 500)
        for name, us in result["tactile_update_us"].items():
            print(f"tactile update {name:<14} {us:8.1f} us per pad")
        result["render_ms"] = render_ms(envs[0], 10 if args.short else 100)
        for size, ms in result["render_ms"].items():
            print(f"render {size:<8} {ms:8.2f} ms per frame")
    agents = [a for a in args.agents.split(",") if a] if args.agents else trained_agents()
    result["agents"] = {}
    for name in agents:
        rows = result["agents"][name] = agent_costs(name, 3 if args.short else 20)
        for family, r in rows.items():
            print(
                f"agent {name:<12} {family:<9} {r['parameters'] / 1e6:.2f}M params, "
                f"{r['checkpoint_mb']:.1f} MB, trained {r['train_minutes']:.0f} min, plan "
                f"{r['plan_ms']:.1f} ms, control step {r['control_step_ms']:.1f} ms (fast step "
                f"{r['fast_step_ms']:.2f} ms), process "
                f"{r['process_rss_mb']:.0f} MiB"
            )
    if args.eval:
        result["eval_episodes_per_min"] = eval_throughput(args.short)
        print(f"expert quick protocol episodes/min: {result['eval_episodes_per_min']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0
