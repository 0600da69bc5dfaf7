"""``vtbench evaluate``, ``vtbench list`` and ``vtbench leaderboard`` (assembled by vtbench.cli)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import warnings
from pathlib import Path

from vtbench.cli import cli_error as _error
from vtbench.cli import parse_key_values

LIST_WHAT = ("envs", "objects", "sensors", "agents", "protocols")


def add_commands(sub) -> None:
    ev = sub.add_parser(
        "evaluate",
        help="evaluate an agent on a protocol (O/G/P) and write records and tables",
        description="Runs an agent on an evaluation protocol. Records are appended to "
        "OUT/records.jsonl as episodes finish (resumable with --resume); the success "
        "table (Markdown, CSV, JSON), metric tables, results.json and success.png "
        "are written to OUT at the end.",
    )
    ev.add_argument("--agent", required=True, help="agent name (vtbench list agents)")
    ev.add_argument("--checkpoint", default=None, help="agent checkpoint file or directory")
    ev.add_argument(
        "--agent-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="option passed to the agent factory (VALUE parsed as JSON if it can be)",
    )
    ev.add_argument(
        "--protocol",
        default="paper",
        help="paper | full | quick | ci (default paper), or a protocol file PATH.json",
    )
    ev.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env kwarg set in every episode, e.g. embodiment=tacumi or sensor=gelsight_mini "
        "(VALUE parsed as JSON if it can be; recorded)",
    )
    ev.add_argument("--tasks", default=None, help="comma-separated tasks (default: the protocol's)")
    ev.add_argument(
        "--settings",
        default=None,
        help="comma-separated settings (O,G,P; a transfer protocol's targets)",
    )
    ev.add_argument("--backend", default="local", choices=("local", "process", "ray"))
    ev.add_argument("--workers", type=int, default=1, help="worker processes / Ray actors")
    ev.add_argument("--ray-address", default=None, help="address of an existing Ray cluster")
    ev.add_argument(
        "--out",
        default=None,
        help="output directory (default runs/eval/<agent>-<protocol>[-<tasks>])",
    )
    ev.add_argument(
        "--video",
        type=int,
        default=0,
        metavar="N",
        help="record mp4 videos of the first N episodes of each cell",
    )
    ev.add_argument("--resume", action="store_true", help="continue the run in --out")
    ev.add_argument("--overwrite", action="store_true", help="discard the records in --out")
    ev.add_argument(
        "--max-episode-steps",
        type=int,
        default=None,
        help="override every env's episode length (smoke runs; recorded)",
    )
    ev.add_argument(
        "--limit",
        type=int,
        default=None,
        help="run at most N new episodes now (a partial run; finish with --resume)",
    )
    ev.add_argument(
        "--fresh-envs",
        action="store_true",
        help="build a new env for every episode instead of reusing one per config",
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=cmd_evaluate)

    ls = sub.add_parser("list", help="list envs, objects, sensors, agents or protocols")
    ls.add_argument("what", nargs="?", default="all", choices=(*LIST_WHAT, "all"))
    ls.add_argument("--json", action="store_true", help="machine-readable output")
    ls.set_defaults(func=cmd_list)

    lb = sub.add_parser("leaderboard", help="render or check the committed leaderboard results")
    lb_sub = lb.add_subparsers(dest="leaderboard_command", metavar="ACTION")
    lb_sub.required = True
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--dir", default=None, help="leaderboard directory (default: leaderboard/)")
    # Tables made from committed results of one protocol (ladder, recovery).
    report = argparse.ArgumentParser(add_help=False, parents=[common])
    report.add_argument("--protocol", default="paper", help="protocol of committed results by name")
    report.add_argument("--out", default=None, help="also write the tables to this Markdown file")
    r = lb_sub.add_parser("render", parents=[common], help="write leaderboard/README.md")
    r.set_defaults(func=cmd_leaderboard_render)
    c = lb_sub.add_parser(
        "check",
        parents=[common],
        help="re-run the committed ci results and compare (exit 1 on a change)",
    )
    c.add_argument("--backend", default="local", choices=("local", "process", "ray"))
    c.add_argument("--workers", type=int, default=1)
    c.add_argument("--ray-address", default=None)
    c.add_argument(
        "--require-exact",
        action="store_true",
        help="fail unless the comparison is bit-exact (same library versions and CPU "
        "instruction sets as recorded) instead of falling back to a binomial tolerance",
    )
    c.set_defaults(func=cmd_leaderboard_check)
    a = lb_sub.add_parser(
        "add", parents=[common], help="copy a finished run's results.json into leaderboard/results/"
    )
    a.add_argument("run", help="run directory (or its results.json)")
    a.add_argument("--no-render", action="store_true", help="do not re-render the README")
    a.add_argument(
        "--merge",
        action="store_true",
        help="add the run's episodes (other families, same checkpoints) to the committed file",
    )
    a.add_argument(
        "--replace",
        action="store_true",
        help="with --merge: the run's families replace the committed file's (a family re-run "
        "after its model or its expert changed)",
    )
    a.set_defaults(func=cmd_leaderboard_add)
    cmp = lb_sub.add_parser(
        "compare",
        parents=[common],
        help="paired per-cell comparison of two agents on identical seeds (exact McNemar test)",
    )
    cmp.add_argument("a", help="agent name (its committed results) or a results file / run dir")
    cmp.add_argument("b", help="the other agent, the same way")
    cmp.add_argument("--protocol", default="paper", help="protocol of committed results by name")
    cmp.add_argument("--alpha", type=float, default=0.05, help="significance level")
    cmp.add_argument("--json", action="store_true", help="print JSON instead of Markdown")
    cmp.set_defaults(func=cmd_leaderboard_compare)
    lad = lb_sub.add_parser(
        "ladder",
        parents=[report],
        help="per family: the state / image rungs with and without touch, and where the gap lies",
    )
    lad.add_argument(
        "--rungs",
        required=True,
        metavar="STATE,STATE_TOUCH,IMAGE,IMAGE_TOUCH",
        help="the four agents (names of committed results, or results files / run dirs)",
    )
    lad.set_defaults(func=cmd_leaderboard_ladder)
    rec = lb_sub.add_parser(
        "recovery",
        parents=[report],
        help="per P cell: contact lost and recovery steps after the perturbation, paired",
    )
    rec.add_argument(
        "agents",
        nargs="+",
        help="agents (committed results) or results files / run dirs; "
        "the first is paired against each of the others",
    )
    rec.set_defaults(func=cmd_leaderboard_recovery)


def cmd_evaluate(args) -> int:
    from vtbench.agents.registry import get_agent_factory
    from vtbench.core.errors import UnknownNameError
    from vtbench.eval.protocols import build_work_list, get_protocol
    from vtbench.eval.runner import EvaluationError, evaluate
    from vtbench.workers import interrupt_on_signals

    try:
        get_agent_factory(args.agent)  # an unknown agent fails before anything starts
        protocol = get_protocol(args.protocol)
        overrides = parse_key_values(args.env, "--env")
        if args.max_episode_steps is not None:
            overrides["max_episode_steps"] = int(args.max_episode_steps)
        worklist = build_work_list(protocol, args.tasks, args.settings, overrides)
        if args.workers < 1:
            raise ValueError(f"--workers={args.workers} must be at least 1")
        out = args.out
        if out is None:
            suffix = f"-{args.tasks.replace(',', '_')}" if args.tasks else ""
            out = Path("runs") / "eval" / f"{args.agent}-{protocol.name}{suffix}"
        for (task, setting), note in sorted(worklist.notes.items()):
            print(f"note: {task} {setting}: {note}", file=sys.stderr)
        print(
            f"{args.agent} on protocol {protocol.name} v{protocol.version} "
            f"({protocol.hash[:12]}): {len(worklist.items)} episodes, backend {args.backend} "
            f"x{args.workers}, out {out}",
            file=sys.stderr,
        )
        with interrupt_on_signals() as caught:
            run = _evaluate_interruptibly(caught, out, worklist, evaluate, args)
    except _Interrupted as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    except (UnknownNameError, EvaluationError, ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    return _report(args, worklist, run, out)


class _Interrupted(Exception):
    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


def _evaluate_interruptibly(caught, out, worklist, evaluate, args):
    from vtbench.eval.records import read_records
    from vtbench.eval.runner import RECORDS_FILE

    try:
        return evaluate(
            worklist,
            args.agent,
            args.checkpoint,
            parse_key_values(args.agent_option, "--agent-option"),
            args.backend,
            args.workers,
            out,
            args.resume,
            args.overwrite,
            args.video,
            args.ray_address,
            args.limit,
            progress=not args.no_progress,
            reuse_envs=not args.fresh_envs,
        )
    except KeyboardInterrupt:
        signum = caught[0] if caught else signal.SIGINT
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, done = read_records(Path(out) / RECORDS_FILE)
        raise _Interrupted(
            f"interrupted by {signal.Signals(signum).name}: {len(done)} of "
            f"{len(worklist.items)} episode(s) are recorded in {Path(out) / RECORDS_FILE} (the "
            f"episodes still running were discarded); continue with --resume",
            128 + int(signum),
        ) from None


def _report(args, worklist, run, out) -> int:
    """Prints the tables; exit status 2 when any episode errored (its worker died twice)."""
    from vtbench.eval.runner import RECORDS_FILE
    from vtbench.eval.tables import (
        cell_table,
        error_note,
        metrics_markdown,
        wide_success_markdown,
    )

    cells = cell_table(run.records, worklist.columns, worklist.notes)
    print()
    print(wide_success_markdown({args.agent: cells}))
    print()
    if error_note(cells):
        print(error_note(cells))
        print()
    print(metrics_markdown(cells))
    print()
    state = (
        "complete"
        if run.complete
        else (
            f"incomplete: {len(run.records)}/{len(worklist.items)} episodes (continue with --resume)"
        )
    )
    print(f"{run.new_records} new episode(s), {state}; outputs in {out}")
    errored = int(cells["errors"].sum())
    if errored:
        return _error(
            f"{errored} episode(s) errored instead of running (see the `error` field of their "
            f"records in {Path(out) / RECORDS_FILE}); the table's cells say how many, and their "
            f"rates are not the agent's: fix the cause, then run again with --overwrite"
        )
    return 0


def cmd_list(args) -> int:
    what = LIST_WHAT if args.what == "all" else (args.what,)
    data = {w: _LISTERS[w]() for w in what}
    if args.json:
        print(json.dumps(data if args.what == "all" else data[args.what], indent=1, default=str))
        return 0
    from vtbench.eval.tables import markdown_table

    for w in what:
        header, rows = _TEXT[w](data[w])
        if len(what) > 1:
            print(f"## {w}\n")
        print(markdown_table(header, rows))
        print()
    return 0


def _list_envs():
    import vtbench
    from vtbench.eval.protocols import get_protocol

    paper = get_protocol("paper")
    return [
        {
            "env_id": cls.env_id(),
            "task": name,
            "max_episode_steps": cls.max_episode_steps,
            "objects": len(cls.objects),
            "eval_objects": len(cls.eval_objects),
            "settings": "".join(paper.settings_of(name)),
        }
        for name, cls in sorted(vtbench.TASKS.items(), key=lambda kv: kv[1].env_id())
    ]


def _list_objects():
    import vtbench

    return [
        {"task": name, "train": list(cls.train_objects), "eval": list(cls.eval_objects)}
        for name, cls in sorted(vtbench.TASKS.items())
    ]


def _list_sensors():
    from vtbench.sensors.specs import SENSORS

    return [
        {
            "sensor": s.name,
            "grid": f"{s.rows}x{s.cols}",
            "pitch_mm": s.pitch_m * 1e3,
            "rate_hz": s.rate_hz,
            "damage_limit": s.damage_limit,
        }
        for s in SENSORS.values()
    ]


def _list_agents():
    from vtbench.agents.registry import RESERVED, agent_entries

    entries = agent_entries(refresh=True)
    rows = [
        {"agent": n, "source": e.source, "description": e.description}
        for n, e in sorted(entries.items())
    ]
    rows += [
        {"agent": n, "source": "reserved (not installed yet)", "description": d}
        for n, d in RESERVED.items()
        if n not in entries
    ]
    return rows


def _list_protocols():
    from vtbench.eval.protocols import PROTOCOLS, build_work_list

    rows = []
    for name, p in PROTOCOLS.items():
        wl = build_work_list(p)
        rows.append(
            {
                "protocol": name,
                "version": p.version,
                "hash": p.hash,
                "episodes": len(wl.items),
                "tasks": ",".join(p.default_tasks),
                "not_installed": sorted({t for (t, _), n in wl.notes.items()}),
                "description": p.description,
            }
        )
    return rows


_LISTERS = {
    "envs": _list_envs,
    "objects": _list_objects,
    "sensors": _list_sensors,
    "agents": _list_agents,
    "protocols": _list_protocols,
}

_TEXT = {
    "envs": lambda d: (
        ["env id", "task", "max steps", "objects", "eval objects", "settings"],
        [
            [
                r["env_id"],
                r["task"],
                r["max_episode_steps"],
                r["objects"],
                r["eval_objects"],
                r["settings"] or "-",
            ]
            for r in d
        ],
    ),
    "objects": lambda d: (
        ["task", "training objects", "evaluation objects"],
        [[r["task"], ", ".join(r["train"]), ", ".join(r["eval"])] for r in d],
    ),
    "sensors": lambda d: (
        ["sensor", "grid", "pitch (mm)", "rate (Hz)", "damage limit"],
        [
            [
                r["sensor"],
                r["grid"],
                f"{r['pitch_mm']:g}",
                f"{r['rate_hz']:g}",
                f"{r['damage_limit']:g}",
            ]
            for r in d
        ],
    ),
    "agents": lambda d: (
        ["agent", "source", "description"],
        [[r["agent"], r["source"], r["description"]] for r in d],
    ),
    "protocols": lambda d: (
        [
            "protocol",
            "version",
            "hash",
            "episodes (installed tasks)",
            "default tasks",
            "not installed",
            "description",
        ],
        [
            [
                r["protocol"],
                r["version"],
                r["hash"][:16],
                r["episodes"],
                r["tasks"],
                ", ".join(r["not_installed"]) or "-",
                r["description"],
            ]
            for r in d
        ],
    ),
}


def _unreadable_results(paths) -> str | None:
    """Why the first of ``paths`` that is not a readable results file is not, or None.

    Only reads: a damaged file is named and left as it is, never rewritten."""
    for path in paths:
        path = Path(path)
        if path.is_dir():
            path = path / "results.json"
        try:
            doc = json.loads(path.read_bytes())
        except FileNotFoundError:
            return f"{path}: no such results file"
        except (ValueError, UnicodeDecodeError) as exc:
            return (
                f"{path} is not valid JSON ({exc}); it may be truncated or corrupted: restore "
                f"it (e.g. from git) or re-run the evaluation that made it; it was left as it is"
            )
        except OSError as exc:
            return f"{path} cannot be read: {exc}"
        if not isinstance(doc, dict) or doc.get("kind") != "vtbench-eval-results":
            kind = doc.get("kind") if isinstance(doc, dict) else type(doc).__name__
            return f"{path} is not a vtbench results file (kind={kind!r}); it was left as it is"
    return None


def cmd_leaderboard_render(args) -> int:
    from vtbench.eval.leaderboard import render, results_files

    bad = _unreadable_results(results_files(args.dir))
    if bad:
        return _error(bad)
    path = render(args.dir)
    print(f"wrote {path}")
    return 0


def cmd_leaderboard_check(args) -> int:
    from vtbench.eval.leaderboard import check, results_files

    bad = _unreadable_results(results_files(args.dir))
    if bad:
        return _error(bad)
    report = check(
        args.dir, args.backend, args.workers, args.ray_address, require_exact=args.require_exact
    )
    print(report.text())
    if report.ok:
        print(f"leaderboard check passed ({report.checked} results file(s))")
        return 0
    print(f"leaderboard check FAILED: {report.failures} difference(s)", file=sys.stderr)
    return 1


def cmd_leaderboard_add(args) -> int:
    from vtbench.eval.leaderboard import add_results, render

    bad = _unreadable_results([args.run])
    if bad:
        return _error(bad)
    try:
        if args.replace and not args.merge:
            return _error("--replace replaces families within a merge: give --merge too")
        dest = add_results(args.run, args.dir, merge=args.merge, replace=args.replace)
    except (ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    print(f"added {dest}")
    if not args.no_render:
        print(f"wrote {render(args.dir)}")
    return 0


def cmd_leaderboard_ladder(args) -> int:
    from vtbench.eval.compare import resolve_results
    from vtbench.eval.ladder import Rungs, ladder_markdown
    from vtbench.eval.leaderboard import load_results

    refs = [r for r in args.rungs.split(",") if r]
    if len(refs) != 4:
        return _error(f"--rungs needs four agents, got {len(refs)}: {args.rungs!r}")
    docs, names = {}, []
    for ref in refs:
        try:
            doc = load_results(resolve_results(ref, args.protocol, args.dir))
        except FileNotFoundError as exc:  # a rung not evaluated yet shows as "not run"
            print(f"note: {exc}", file=sys.stderr)
            names.append(ref)
            continue
        names.append(doc["agent"]["name"])
        docs[names[-1]] = doc
    try:
        expert = load_results(resolve_results("expert", args.protocol, args.dir))
    except FileNotFoundError:
        expert = None
    text = ladder_markdown(docs, Rungs(*names), expert)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


def cmd_leaderboard_recovery(args) -> int:
    from vtbench.eval.compare import resolve_results
    from vtbench.eval.leaderboard import load_results
    from vtbench.eval.recovery import recovery_markdown

    try:
        docs = [load_results(resolve_results(r, args.protocol, args.dir)) for r in args.agents]
        text = recovery_markdown(docs)
    except (ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    print(text, end="")
    if args.out:
        Path(args.out).write_text(text)
    return 0


def cmd_leaderboard_compare(args) -> int:
    from vtbench.eval.compare import comparison, comparison_markdown, resolve_results
    from vtbench.eval.leaderboard import load_results

    try:
        docs = [load_results(resolve_results(r, args.protocol, args.dir)) for r in (args.a, args.b)]
        result = comparison(*docs, alpha=args.alpha)
    except (ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    print(json.dumps(result, indent=2) if args.json else comparison_markdown(result))
    return 0
