"""Regenerates the measured tables of the family READMEs from `vtbench evaluate` runs.

    python docs/readme_tables.py                 # every family
    python docs/readme_tables.py grasp wipe      # some families
    python docs/readme_tables.py wipe --render   # rewrite the tables from the finished runs only

A family is every registered task whose README has the generated section; its runs (``_runs``)
are the benchmark's ``paper`` protocol, read from the leaderboard's expert row
(``leaderboard/results/expert-paper.json``, made by ``vtbench evaluate --agent expert --protocol
paper``) for the families it ranks, so that their cells are the leaderboard's by construction,
and studies as env kwargs
(``--env``) or protocols defined as data (``docs/protocols/*.json``). Every study is one
``vtbench evaluate --agent expert`` command, written to ``runs/readme/<family>-<run>/``; the
tables between the README's ``<!-- readme-tables -->`` markers are rewritten from its
results.json, each under the command that produced it. Episodes are pure functions of their work
items, so ``--workers`` changes the wall time only. Exit status 1 when the leaderboard's expert
row lacks the family's episodes or their statistics (re-make it and ``vtbench leaderboard add``).
"""

from __future__ import annotations

import argparse
import collections
import json
import shlex
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

from vtbench.eval.protocols import PROTOCOLS, SETTING_TITLES
from vtbench.eval.tables import (
    deciles_markdown,
    markdown_table,
    stats_markdown,
    stats_table,
    wilson_interval,
)

ROOT = Path(__file__).resolve().parent.parent
BEGIN, END = "<!-- readme-tables -->", "<!-- /readme-tables -->"
LEADERBOARD = ROOT / "leaderboard" / "results" / "expert-paper.json"
P_EVERY_OBJECT = "docs/protocols/p-every-object.json"
PAPER = "paper"  # the run read from the leaderboard's expert row


@dataclass(frozen=True)
class Run:
    """One `vtbench evaluate --agent expert` run and the tables it feeds."""

    name: str
    title: str
    args: tuple[str, ...]
    tables: tuple[str, ...] = ("success", "stats")


def _runs(family: str, p: bool) -> tuple[Run, ...]:
    """The paper protocol (every table), P on every evaluation object where the family has P,
    the expert on the tacumi embodiment and with the two other sensors (2 trials per object)."""
    task = ("--tasks", family)
    runs = [
        Run(
            PAPER,
            "The benchmark's protocol",
            ("--protocol", "paper", *task),
            ("success", "stats", "deciles"),
        )
    ]
    if p:
        runs.append(
            Run(
                "p-every-object",
                "P on every evaluation object",
                ("--protocol", P_EVERY_OBJECT, *task),
            )
        )
    runs.append(
        Run(
            "tacumi",
            "Embodiment tacumi, O setting",
            ("--protocol", "paper", *task, "--settings", "O", "--env", "embodiment=tacumi"),
        )
    )
    # A protocol file for this family alone (docs/protocols/*.json) is one of its studies.
    for path in sorted((ROOT / "docs" / "protocols").glob("*.json")):
        proto = json.loads(path.read_text())
        if proto["default_tasks"] == [family]:
            args = ("--protocol", str(path.relative_to(ROOT)), *task)
            title = proto["description"][:1].upper() + proto["description"][1:]
            runs.append(Run(proto["name"], title, args))
    for sensor in ("gelsight_mini", "tac3d"):
        runs.append(
            Run(
                sensor,
                f"Sensor {sensor}, O setting, 2 trials per object",
                ("--protocol", "quick", *task, "--settings", "O", "--env", f"sensor={sensor}"),
                ("success",),
            )
        )
    return tuple(runs)


def families() -> dict[str, tuple[Run, ...]]:
    """Every registered task whose README has the generated section, with its runs."""
    from vtbench.core.registry import TASKS, discover_tasks

    if not TASKS:
        discover_tasks()
    paper = PROTOCOLS["paper"]
    out = {}
    for name in TASKS:
        readme = ROOT / "tasks" / name / "README.md"
        if readme.exists() and BEGIN in readme.read_text():
            out[name] = _runs(name, "P" in paper.settings_of(name))
    return out


def command(run: Run) -> str:
    return "vtbench evaluate --agent expert " + shlex.join(run.args)


def out_dir(family: str, run: Run) -> Path:
    return ROOT / "runs" / "readme" / f"{family}-{run.name}"


def evaluate(family: str, run: Run, workers: int) -> float:
    """Runs (from scratch) one evaluation; returns its wall time in seconds."""
    exe = Path(sys.executable).with_name("vtbench")
    cmd = [str(exe), "evaluate", "--agent", "expert", *run.args]
    cmd += ["--workers", str(workers), "--out", str(out_dir(family, run))]
    cmd += ["--overwrite", "--no-progress"]
    if workers > 1:
        cmd += ["--backend", "process"]
    print("$", shlex.join(cmd), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT)
    return time.perf_counter() - t0


# -- tables ----------------------------------------------------------------------------------------
def _wrap(text: str) -> str:
    return textwrap.fill(text, 100, break_long_words=False, break_on_hyphens=False)


def _success(rs: list[dict]) -> str:
    k, n = sum(bool(r["success"]) for r in rs), len(rs)
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.2f} [{lo:.2f}, {hi:.2f}]"


def _failures(rs: list[dict]) -> str:
    fails = collections.Counter(
        r["fail"] or ("timeout" if r["truncated"] else "") for r in rs if not r["success"]
    )
    return ", ".join(f"{f} {c}" for f, c in sorted(fails.items())) or "–"


def _groups(records: list[dict]) -> list[tuple[str, str, str]]:
    return list(dict.fromkeys((r["setting"], r["object"], r["variant"]) for r in records))


def success_markdown(records: list[dict]) -> str:
    by = collections.defaultdict(list)
    for r in records:
        by[(r["setting"], r["object"], r["variant"])].append(r)
    rows = []
    for g in _groups(records):
        rs = by[g]
        progress = sum(r["progress"] for r in rs) / len(rs)
        rows.append([*g, _success(rs), f"{progress:.2f}", _failures(rs)])
    for setting in dict.fromkeys(r["setting"] for r in records):
        rs = [r for r in records if r["setting"] == setting]
        rows.append([f"**{setting}**", "all", "", f"**{_success(rs)}**", "", _failures(rs)])
    header = ["setting", "object", "variant", "success [95% CI]", "mean progress", "failures"]
    return markdown_table(header, rows)


def render_run(family: str, run: Run, doc: dict) -> list[str]:
    records = doc["records"]
    lines = [f"### {run.title}", "", "```", command(run), "```", ""]
    if not doc.get("complete"):
        lines += ["(incomplete run)", ""]
    if "success" in run.tables:
        lines += [success_markdown(records), ""]
    if "stats" in run.tables:
        keys = ("setting", "object")
        groups = list(dict.fromkeys((r["setting"], r["object"]) for r in records))
        lines += [
            _wrap(
                "Per episode: the effective contact ratio (`info['contact']`, the task's "
                "interaction contact), the peak pad normal force (N) and the task's statistics "
                "(`Task.episode_stats`); mean / max over the episodes."
            ),
            "",
            stats_markdown(stats_table(records, groups, keys), keys),
            "",
        ]
    if "deciles" in run.tables:
        settings = [(s,) for s in dict.fromkeys(r["setting"] for r in records)]
        lines += [
            _wrap(
                "Contact area (`info['contact_area']`, fraction of the pad) over contact steps: "
                "share of the steps per decile."
            ),
            "",
            deciles_markdown(stats_table(records, settings, ("setting",)), ("setting",)),
            "",
        ]
    return lines


def from_leaderboard(family: str, run: Run) -> bool:
    """The paper run of a family the leaderboard ranks is read from its expert row; a family
    outside the paper's tasks (the probe) runs the command itself."""
    return run.name == PAPER and family in PROTOCOLS[PAPER].default_tasks


def leaderboard_paper_run(family: str) -> dict:
    """The family's episodes of the leaderboard's expert row, as a results document."""
    board = json.loads(LEADERBOARD.read_text())
    records = [r for r in board["records"] if r["task"] == family]
    if not records or any("contact_ratio" not in r for r in records):
        raise SystemExit(
            f"{LEADERBOARD} has no {family} episodes with per-episode statistics; re-make it "
            f"(vtbench evaluate --agent expert --protocol paper, then vtbench leaderboard add)"
        )
    return {"complete": board.get("complete", False), "records": records}


def render(family: str, runs: tuple[Run, ...]) -> list[str]:
    """Rewrites the family README's generated section."""
    lines = [
        BEGIN,
        "",
        _wrap(
            f"Generated by `python docs/readme_tables.py {family}` from the runs below (do not edit "
            "by hand). Settings: "
            + "; ".join(f"{s} {t}" for s, t in SETTING_TITLES.items())
            + ". Seeds derive from the protocol, task, setting, object and trial."
        ),
        "",
    ]
    for run in runs:
        if from_leaderboard(family, run):
            doc = leaderboard_paper_run(family)
            board = f"`leaderboard/{LEADERBOARD.parent.name}/{LEADERBOARD.name}`"
            lines += render_run(family, run, doc)
            lines += [
                _wrap(
                    f"These are the episodes of the leaderboard's expert row, {board} (the same "
                    "work items as the command above)."
                ),
                "",
            ]
            continue
        path = out_dir(family, run) / "results.json"
        if not path.exists():
            print(f"{family}/{run.name}: no results yet ({path}); left out", file=sys.stderr)
            continue
        lines += render_run(family, run, json.loads(path.read_text()))
    lines.append(END)
    readme = ROOT / "tasks" / family / "README.md"
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{readme} has no {BEGIN} ... {END} section to fill")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(head + "\n".join(lines) + tail)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("families", nargs="*", help="default: every task with a README section")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--runs", default=None, help="comma-separated run names (default: all)")
    parser.add_argument("--render", action="store_true", help="only rewrite the tables")
    args = parser.parse_args(argv)
    wanted = set(args.runs.split(",")) if args.runs else None
    known = families()
    for family in args.families or known:
        if family not in known:
            raise SystemExit(f"unknown family {family!r}; valid: {', '.join(known)}")
        if not args.render:
            total = 0.0
            for run in known[family]:
                if not from_leaderboard(family, run) and (wanted is None or run.name in wanted):
                    wall = evaluate(family, run, args.workers)
                    total += wall
                    print(f"{family}/{run.name}: {wall:.0f} s", flush=True)
            print(f"{family}: {total:.0f} s of evaluation", flush=True)
        render(family, known[family])
    return 0


if __name__ == "__main__":
    sys.exit(main())
