"""Measures the VT-Grasp-v0 expert: success per evaluation fruit (O protocol), contact statistics.

    python -m vtbench.tasks.grasp.measure --episodes 20

Seeds: 1_000_000 + 1000 * object_index + episode (clear of the evaluation seeds). Grasp has only the
O setting (each evaluation fruit at a random position); there is no G or P setting for this family.
Printed: success rate with its Wilson 95% interval and the failure reasons per fruit, the effective
contact ratio (fraction of control steps with ``info["contact"]``), the contact-area distribution by
decile of the pad (``info["contact_area"]`` over contact steps), and peak forces (the larger pad's
normal force per episode, and the peak grip force as a fraction of the fruit's crush force).
"""

from __future__ import annotations

import argparse
import collections
import os
import time

import gymnasium as gym
import numpy as np
from vtbench.tasks.grasp.task import EVAL_FRUITS, FRUITS

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.errors import unknown_name
from vtbench.data.stats import decile_shares
from vtbench.eval.tables import wilson_interval

SEED_BASE = 1_000_000


def run_episode(env, expert, seed: int) -> dict:
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    steps = contact = 0
    areas, peak_force, peak_grip = [], 0.0, 0.0
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        if info["contact"]:
            contact += 1
            areas.append(info["contact_area"])
        peak_force = max(peak_force, *info["normal_force"])
        peak_grip = max(peak_grip, info["grip_force"])
        if terminated or truncated:
            break
    return {
        "success": bool(info["success"]),
        "fail": info["fail"] or ("timeout" if truncated else ""),
        "steps": steps,
        "contact_steps": contact,
        "areas": areas,
        "peak_force": peak_force,
        "peak_grip_over_crush": peak_grip / info["crush_force"],
    }


def measure(episodes: int, objects, embodiment: str, sensor: str) -> dict:
    results = {}
    for name in objects:
        if name not in FRUITS:
            raise unknown_name("object", name, FRUITS)
        # evaluation fruits first, then the training-only ones, so seed blocks never collide
        order = [*EVAL_FRUITS, *(f for f in FRUITS if f not in EVAL_FRUITS)]
        idx = order.index(name)
        env = gym.make(
            "VT-Grasp-v0",
            object=name,
            obs_mode="tactile",
            privileged=True,
            embodiment=embodiment,
            sensor=sensor,
        )
        expert = env.unwrapped.task.expert()
        start = time.perf_counter()
        eps = [run_episode(env, expert, SEED_BASE + 1000 * idx + k) for k in range(episodes)]
        elapsed = time.perf_counter() - start
        env.close()
        results[name] = {"episodes": eps, "steps_per_s": sum(e["steps"] for e in eps) / elapsed}
    return results


def report(results: dict, embodiment: str, sensor: str) -> str:
    lines = [f"VT-Grasp-v0 expert, O protocol, embodiment={embodiment}, sensor={sensor}", ""]
    lines.append(
        "| fruit | success | 95% CI | failures | contact ratio | peak pad force N "
        "(mean / max) | peak grip / crush (max) |"
    )
    lines.append("| --- | --- | --- | --- | --- | --- | --- |")
    all_areas, total_steps, total_contact = [], 0, 0
    for name, res in results.items():
        eps = res["episodes"]
        n, s = len(eps), sum(e["success"] for e in eps)
        lo, hi = wilson_interval(s, n)
        fails = collections.Counter(e["fail"] for e in eps if not e["success"])
        fail_txt = ", ".join(f"{k} {v}" for k, v in sorted(fails.items())) or "-"
        steps = sum(e["steps"] for e in eps)
        contact = sum(e["contact_steps"] for e in eps)
        total_steps += steps
        total_contact += contact
        peaks = np.array([e["peak_force"] for e in eps])
        grip = max(e["peak_grip_over_crush"] for e in eps)
        for e in eps:
            all_areas.extend(e["areas"])
        lines.append(
            f"| {name} | {s}/{n} = {s / n:.2f} | [{lo:.2f}, {hi:.2f}] | {fail_txt} | "
            f"{contact / steps:.2f} | {peaks.mean():.2f} / {peaks.max():.2f} | {grip:.2f} |"
        )
    lines.append("")
    lines.append(f"effective contact ratio (all fruits): {total_contact / max(total_steps, 1):.2f}")
    lines.append("")
    lines.append("contact area (fraction of the pad) by decile, over contact steps:")
    lines.append("| fruit | " + " | ".join(f"{10 * i}-{10 * (i + 1)}%" for i in range(10)) + " |")
    lines.append("| --- " * 11 + "|")
    rows = [(n, [a for e in r["episodes"] for a in e["areas"]]) for n, r in results.items()]
    rows.append(("all", all_areas))
    for name, areas in rows:
        frac = decile_shares(areas)
        lines.append(f"| {name} | " + " | ".join(f"{f:.2f}" for f in frac) + " |")
    lines.append("")
    lines.append(
        "steps/s (env + expert): "
        + ", ".join(f"{name} {res['steps_per_s']:.0f}" for name, res in results.items())
    )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument(
        "--objects",
        nargs="*",
        default=list(EVAL_FRUITS),
        help=f"fruits to run (default the evaluation set); any of {list(FRUITS)}",
    )
    parser.add_argument("--embodiment", default="xarm7")
    parser.add_argument("--sensor", default="xense")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    results = measure(args.episodes, args.objects, args.embodiment, args.sensor)
    print(report(results, args.embodiment, args.sensor))


if __name__ == "__main__":
    main()
