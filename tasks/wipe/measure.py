"""Expert measurements of VT-Wipe-v0: success per protocol setting, contact statistics, forces.

    python -m vtbench.tasks.wipe.measure --episodes 20

Settings: O (each evaluation object at the training heights), G (each evaluation object at each
unseen height), P (the representative object, or ``--p-objects``, displaced 2 cm up or down,
alternating, at a seeded moment while the sponge is on the surface). Seeds start at 1_000_000 +
1000 * object index (index in the family's object table), so they never meet evaluation seeds.

Printed: the success table (with Wilson 95 % intervals and the failure reasons), the effective
contact ratio (fraction of steps with ``info["contact"]``, the task's interaction contact: sponge
on the object's surface) and the sponge-surface contact ratio, the contact-area distribution by
decile of ``info["contact_area"]`` over contact steps, and the peak pad and surface forces.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym
import numpy as np
from vtbench.tasks.wipe.objects import EVAL_OBJECTS, OBJECTS

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.task import UNSEEN_HEIGHTS
from vtbench.data.stats import decile_shares
from vtbench.eval.tables import wilson_interval
from vtbench.perturb import VerticalDisplacement

REPRESENTATIVE = "vase_white"
SEED_BASE = 1_000_000


def object_seed(name: str, episode: int) -> int:
    return SEED_BASE + 1000 * list(OBJECTS).index(name) + episode


def run_episode(env, expert, seed: int, perturb: str | None = None) -> dict:
    """One expert episode; ``perturb`` = "up"/"down" displaces the object mid-contact."""
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    trigger = int(np.random.default_rng(seed).integers(60, 180)) if perturb else -1
    steps = contact = surface = 0
    areas = []
    peak_pad = peak_surface = 0.0
    perturbed = False
    while True:
        action = expert.act(obs)
        if perturb and not perturbed and info.get("surface_contact_steps", 0) >= trigger:
            env.unwrapped.perturb(VerticalDisplacement(direction=perturb))
            perturbed = True
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if info["contact"]:
            contact += 1
            areas.append(info["contact_area"])
        surface += int(info["surface_contact"] > 0)
        peak_pad = max(peak_pad, *info["normal_force"])
        peak_surface = max(peak_surface, info["surface_force"])
        if terminated or truncated:
            break
    return {
        "seed": seed,
        "success": bool(info["success"]),
        "fail": info["fail"] or ("timeout" if not info["success"] else ""),
        "progress": float(info["progress"]),
        "steps": steps,
        "contact_steps": contact,
        "surface_steps": surface,
        "areas": areas,
        "peak_pad_force": peak_pad,
        "peak_surface_force": peak_surface,
        "max_deformation": float(info["max_deformation"]),
        "perturbed": perturbed,
    }


def measure(
    episodes: int,
    settings: str,
    objects,
    embodiment: str,
    sensor: str,
    p_objects=(REPRESENTATIVE,),
) -> dict:
    rows = []
    for setting in settings:
        cells = []
        if setting == "O":
            cells = [(o, None, None) for o in objects]
        elif setting == "G":
            cells = [(o, h, None) for o in objects for h in UNSEEN_HEIGHTS]
        elif setting == "P":
            cells = [(o, None, "P") for o in p_objects]
        for obj, height, pert in cells:
            env = gym.make(
                "VT-Wipe-v0",
                object=obj,
                height_offset=height,
                obs_mode="tactile",
                privileged=True,
                embodiment=embodiment,
                sensor=sensor,
            )
            expert = env.unwrapped.task.expert()
            t0 = time.perf_counter()
            eps = []
            for i in range(episodes):
                direction = ("up", "down")[i % 2] if pert else None
                seed = object_seed(obj, (500 if pert else 0) + i)
                eps.append(run_episode(env, expert, seed, direction))
            env.close()
            rows.append(
                {
                    "setting": setting,
                    "object": obj,
                    "height_offset": height,
                    "episodes": eps,
                    "wall_s": time.perf_counter() - t0,
                }
            )
            k = sum(e["success"] for e in eps)
            print(f"  {setting} {obj:<11} h={height}  {k}/{len(eps)}", flush=True)
    return {"rows": rows, "embodiment": embodiment, "sensor": sensor, "episodes": episodes}


def grip_damping_study(dampings: list[float], episodes: int) -> str:
    """The grasp's frictional damping against its cost: tool creep versus constraint-solver time.

    The handle-pad contact pairs carry ``GRIP.solref_friction`` (damping 1000 1/s) so that the held
    tool does not creep through the grip; it is also what makes MuJoCo's solver take many
    line-search evaluations per substep. For each damping (0 = the pairs' own solref), runs the
    expert on the representative object (O setting) and reports success, the largest slip of the
    tool in the grasp (``info["tool_slip_mm"]``) and MuJoCo's constraint-solver time per substep.
    """
    import mujoco

    lines = [
        "| friction damping (1/s) | success | max tool slip (mm) | solver time per substep (us) |",
        "| --- | --- | --- | --- |",
    ]
    timer = int(mujoco.mjtTimer.mjTIMER_CONSTRAINT)
    for damping in dampings:
        env = gym.make("VT-Wipe-v0", object=REPRESENTATIVE, obs_mode="tactile", privileged=True)
        model, data = env.unwrapped.model, env.unwrapped.data
        for i in range(model.npair):
            if model.pair(i).name.startswith("wipe/tool/grip_"):
                model.pair_solreffriction[i] = [-1.0, -damping] if damping > 0 else [0.0, 0.0]
        expert = env.unwrapped.task.expert()
        wins, slip, solver_s, substeps = 0, 0.0, 0.0, 0
        for i in range(episodes):
            seed = object_seed(REPRESENTATIVE, i)
            obs, _ = env.reset(seed=seed)
            expert.reset(episode_spec(env), seed)
            data.timer[timer].duration, data.timer[timer].number = 0.0, 0
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(expert.act(obs))
                slip = max(slip, info["tool_slip_mm"])
                done = terminated or truncated
            wins += bool(info["success"])
            solver_s += data.timer[timer].duration
            substeps += data.timer[timer].number
        env.close()
        lines.append(
            f"| {damping:g} | {wins}/{episodes} | {slip:.2f} | {solver_s / substeps * 1e6:.1f} |"
        )
    return "\n".join(lines)


def report(result: dict) -> str:
    lines = [
        "| setting | object | height offset | success | 95% CI | mean progress | failures |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    all_eps = []
    for r in result["rows"]:
        eps = r["episodes"]
        all_eps += eps
        k, n = sum(e["success"] for e in eps), len(eps)
        lo, hi = wilson_interval(k, n)
        fails = Counter(e["fail"] for e in eps if not e["success"])
        h = "train (0-2 cm)" if r["height_offset"] is None else f"{100 * r['height_offset']:.0f} cm"
        if r["setting"] == "P":
            h += ", 2 cm up/down"
        lines.append(
            f"| {r['setting']} | {r['object']} | {h} | {k}/{n} = {k / n:.2f} | "
            f"[{lo:.2f}, {hi:.2f}] | {np.mean([e['progress'] for e in eps]):.2f} | "
            f"{', '.join(f'{f} {c}' for f, c in fails.items()) or '-'} |"
        )
    steps = sum(e["steps"] for e in all_eps)
    contact = sum(e["contact_steps"] for e in all_eps)
    surface = sum(e["surface_steps"] for e in all_eps)
    areas = np.concatenate([e["areas"] for e in all_eps if e["areas"]]) if all_eps else []
    hist = decile_shares(areas)
    peak_pad = [e["peak_pad_force"] for e in all_eps]
    peak_surf = [e["peak_surface_force"] for e in all_eps]
    max_def = [e["max_deformation"] for e in all_eps]
    lines += [
        "",
        f"episodes: {len(all_eps)}, steps: {steps}",
        f"effective contact ratio (info['contact'], sponge on surface): {contact / steps:.2f}",
        f"sponge-surface contact ratio (info['surface_contact']): {surface / steps:.2f}",
        "contact area by decile (fraction of contact steps): "
        + " ".join(f"{10 * i}-{10 * i + 10}%: {v:.2f}" for i, v in enumerate(hist)),
        f"peak pad normal force per episode: mean {np.mean(peak_pad):.1f} N, "
        f"max {np.max(peak_pad):.1f} N",
        f"peak sponge-surface force per episode: mean {np.mean(peak_surf):.1f} N, "
        f"max {np.max(peak_surf):.1f} N",
        f"max normalised deformation per episode: mean {np.mean(max_def):.2f}, "
        f"max {np.max(max_def):.2f}",
    ]
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--settings", default="OGP", help="any of O, G, P")
    p.add_argument("--objects", default=",".join(EVAL_OBJECTS))
    p.add_argument("--embodiment", default="xarm7")
    p.add_argument("--sensor", default="xense")
    p.add_argument("--json", default=None, help="write per-episode records here")
    p.add_argument(
        "--p-objects",
        default=REPRESENTATIVE,
        help="comma-separated objects of the P setting (default: the representative one)",
    )
    p.add_argument(
        "--grip-damping",
        default="",
        help="comma-separated grasp friction dampings (1/s): run the creep/solver-cost study instead",
    )
    args = p.parse_args(argv)
    if args.grip_damping:
        dampings = [float(d) for d in args.grip_damping.split(",")]
        print(grip_damping_study(dampings, args.episodes))
        return
    objects = [o for o in args.objects.split(",") if o]
    p_objects = [o for o in args.p_objects.split(",") if o]
    unknown = [o for o in objects + p_objects if o not in OBJECTS]
    if unknown:
        from vtbench.core.errors import unknown_name

        raise unknown_name("object", unknown[0], OBJECTS)
    t0 = time.perf_counter()
    result = measure(
        args.episodes, args.settings.upper(), objects, args.embodiment, args.sensor, p_objects
    )
    print(report(result))
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f)


if __name__ == "__main__":
    main()
