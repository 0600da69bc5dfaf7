"""OmniVTA's mechanism figures, made by running the trained agents.

``python -m vtbench.omnivta.policy.figures [--families wipe,peel] [--out leaderboard/figures]``
writes, beside a JSON of every traced step:

* ``omnivta_gating.png`` (the paper's gating figure): per family, one O episode of ``omnivta``:
  the predicted contact probability and the visual and tactile weights (the gate's mean over
  channels) at every plan, with the env's interaction contact shaded;
* ``omnivta_reflex.png``: one P episode (a vertical displacement of the object after contact)
  of ``omnivta`` and of ``omnivta_no_rltc`` on the same seed: the pads' load, the RLTC
  residual's translation norm and the perturbation step.

The episodes are the tuning protocol's first items of those cells (``docs/protocols/tuning.json``,
seeds no evaluation protocol shares): figures show a mechanism, they are not measurements.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vtbench.eval.protocols import FAMILIES, build_work_list
from vtbench.eval.trace import trace_episode

TUNING = "docs/protocols/tuning.json"
GATE_ATTRIBUTES = ("last_contact_probability", "last_tactile_weight")
REFLEX_ATTRIBUTES = ("last_residual",)


def first_item(task: str, setting: str, protocol: str = TUNING):
    return build_work_list(protocol, tasks=task, settings=setting).items[0]


def gating_traces(agent, families) -> dict[str, dict]:
    out = {}
    for family in families:
        record, rows = trace_episode(agent, first_item(family, "O"), GATE_ATTRIBUTES)
        out[family] = {"success": record["success"], "fail": record["fail"], "rows": rows}
    return out


def reflex_traces(agents: dict[str, object], family: str) -> dict[str, dict]:
    item = first_item(family, "P")
    out = {}
    for name, agent in agents.items():
        record, rows = trace_episode(agent, item, REFLEX_ATTRIBUTES)
        out[name] = {
            "success": record["success"],
            "fail": record["fail"],
            "perturbation_step": record["perturbation_step"],
            "recovery_steps": record["recovery_steps"],
            "rows": rows,
        }
    return out


def _pyplot():
    """pyplot on the headless backend (the figures are written, never shown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _series(rows, key) -> np.ndarray:
    """One traced attribute per step, NaN where the agent had not set it yet."""
    return np.array([np.nan if r[key] is None else r[key] for r in rows], np.float64)


def _contact_spans(ax, rows, dt):
    contact = np.array([r["contact"] for r in rows], bool)
    t = np.arange(len(rows)) * dt
    ax.fill_between(t, 0, 1, where=contact, color="0.85", step="post", label="contact")


def plot_gating(traces: dict[str, dict], path: Path, dt: float = 1 / 60) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(len(traces), 1, figsize=(8, 1.8 * len(traces)), squeeze=False)
    for ax, (family, trace) in zip(axes[:, 0], traces.items(), strict=True):
        rows = trace["rows"]
        t = np.arange(len(rows)) * dt
        _contact_spans(ax, rows, dt)
        p, w = _series(rows, GATE_ATTRIBUTES[0]), _series(rows, GATE_ATTRIBUTES[1])
        ax.plot(t, p, color="purple", label="contact probability")
        ax.plot(t, 1 - w, color="tab:blue", label="visual weight")
        ax.plot(t, w, color="tab:red", label="tactile weight")
        ax.set_ylim(0, 1)
        outcome = "success" if trace["success"] else trace["fail"] or "time-out"
        ax.set_ylabel(f"{family}\n({outcome})")
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_reflex(traces: dict[str, dict], family: str, path: Path, dt: float = 1 / 60) -> None:
    plt = _pyplot()
    fig, (load_ax, res_ax) = plt.subplots(2, 1, figsize=(8, 4), sharex=True)
    for (name, trace), color in zip(traces.items(), ("tab:red", "tab:gray"), strict=False):
        rows = trace["rows"]
        t = np.arange(len(rows)) * dt
        load_ax.plot(t, [r["load_mm"] for r in rows], color=color, label=name)
        residual = [
            0.0 if r["last_residual"] is None else float(np.linalg.norm(r["last_residual"][:3]))
            for r in rows
        ]
        res_ax.plot(t, residual, color=color, label=name)
        if trace["perturbation_step"] is not None:
            for ax in (load_ax, res_ax):
                ax.axvline(trace["perturbation_step"] * dt, color=color, ls=":", lw=1)
    load_ax.set_ylabel("pad load (mm)")
    res_ax.set_ylabel("|residual xyz|")
    res_ax.set_xlabel("time (s)")
    load_ax.set_title(f"{family} P: a vertical displacement after contact (dotted)")
    load_ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from vtbench.agents.registry import make_agent

    p = argparse.ArgumentParser(prog="python -m vtbench.omnivta.policy.figures")
    p.add_argument("--families", default=",".join(FAMILIES))
    p.add_argument("--reflex-family", default="peel")
    p.add_argument("--out", type=Path, default=Path("leaderboard/figures"))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    omnivta = make_agent("omnivta")
    gating = gating_traces(omnivta, [f for f in args.families.split(",") if f])
    plot_gating(gating, args.out / "omnivta_gating.png")
    agents = {"omnivta": omnivta, "omnivta_no_rltc": make_agent("omnivta_no_rltc")}
    reflex = reflex_traces(agents, args.reflex_family)
    plot_reflex(reflex, args.reflex_family, args.out / "omnivta_reflex.png")
    traces = {"gating": gating, "reflex": {args.reflex_family: reflex}}
    (args.out / "omnivta_traces.json").write_text(json.dumps(traces) + "\n")
    print(f"wrote {args.out}/omnivta_gating.png, omnivta_reflex.png, omnivta_traces.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
