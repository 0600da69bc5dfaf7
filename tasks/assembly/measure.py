"""Measures the VT-Assembly-v0 expert: success per setting, contact ratio, contact area, forces.

    python -m vtbench.tasks.assembly.measure --episodes 20

Settings (the paper's protocols): O, every evaluation object at training heights; G, every
evaluation object at each unseen height; P, the representative object (or ``--p-objects``) with
the port displaced 2 cm up or down (VerticalDisplacement over 0.25 s) 30 control steps after the
plug first touches the port. Seeds start at 1_000_000 + 1000 * object_index (+100 per G height, +500 for P) so they
never collide with evaluation seeds.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.task import UNSEEN_HEIGHTS
from vtbench.data.stats import decile_shares

from .objects import EVAL_OBJECTS

P_OBJECT = "usb_silver"
P_DELAY_STEPS = 30  # control steps after the first plug-port contact
P_DISTANCE_M = 0.02
P_DURATION_S = 0.25


def run_episode(env, expert, seed: int, perturb: str | None = None) -> dict:
    """One expert episode; ``perturb`` = "up" / "down" displaces the port mid-contact."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    contact_steps, port_steps, areas, forces, port_forces = 0, 0, [], [], [0.0]
    first_touch, applied = None, False
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        if info["pad_contact"]:  # the pads on the plug; info["contact"] is the plug on the port
            contact_steps += 1
            areas.append(info["contact_area"])
        forces.append(max(info["normal_force"]))
        if info["port_force"] > 0.05:
            port_steps += 1
            port_forces.append(info["port_force"])
        if perturb and not applied and info["port_force"] > 0.3:
            first_touch = info["step"] if first_touch is None else first_touch
            if info["step"] >= first_touch + P_DELAY_STEPS:
                base.perturb(
                    {
                        "kind": "vertical_displacement",
                        "distance_m": P_DISTANCE_M,
                        "direction": perturb,
                        "duration_s": P_DURATION_S,
                    }
                )
                applied = True
        if terminated or truncated:
            break
    return {
        "seed": seed,
        "success": bool(info["success"]),
        "fail": info["fail"] or ("timeout" if not info["success"] else ""),
        "steps": steps,
        "progress": info["progress"],
        "contact_ratio": contact_steps / max(1, steps),
        "port_contact_ratio": port_steps / max(1, steps),
        "peak_port_force": float(max(port_forces)),
        "areas": areas,
        "peak_normal_force": float(max(forces)) if forces else 0.0,
        "max_deformation": info["max_deformation"],
        "perturbed": applied,
    }


def summarise(name: str, records: list[dict]) -> dict:
    ok = [r["success"] for r in records]
    fails: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            fails[r["fail"]] = fails.get(r["fail"], 0) + 1
    return {
        "setting": name,
        "episodes": len(records),
        "success": float(np.mean(ok)) if ok else 0.0,
        "fails": fails,
        "contact_ratio": float(np.mean([r["contact_ratio"] for r in records])),
        "port_contact_ratio": float(np.mean([r["port_contact_ratio"] for r in records])),
        "peak_port_force": float(np.max([r["peak_port_force"] for r in records])),
        "mean_peak_port_force": float(np.mean([r["peak_port_force"] for r in records])),
        "peak_normal_force": float(np.max([r["peak_normal_force"] for r in records])),
        "mean_peak_normal_force": float(np.mean([r["peak_normal_force"] for r in records])),
        "max_deformation": float(np.max([r["max_deformation"] for r in records])),
        "mean_steps": float(np.mean([r["steps"] for r in records])),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--embodiment", default="xarm7")
    ap.add_argument("--sensor", default="xense")
    ap.add_argument("--settings", nargs="+", default=["O", "G", "P"], choices=["O", "G", "P"])
    ap.add_argument("--json", default=None, help="write the summaries (and per-episode rows) here")
    ap.add_argument(
        "--p-objects",
        nargs="+",
        default=[P_OBJECT],
        choices=list(EVAL_OBJECTS),
        help="objects of the P setting (default: the representative one)",
    )
    args = ap.parse_args(argv)

    rows, all_areas, out = [], [], {"summaries": [], "episodes": []}
    t0 = time.time()
    kw = dict(obs_mode="tactile", privileged=True, embodiment=args.embodiment, sensor=args.sensor)
    cells = []
    for i, obj in enumerate(EVAL_OBJECTS):
        if "O" in args.settings:
            cells.append((f"O {obj}", obj, None, None, 1_000_000 + 1000 * i))
        if "G" in args.settings:
            for j, h in enumerate(UNSEEN_HEIGHTS):
                cells.append(
                    (f"G {obj} h={h:.2f}", obj, h, None, 1_000_000 + 1000 * i + 100 * (j + 1))
                )
    for obj in args.p_objects if "P" in args.settings else []:
        i = EVAL_OBJECTS.index(obj)
        for j, d in enumerate(("up", "down")):
            cells.append((f"P {obj} {d}", obj, None, d, 1_000_000 + 1000 * i + 500 + 100 * j))
    for name, obj, height, perturb, seed0 in cells:
        env = gym.make("VT-Assembly-v0", object=obj, height_offset=height, **kw)
        expert = env.unwrapped.task.expert()
        records = [run_episode(env, expert, seed0 + k, perturb) for k in range(args.episodes)]
        env.close()
        s = summarise(name, records)
        rows.append(s)
        out["summaries"].append(s)
        for r in records:
            all_areas.extend(r.pop("areas"))
            out["episodes"].append({"setting": name, **r})
        print(
            f"{name:28s} success {s['success']:.2f} ({s['episodes']} ep) fails {s['fails']} "
            f"contact {s['contact_ratio']:.2f} port contact {s['port_contact_ratio']:.2f} "
            f"peak Fn {s['peak_normal_force']:.2f} N peak port {s['peak_port_force']:.2f} N "
            f"max def {s['max_deformation']:.2f} steps {s['mean_steps']:.0f}",
            flush=True,
        )
    print(
        "\n| setting | episodes | success | failures | contact ratio (pads) | plug-port contact "
        "ratio | peak pad normal force (N) | peak / mean peak port force (N) | max deformation |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for s in rows:
        fails = ", ".join(f"{k} {v}" for k, v in s["fails"].items()) or "-"
        print(
            f"| {s['setting']} | {s['episodes']} | {s['success']:.2f} | {fails} | "
            f"{s['contact_ratio']:.2f} | {s['port_contact_ratio']:.2f} | "
            f"{s['peak_normal_force']:.2f} | {s['peak_port_force']:.2f} / "
            f"{s['mean_peak_port_force']:.2f} | {s['max_deformation']:.2f} |"
        )
    if all_areas:
        a = np.asarray(all_areas)
        frac = decile_shares(a)
        print("\ncontact area (fraction of the pad) over contact steps, by decile:")
        print(" ".join(f"{10 * k}-{10 * (k + 1)}%: {f:.2f}" for k, f in enumerate(frac)))
        print(f"mean {a.mean():.3f}, median {np.median(a):.3f}")
        out["area_deciles"] = frac.tolist()
    print(f"\n{time.time() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
