"""Measures the VT-Adjust-v0 expert: success per evaluation object and setting, contact statistics.

    python -m vtbench.tasks.adjust.measure --episodes 20

Settings: O (training heights, the stand's ``height_offset`` drawn per episode) and G (each of
the unseen heights ``UNSEEN_HEIGHTS``). The paper runs no P protocol for adjustment. Seeds start at
1_000_000 + 1000 * object_index (the object's index in the task's object table) and are the same
across settings, so the O and G cells see the same placements.

Printed: the success table (rate and Wilson 95 % interval), failure reasons, the effective contact
ratio (fraction of control steps with ``info["contact"]``), the contact-area distribution by decile
over contact steps (``info["contact_area"]``, fraction of the pad), the peak per-pad normal force
per episode, and with ``--bench`` the env's steps/s beside VT-Probe-v0's (obs_mode "tactile").
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.task import UNSEEN_HEIGHTS
from vtbench.data.stats import decile_shares
from vtbench.eval.tables import wilson_interval

from .objects import EVAL_OBJECTS, OBJECTS

ENV_ID = "VT-Adjust-v0"


def seed_base(obj: str) -> int:
    return 1_000_000 + 1000 * list(OBJECTS).index(obj)


def run_episode(env, expert, seed: int) -> dict:
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    steps = contact = 0
    areas, peak = [], 0.0
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        if info["contact"]:
            contact += 1
            areas.append(info["contact_area"])
        peak = max(peak, *info["normal_force"])
        if terminated or truncated:
            break
    return {
        "success": bool(info["success"]),
        "fail": info["fail"] or ("timeout" if not info["success"] else ""),
        "steps": steps,
        "contact_steps": contact,
        "areas": areas,
        "peak_force": peak,
        "rotation": info["rotation_deg"],
        "max_deformation": info["max_deformation"],
    }


def measure(objects, settings, episodes, env_kwargs) -> dict:
    results = {}
    for obj in objects:
        for name, height in settings:
            env = gym.make(
                ENV_ID,
                object=obj,
                height_offset=height,
                obs_mode="tactile",
                privileged=True,
                **env_kwargs,
            )
            expert = env.unwrapped.task.expert()
            cell = [run_episode(env, expert, seed_base(obj) + i) for i in range(episodes)]
            env.close()
            results[(obj, name)] = cell
            k = sum(r["success"] for r in cell)
            print(f"  {obj:10s} {name:8s} {k}/{episodes}", flush=True)
    return results


def report(results, episodes) -> None:
    print("\n## Expert success (Wilson 95 % interval)\n")
    settings = sorted({s for _, s in results}, key=lambda s: (s != "O", s))
    objects = list(dict.fromkeys(o for o, _ in results))
    print("| object | " + " | ".join(settings) + " |")
    print("| --- | " + " | ".join("---" for _ in settings) + " |")
    for obj in objects:
        row = []
        for s in settings:
            cell = results[(obj, s)]
            k = sum(r["success"] for r in cell)
            lo, hi = wilson_interval(k, len(cell))
            row.append(f"{k / len(cell):.2f} ({k}/{len(cell)}, {lo:.2f}-{hi:.2f})")
        print(f"| {obj} | " + " | ".join(row) + " |")
    fails: dict[str, int] = {}
    for cell in results.values():
        for r in cell:
            if r["fail"]:
                fails[r["fail"]] = fails.get(r["fail"], 0) + 1
    print(f"\nfailures: {fails or 'none'}")

    every = [r for cell in results.values() for r in cell]
    steps = sum(r["steps"] for r in every)
    contact = sum(r["contact_steps"] for r in every)
    ratios = [r["contact_steps"] / r["steps"] for r in every]
    print(
        f"\n## Effective contact ratio: {contact / steps:.3f} "
        f"(per episode mean {np.mean(ratios):.3f}, std {np.std(ratios):.3f})"
    )
    print("\n## Contact area by decile (fraction of contact steps; area = share of the pad)\n")
    for obj in objects:
        cells = [r for (o, _), c in results.items() if o == obj for r in c]
        print(f"{obj:16s} {_deciles(np.concatenate([r['areas'] for r in cells]))}")
    areas = np.concatenate([r["areas"] for r in every])
    print(f"{'all':16s} {_deciles(areas)}")
    print(f"median contact area {np.median(areas):.3f}")
    print("\n## Peak per-pad normal force per episode (N)\n")
    for obj in objects:
        peaks = [r["peak_force"] for (o, _), c in results.items() if o == obj for r in c]
        defs = [r["max_deformation"] for (o, _), c in results.items() if o == obj for r in c]
        print(
            f"{obj:16s} mean {np.mean(peaks):.2f}  max {np.max(peaks):.2f}   "
            f"max gel deformation mean {np.mean(defs):.2f} max {np.max(defs):.2f}"
        )
    del episodes


def _deciles(areas: np.ndarray) -> str:
    hist = decile_shares(areas)
    return " ".join(f"{10 * i}-{10 * i + 10}%:{h:.2f}" for i, h in enumerate(hist))


def bench(rounds: int = 6, chunk: int = 100) -> None:
    """Steps/s of the expert-driven env beside VT-Probe-v0's, obs_mode "tactile", same process.

    The envs run in alternating chunks of ``chunk`` steps (so that a shared machine's load hits
    them alike); each env's figure is the median over its chunks of the chunk's steps/s.
    """
    specs = (("VT-Probe-v0", {}), (ENV_ID, {"object": "cuboid"}), (ENV_ID, {"object": "cylinder"}))
    runs = []
    for env_id, kw in specs:
        env = gym.make(env_id, obs_mode="tactile", privileged=True, **kw)
        runs.append(
            {
                "name": f"{env_id} {kw.get('object', '')}".strip(),
                "env": env,
                "expert": env.unwrapped.task.expert(),
                "obs": None,
                "seed": 0,
                "rates": [],
            }
        )
    for _ in range(rounds):
        for run in runs:
            env, expert = run["env"], run["expert"]
            spent = 0.0
            for _ in range(chunk):
                if run["obs"] is None:
                    run["obs"], _ = env.reset(seed=run["seed"])
                    expert.reset(episode_spec(env), run["seed"])
                    run["seed"] += 1
                action = expert.act(run["obs"])
                t0 = time.perf_counter()
                obs, _, terminated, truncated, _ = env.step(action)
                spent += time.perf_counter() - t0
                run["obs"] = None if (terminated or truncated) else obs
            run["rates"].append(chunk / spent)
    base = float(np.median(runs[0]["rates"]))
    print("\n## Throughput (env.step only, expert actions, obs_mode tactile)\n")
    for run in runs:
        rate = float(np.median(run["rates"]))
        print(f"{run['name']:26s} {rate:7.1f} steps/s  ({rate / base:.2f} x probe)")
        run["env"].close()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--objects", nargs="*", default=list(EVAL_OBJECTS))
    parser.add_argument("--settings", nargs="*", default=["O", "G"], choices=["O", "G"])
    parser.add_argument("--embodiment", default="xarm7")
    parser.add_argument("--sensor", default="xense")
    parser.add_argument("--bench", action="store_true", help="also time the env against VT-Probe")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    settings = []
    if "O" in args.settings:
        settings.append(("O", None))
    if "G" in args.settings:
        settings += [(f"G {h:.2f}", h) for h in UNSEEN_HEIGHTS]
    kwargs = {"embodiment": args.embodiment, "sensor": args.sensor}
    print(f"{ENV_ID}: {args.episodes} episodes per cell, {kwargs}", flush=True)
    results = measure(args.objects, settings, args.episodes, kwargs)
    report(results, args.episodes)
    if args.bench:
        bench()


if __name__ == "__main__":
    main()
