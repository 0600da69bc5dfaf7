"""``vtbench train``: trains a learned agent on a family's demonstration set
(``--agent NAME --task FAMILY``) or a learned component (``--component NAME``), and
``vtbench components list|table``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from vtbench.cli import cli_error as _error
from vtbench.cli import parse_key_values

DEFAULT_DATA = "runs/data/standard/{family}"
DEFAULT_OUT = "runs/train/{agent}/{family}"


def add_commands(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train a learned agent on one family's demonstrations (resumable)",
        description="Trains AGENT's policy on FAMILY's demonstration set, deterministically "
        "with a seed on one thread. Writes OUT/state.pt (resumable), OUT/model.pt (the EMA "
        "model), loss.csv, loss.png and eval.csv (held-out action error per dimension beside "
        "the data's spread). Interrupt with Ctrl-C / SIGTERM and continue with --resume.",
    )
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--agent", help="a trainable agent (vtbench list agents)")
    who.add_argument(
        "--component", help="a learned component, e.g. tactile_vae (vtbench components list)"
    )
    p.add_argument("--task", default=None, help="task family of the demonstrations (agents)")
    p.add_argument("--data", default=None, help=f"dataset directory (default {DEFAULT_DATA})")
    p.add_argument("--out", default=None, help=f"output directory (default {DEFAULT_OUT})")
    p.add_argument("--steps", type=int, default=None, help="optimisation steps (agent default)")
    p.add_argument("--seed", type=int, default=None, help="training seed (agent default 0)")
    p.add_argument("--resume", action="store_true", help="continue OUT/state.pt")
    p.add_argument(
        "--install",
        action="store_true",
        help="copy the final model into the agent's checkpoints folder as FAMILY.pt",
    )
    p.add_argument(
        "--sweep-inference-steps",
        default=None,
        metavar="N,N,...",
        help="do not train: print the held-out RMSE and plan latency of OUT/model.pt for each "
        "DDIM step count",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a config field: policy.<field>... or train.<field>... (VALUE parsed as "
        "JSON if it can be), e.g. --set train.optim.lr=1e-4 --set policy.image.blocks=[1,1,1,1]",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    d = sub.add_parser(
        "diagnose",
        help="what a demonstration set's inputs reveal (copycat, perception probes)",
        description="copycat: held-out R^2 of linear probes predicting the previous and the "
        "next action from proprio, the observable object state and the tactile PCA features. "
        "perception: held-out R^2 of linear probes predicting the observable object state from "
        "a trained camera policy's image features (--checkpoint), from proprio and from both "
        "(vtbench/learning/diagnostics.py).",
    )
    d.add_argument("probe", choices=("copycat", "perception"))
    d.add_argument("--task", required=True, help="task family")
    d.add_argument("--checkpoint", default=None, help="the camera policy (perception probe)")
    d.add_argument("--data", default=None, help=f"dataset directory (default {DEFAULT_DATA})")
    d.add_argument("--out", default=None, help="also write the rows as JSON here")
    d.set_defaults(func=cmd_diagnose)

    c = sub.add_parser("components", help="learned components: list them, write their tables")
    c_sub = c.add_subparsers(dest="components_command", metavar="ACTION")
    c_sub.required = True
    c_sub.add_parser("list", help="the learned components").set_defaults(func=cmd_components_list)
    t = c_sub.add_parser("table", help="write a component's measurement table")
    t.add_argument("name", help="component name")
    t.add_argument("--out", default="leaderboard/components", help="directory of the table")
    t.set_defaults(func=cmd_components_table)


def cmd_train(args) -> int:
    from vtbench.agents.registry import get_agent_factory

    if args.component:
        return train_component(args)
    if args.task is None:
        return _error("--agent needs --task FAMILY (the demonstrations to train on)")
    factory = get_agent_factory(args.agent)
    if not callable(getattr(factory, "train", None)):
        print(
            f"error: agent {args.agent!r} is not trainable here (its factory has no train())",
            file=sys.stderr,
        )
        return 2
    data = Path(args.data or DEFAULT_DATA.format(family=args.task))
    out = Path(args.out or DEFAULT_OUT.format(agent=args.agent, family=args.task))
    if args.sweep_inference_steps:
        from vtbench.learning.trainer import ACTION_NAMES, MODEL_NAME

        steps = [int(n) for n in args.sweep_inference_steps.split(",") if n]
        rows = factory.sweep_inference_steps(data, out / MODEL_NAME, steps)
        print("| DDIM steps | plan (ms) | " + " | ".join(f"RMSE {n}" for n in ACTION_NAMES) + " |")
        print("| --- " * (2 + len(ACTION_NAMES)) + "|")
        for r in rows:
            cells = " | ".join(f"{v:.4f}" for v in r["rmse"])
            print(f"| {r['steps']} | {r['plan_ms']:.1f} | {cells} |")
        return 0
    try:
        summary = factory.train(
            family=args.task,
            data=data,
            out=out,
            steps=args.steps,
            resume=args.resume,
            seed=args.seed,
            install=args.install,
            progress=not args.no_progress,
            overrides=parse_key_values(args.set, "--set"),
        )
    except (FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    return 0


def cmd_diagnose(args) -> int:
    from vtbench.learning import diagnostics

    data = Path(args.data or DEFAULT_DATA.format(family=args.task))
    if not (data / "dataset.json").exists():
        return _error(
            f"{data} is not a dataset; build it with: vtbench data build --families {args.task}"
        )
    if args.probe == "perception":
        if args.checkpoint is None:
            return _error("the perception probe needs --checkpoint MODEL.pt (a camera policy)")
        try:
            rows = diagnostics.perception_probe(data, args.task, args.checkpoint)
        except (FileNotFoundError, ValueError) as exc:
            return _error(str(exc))
        print(diagnostics.perception_markdown(rows))
    else:
        rows = diagnostics.copycat_probe(data, args.task)
        print(diagnostics.copycat_markdown(rows))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


def train_component(args) -> int:
    from vtbench.core.errors import UnknownNameError
    from vtbench.learning.components import get_component

    if args.task is not None or args.sweep_inference_steps:
        return _error("--task and --sweep-inference-steps are for agents, not --component")
    try:
        summary = get_component(args.component).train(
            out=args.out,
            data=args.data,
            steps=args.steps,
            resume=args.resume,
            overrides=parse_key_values(args.set, "--set"),
            install=args.install,
            progress=not args.no_progress,
        )
    except (UnknownNameError, FileNotFoundError, FileExistsError, ValueError) as exc:
        return _error(str(exc))
    print(json.dumps(summary, indent=2))
    return 0


def cmd_components_list(args) -> int:
    from vtbench.learning.components import components

    print("| component | checkpoint | description |")
    print("| --- | --- | --- |")
    for name, c in sorted(components().items()):
        state = "committed" if c.checkpoint.exists() else "not trained"
        print(f"| {name} | {state} | {c.description} |")
    return 0


def cmd_components_table(args) -> int:
    from vtbench.core.errors import UnknownNameError
    from vtbench.learning.components import get_component

    try:
        c = get_component(args.name)
        if c.table is None:
            return _error(f"component {args.name!r} has no table")
        if not c.checkpoint.exists():
            return _error(
                f"{c.checkpoint} is not there; train it with: vtbench train --component "
                f"{args.name} --install"
            )
        print(f"wrote {c.table(args.out)}")
    except (UnknownNameError, FileNotFoundError, ValueError) as exc:
        return _error(str(exc))
    return 0
