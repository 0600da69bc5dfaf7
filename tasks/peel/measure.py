"""Measures the scripted expert of VT-Peel-v0 over seeded episodes, per setting and object.

    python -m vtbench.tasks.peel.measure --episodes 20

Settings (the paper's protocols): O, every evaluation object at training heights (drawn per episode
from ``TRAIN_HEIGHT_RANGE``); G, every evaluation object at each unseen height (``UNSEEN_HEIGHTS``);
P, one representative object (``--p-object``, default cucumber) displaced 2 cm up (even episodes) or
down (odd episodes) over 0.1 s once the blade has touched the skin for a seeded 30-90 control steps.

Seeds: ``1_000_000 + 1000 * object_index + offset + episode`` with offset 0 (O), 200 / 400 (G, first /
second unseen height) and 600 (P); object_index is the object's position in the training list.

Printed: the success table (rate with a Wilson 95 % interval, mean progress, failure reasons), the
effective contact ratio (fraction of control steps with ``info["contact"]``, the task's interaction
contact: blade on skin; the blade-on-skin ratio of the task's own flag is printed beside it), the contact-area distribution by
decile over contact steps, and peak forces (pad normal force, blade force) and gel deformation.
``--speed`` also times ``env.step`` of this env and of VT-Probe-v0 (obs_mode "tactile", both driven
by their experts) in alternating blocks of one run.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import gymnasium as gym
import numpy as np
from vtbench.tasks.peel.task import PeelTask

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.task import UNSEEN_HEIGHTS
from vtbench.data.stats import decile_shares
from vtbench.eval.tables import wilson_interval
from vtbench.perturb import VerticalDisplacement

SEED_BASE = 1_000_000
OFFSETS = {"O": 0, "G0": 200, "G1": 400, "P": 600}
P_DISTANCE_M = 0.02
P_DURATION_S = 0.1


def make_env(obj: str, height_offset=None, embodiment="xarm7", sensor="xense"):
    return gym.make(
        PeelTask.env_id(),
        obs_mode="tactile",
        privileged=True,
        object=obj,
        height_offset=height_offset,
        embodiment=embodiment,
        sensor=sensor,
    )


def run_episode(env, expert, seed: int, perturb: str | None = None) -> dict:
    """One expert episode; ``perturb`` = "up" / "down" applies the P-protocol displacement."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    trigger = int(np.random.default_rng(seed).integers(30, 90))
    steps = contact = blade = 0
    areas: list[float] = []
    peak_pad = peak_blade = max_def = 0.0
    fired = None
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        if info["contact"]:
            contact += 1
            areas.append(info["contact_area"])
        blade += bool(info["blade_contact"])
        peak_pad = max(peak_pad, *info["normal_force"])
        peak_blade = max(peak_blade, info["blade_force"])
        max_def = max(max_def, info["deformation"])
        if perturb and fired is None and blade >= trigger:
            base.perturb(
                VerticalDisplacement(
                    distance_m=P_DISTANCE_M, direction=perturb, duration_s=P_DURATION_S
                )
            )
            fired = steps
        if terminated or truncated:
            break
    return {
        "seed": seed,
        "success": bool(info["success"]),
        "fail": info["fail"] or ("timeout" if not info["success"] else ""),
        "progress": float(info["progress"]),
        "steps": steps,
        "contact_ratio": contact / steps,
        "blade_ratio": blade / steps,
        "areas": areas,
        "peak_pad_force": peak_pad,
        "peak_blade_force": peak_blade,
        "max_deformation": max_def,
        "perturbed_at": fired,
        "direction": perturb,
    }


def run_cell(obj, episodes, offset, height=None, perturb=False, **env_kw) -> list[dict]:
    index = PeelTask.train_objects.index(obj)
    env = make_env(obj, height, **env_kw)
    expert = env.unwrapped.task.expert()
    out = []
    for ep in range(episodes):
        direction = ("up" if ep % 2 == 0 else "down") if perturb else None
        seed = SEED_BASE + 1000 * index + offset + ep
        out.append(run_episode(env, expert, seed, direction))
    env.close()
    return out


def summarise(records: list[dict]) -> dict:
    n = len(records)
    k = sum(r["success"] for r in records)
    lo, hi = wilson_interval(k, n)
    fails = Counter(r["fail"] for r in records if r["fail"])
    return {
        "n": n,
        "success": k / n,
        "ci": (lo, hi),
        "progress": float(np.mean([r["progress"] for r in records])),
        "fails": dict(fails),
    }


def speed(steps: int = 300, blocks: int = 6) -> dict[str, dict[str, float]]:
    """Steps/s of ``env.step`` for VT-Peel-v0 and VT-Probe-v0 in obs_mode "tactile".

    Both envs are driven by their experts, in alternating blocks of one process (so machine load
    hits both alike); the median over blocks is reported for all steps and for the steps with pad
    contact only (a held peeler keeps both pads in contact on every step, the probe only while it
    holds its indenter, and the gel model costs most of a step while a pad is touched).
    """
    envs = {
        "VT-Peel-v0": gym.make("VT-Peel-v0", obs_mode="tactile", privileged=True),
        "VT-Probe-v0": gym.make("VT-Probe-v0", obs_mode="tactile", privileged=True),
    }
    state = {}
    for name, env in envs.items():
        expert = env.unwrapped.task.expert()
        obs, _ = env.reset(seed=0)
        expert.reset(episode_spec(env), 0)
        state[name] = [env, expert, obs, 0]
    rates = {name: {"all": [], "contact": []} for name in envs}
    for _ in range(blocks):
        for name in envs:
            env, expert, obs, seed = state[name]
            spent = spent_contact = 0.0
            n_contact = 0
            for _ in range(steps):
                action = expert.act(obs)
                t0 = time.perf_counter()
                obs, _, terminated, truncated, info = env.step(action)
                dt = time.perf_counter() - t0
                spent += dt
                if info["pad_contact"]:
                    spent_contact += dt
                    n_contact += 1
                if terminated or truncated:
                    seed += 1
                    obs, _ = env.reset(seed=seed)
                    expert.reset(episode_spec(env), seed)
            state[name][2:] = [obs, seed]
            rates[name]["all"].append(steps / spent)
            if n_contact:
                rates[name]["contact"].append(n_contact / spent_contact)
    return {
        name: {k: float(np.median(v)) if v else float("nan") for k, v in r.items()}
        for name, r in rates.items()
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--settings", default="O,G,P", help="comma-separated subset of O,G,P")
    parser.add_argument("--objects", default=",".join(PeelTask.eval_objects))
    parser.add_argument("--p-object", default="cucumber")
    parser.add_argument("--embodiment", default="xarm7")
    parser.add_argument("--sensor", default="xense")
    parser.add_argument(
        "--speed", action="store_true", help="also time this env against VT-Probe-v0"
    )
    parser.add_argument("--json", default=None, help="write every episode record to this file")
    args = parser.parse_args(argv)
    settings = {s.strip().upper() for s in args.settings.split(",") if s.strip()}
    objects = [o.strip() for o in args.objects.split(",") if o.strip()]
    env_kw = {"embodiment": args.embodiment, "sensor": args.sensor}

    cells: list[tuple[str, str, list[dict]]] = []
    t0 = time.perf_counter()
    for obj in objects:
        if "O" in settings:
            cells.append(("O", obj, run_cell(obj, args.episodes, OFFSETS["O"], **env_kw)))
        if "G" in settings:
            for i, h in enumerate(UNSEEN_HEIGHTS):
                recs = run_cell(obj, args.episodes, OFFSETS[f"G{i}"], height=h, **env_kw)
                cells.append((f"G h={h:.2f}", obj, recs))
    if "P" in settings:
        recs = run_cell(args.p_object, args.episodes, OFFSETS["P"], perturb=True, **env_kw)
        cells.append(("P", args.p_object, recs))
    wall = time.perf_counter() - t0

    print(
        f"VT-Peel-v0 expert, {args.episodes} episodes per cell, embodiment={args.embodiment}, "
        f"sensor={args.sensor} ({wall:.0f} s)"
    )
    print("| setting | object | success | 95% CI | progress | failures |")
    print("| --- | --- | --- | --- | --- | --- |")
    for setting, obj, recs in cells:
        s = summarise(recs)
        fails = ", ".join(f"{k} {v}" for k, v in sorted(s["fails"].items())) or "-"
        print(
            f"| {setting} | {obj} | {s['success']:.2f} | {s['ci'][0]:.2f}-{s['ci'][1]:.2f} | "
            f"{s['progress']:.3f} | {fails} |"
        )
    for setting in sorted({c[0][0] for c in cells}):
        recs = [r for c in cells if c[0][0] == setting for r in c[2]]
        k = sum(r["success"] for r in recs)
        print(f"{setting} overall: {k}/{len(recs)} = {k / len(recs):.2f}")

    everything = [r for c in cells for r in c[2]]
    if not everything:
        if args.speed:
            report_speed()
        return
    o_recs = [r for c in cells if c[0] == "O" for r in c[2]] or everything
    cr = np.array([r["contact_ratio"] for r in o_recs])
    br = np.array([r["blade_ratio"] for r in o_recs])
    print(
        f"\nEffective contact ratio (info['contact'], O episodes): {cr.mean():.2f} +- {cr.std():.2f}"
        f"  (paper, peeling: 0.41)"
    )
    print(
        f"Blade-on-skin ratio (info['blade_contact'], O episodes): {br.mean():.2f} +- {br.std():.2f}"
    )
    areas = np.concatenate([r["areas"] for r in o_recs]) if o_recs else np.zeros(0)
    frac = decile_shares(areas)
    print(
        "Contact area by decile of the pad (O contact steps; paper: surface tasks peak at 70-90%):"
    )
    print("  " + "  ".join(f"{10 * i}-{10 * i + 10}%: {f:.2f}" for i, f in enumerate(frac)))
    for key, label in (
        ("peak_pad_force", "peak pad normal force (N)"),
        ("peak_blade_force", "peak blade force (N)"),
        ("max_deformation", "max normalised gel deformation"),
    ):
        for name, recs in (("O", o_recs), ("all", everything)):
            v = np.array([r[key] for r in recs])
            print(
                f"{label} [{name}]: mean {v.mean():.2f}, median {np.median(v):.2f}, max {v.max():.2f}"
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                [
                    {
                        "setting": c[0],
                        "object": c[1],
                        "episodes": [{k: v for k, v in r.items() if k != "areas"} for r in c[2]],
                    }
                    for c in cells
                ],
                f,
                indent=1,
            )
    if args.speed:
        report_speed()


def report_speed() -> None:
    rates = speed()
    peel, probe = rates["VT-Peel-v0"], rates["VT-Probe-v0"]
    print("\nenv.step throughput, obs_mode='tactile', expert-driven, one run (steps/s):")
    for key, label in (("all", "all steps"), ("contact", "steps with pad contact")):
        print(
            f"  {label}: VT-Peel-v0 {peel[key]:.0f}, VT-Probe-v0 {probe[key]:.0f} "
            f"(ratio {peel[key] / probe[key]:.2f})"
        )


if __name__ == "__main__":
    main()
