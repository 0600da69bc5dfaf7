"""Measures the VT-Cut-v0 expert: success per protocol and object, contact and force statistics.

    python -m vtbench.tasks.cut.measure --episodes 20

Settings (the paper's protocols for the cut family):

* ``O``: every evaluation object with the training knife, random placement;
* ``G``: every evaluation object with the unseen ``small_knife``;
* ``P``: the representative object (cucumber) displaced 2 cm up or down in 0.1 s (alternating by
  episode) once the cut is 30 % deep, i.e. mid-contact (``env.perturb(VerticalDisplacement(...))``);
* ``Pe``: the same displacement with the trigger of ``vtbench.eval.protocols`` (a reset option:
  after 30 control steps of the task's interaction contact, ``info["contact"]``, the knife on the
  vegetable or the board), so it too fires mid-cut.

Seeds start at ``1_000_000 + 1000 * object_index`` (object_index in the evaluation list) so they never
collide with evaluation seeds. Besides the success table it prints the effective contact ratio
(fraction of steps with ``info["contact"]``, the task's interaction contact: knife on vegetable),
the cut-contact ratio (steps with the knife pressing on the vegetable, over 0.5 N), the contact-area
distribution by decile over contact steps, and the force figures: peak pad normal force, peak knife
normal force on the vegetable and the drop of that force when the cut goes through (the largest
force in the last 0.5 s minus the force at the end). ``--throughput`` also times VT-Cut-v0 against
VT-Probe-v0 (obs_mode "tactile") in the same process.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter

import gymnasium as gym
import numpy as np
from vtbench.tasks.cut.task import EVAL_OBJECTS

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.data.stats import decile_shares
from vtbench.eval.tables import wilson_interval
from vtbench.perturb import VerticalDisplacement

SEED_BASE = 1_000_000
P_OBJECT = "cucumber"
P_AT_FRACTION = 0.3
CUT_CONTACT_N = 0.5
DROP_WINDOW = 30


def run_episode(env, expert, seed: int, perturb: str | None = None, trigger: str = "cut") -> dict:
    options = None
    if perturb and trigger == "protocol":
        spec = {
            "kind": "vertical_displacement",
            "distance_m": 0.02,
            "duration_s": 0.1,
            "after_contact_steps": 30,
            "direction": perturb,
        }
        options = {"perturbations": [spec]}
    obs, info = env.reset(seed=seed, options=options)
    expert.reset(episode_spec(env), seed)
    base = env.unwrapped
    steps = contact = cut_contact = 0
    areas, obj_forces = [], []
    pad_peak = obj_peak = 0.0
    perturbed = False
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        if perturb and trigger == "cut" and not perturbed and info["cut_fraction"] >= P_AT_FRACTION:
            base.perturb(VerticalDisplacement(direction=perturb))
            perturbed = True
        perturbed = perturbed or bool(info["perturbations"])
        if info["contact"]:
            contact += 1
            areas.append(info["contact_area"])
        f = info["object_force"]
        obj_forces.append(f)
        cut_contact += f > CUT_CONTACT_N
        pad_peak = max(pad_peak, *info["normal_force"])
        obj_peak = max(obj_peak, f)
        if terminated or truncated:
            break
    tail = obj_forces[-DROP_WINDOW:]
    return {
        "success": bool(info["success"]),
        "fail": info["fail"] or ("timeout" if not info["success"] else ""),
        "steps": steps,
        "contact": contact,
        "cut_contact": cut_contact,
        "areas": areas,
        "pad_peak": pad_peak,
        "obj_peak": obj_peak,
        "drop": max(tail) - tail[-1],
        "drop_from": max(tail),
        "max_deformation": info["max_deformation"],
        "perturbed": perturbed,
    }


def measure(settings, objects, episodes, env_kwargs, verbose=False) -> list[dict]:
    rows = []
    for setting in settings:
        cells = [(P_OBJECT, None)] if setting.startswith("P") else [(o, None) for o in objects]
        for obj, _ in cells:
            tool = "small_knife" if setting == "G" else "knife"
            env = gym.make(
                "VT-Cut-v0",
                obs_mode="tactile",
                privileged=True,
                object=obj,
                tool=tool,
                **env_kwargs,
            )
            expert = env.unwrapped.task.expert()
            base_seed = SEED_BASE + 1000 * EVAL_OBJECTS.index(obj)
            results = []
            t0 = time.perf_counter()
            for ep in range(episodes):
                direction = ("up", "down")[ep % 2] if setting.startswith("P") else None
                trigger = "protocol" if setting == "Pe" else "cut"
                r = run_episode(env, expert, base_seed + ep, direction, trigger)
                r["direction"] = direction
                results.append(r)
                if verbose:
                    print(
                        f"  {setting} {obj} seed {base_seed + ep} {direction or ''}: "
                        f"{'ok' if r['success'] else r['fail']} steps {r['steps']} "
                        f"peak {r['obj_peak']:.1f} N def {r['max_deformation']:.2f}"
                    )
            env.close()
            wall = time.perf_counter() - t0
            rows.append(
                {"setting": setting, "object": obj, "tool": tool, "results": results, "wall": wall}
            )
    return rows


def report(rows) -> None:
    print("\nSuccess (expert), Wilson 95% interval")
    print(f"{'setting':8s} {'object':12s} {'tool':12s} {'success':>8s} {'95% CI':>13s}  failures")
    for row in rows:
        res = row["results"]
        k, n = sum(r["success"] for r in res), len(res)
        lo, hi = wilson_interval(k, n)
        fails = Counter(r["fail"] for r in res if not r["success"])
        extra = ""
        if row["setting"].startswith("P"):
            by_dir = {d: [r["success"] for r in res if r["direction"] == d] for d in ("up", "down")}
            extra = "  " + " ".join(f"{d} {sum(v)}/{len(v)}" for d, v in by_dir.items())
        print(
            f"{row['setting']:8s} {row['object']:12s} {row['tool']:12s} {k:>3d}/{n:<4d} "
            f"[{lo:.2f}, {hi:.2f}]  {dict(fails) or '-'}{extra}"
        )

    all_res = [r for row in rows for r in row["results"]]
    steps = np.array([r["steps"] for r in all_res], float)
    contact = np.array([r["contact"] for r in all_res], float) / steps
    cut = np.array([r["cut_contact"] for r in all_res], float) / steps
    print("\nContact ratio over all episodes (mean +- std)")
    print(
        f"  effective contact ratio (info['contact'], knife held): {contact.mean():.2f} +- "
        f"{contact.std():.2f}"
    )
    print(
        f"  cut-contact ratio (knife on the vegetable > {CUT_CONTACT_N} N): {cut.mean():.2f} +- "
        f"{cut.std():.2f}"
    )
    areas = np.concatenate([r["areas"] for r in all_res]) if all_res else np.zeros(0)
    frac = decile_shares(areas)
    print("  contact area by decile (share of contact steps):")
    print("   " + " ".join(f"{10 * i}-{10 * i + 10}%:{f:.2f}" for i, f in enumerate(frac)))

    print("\nForces per cell (mean over episodes; max in brackets)")
    print(
        f"{'setting':8s} {'object':12s} {'pad normal N':>16s} {'knife on veg N':>16s} "
        f"{'drop at end N':>16s} {'max deform':>11s} {'steps':>6s}"
    )
    for row in rows:
        res = row["results"]
        pad = np.array([r["pad_peak"] for r in res])
        obj = np.array([r["obj_peak"] for r in res])
        drop = np.array([r["drop"] for r in res if r["success"]] or [0.0])
        dfrom = np.array([r["drop_from"] for r in res if r["success"]] or [0.0])
        dmax = np.array([r["max_deformation"] for r in res])
        st = np.array([r["steps"] for r in res])
        print(
            f"{row['setting']:8s} {row['object']:12s} {pad.mean():7.1f} [{pad.max():5.1f}] "
            f"{obj.mean():7.1f} [{obj.max():5.1f}] {drop.mean():5.1f} of {dfrom.mean():5.1f}  "
            f"{dmax.mean():5.2f} [{dmax.max():.2f}] {st.mean():6.0f}"
        )


def _env_rate(env_id: str, policy: str, steps: int) -> float:
    """Steps per second of ``env.step`` alone (the policy's own time is not counted)."""
    env = gym.make(env_id, obs_mode="tactile", privileged=True)
    expert = env.unwrapped.task.expert()
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    expert.reset(episode_spec(env), 0)
    spent, n = 0.0, 0
    while n < steps:
        if policy == "expert":
            action = expert.act(obs)
        elif policy == "random":
            action = rng.uniform(-0.3, 0.3, 7).astype(np.float32)
        else:
            action = np.zeros(7, np.float32)
        t0 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        spent += time.perf_counter() - t0
        n += 1
        if terminated or truncated:
            obs, _ = env.reset(seed=n)
            expert.reset(episode_spec(env), n)
    env.close()
    return n / spent


def throughput(steps: int = 600) -> None:
    """env.step rate of VT-Cut-v0 and VT-Probe-v0 (obs_mode "tactile"), interleaved, best of 2."""
    print("\nThroughput of env.step (obs_mode 'tactile', steps/s, best of 2 interleaved runs)")
    for policy in ("zero", "random", "expert"):
        rates: dict[str, list[float]] = {}
        for env_id in ("VT-Probe-v0", "VT-Cut-v0") * 2:
            rates.setdefault(env_id, []).append(_env_rate(env_id, policy, steps))
        probe, cut = max(rates["VT-Probe-v0"]), max(rates["VT-Cut-v0"])
        print(
            f"  {policy:6s} actions: VT-Probe-v0 {probe:6.0f}  VT-Cut-v0 {cut:6.0f}  "
            f"ratio {cut / probe:.2f}"
        )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument(
        "--settings", nargs="+", default=["O", "G", "P", "Pe"], choices=["O", "G", "P", "Pe"]
    )
    ap.add_argument("--objects", nargs="+", default=list(EVAL_OBJECTS), choices=list(EVAL_OBJECTS))
    ap.add_argument("--embodiment", default="xarm7")
    ap.add_argument("--sensor", default="xense")
    ap.add_argument("--throughput", action="store_true")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    kwargs = {"embodiment": args.embodiment, "sensor": args.sensor}
    t0 = time.perf_counter()
    rows = measure(args.settings, args.objects, args.episodes, kwargs, args.verbose)
    report(rows)
    if args.throughput:
        throughput()
    print(f"\n({args.embodiment}, {args.sensor}; {time.perf_counter() - t0:.0f} s wall)")


if __name__ == "__main__":
    main()
