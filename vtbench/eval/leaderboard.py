"""The leaderboard: committed results files, the rendered README, and the CI regression check.

``leaderboard/results/<agent>-<protocol>.json`` holds one evaluation (records, table, provenance),
added with ``vtbench leaderboard add RUN_DIR``. ``vtbench leaderboard render`` writes
``leaderboard/README.md`` with one table per protocol in the paper's layout.

``vtbench leaderboard check`` re-runs, for every committed ``ci`` results file, exactly its work
list and compares with what was committed:

- the committed table must agree with the committed records, and the ``ci`` protocol (its hash) and
  the work list (keys, seeds, kwargs, perturbations) must be what they were;
- where the run is bit-reproducible (same MuJoCo and numpy versions, CPU flags and architecture as
  recorded in the provenance), every per-episode outcome and every table number must be identical;
- where it is not, each cell's success count must lie inside a binomial tolerance (the central 95%
  range of Binomial(n, p) with p estimated from the committed count), and the report says so. The
  tolerance is for users on other machines; ``require_exact`` (``--require-exact``, which the
  project's CI passes) fails instead, so a regression cannot hide behind a version drift.

Any difference fails (exit code 1) with a readable diff.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vtbench.eval.compare import not_worse_than_best
from vtbench.eval.protocols import (
    PAPER_COLUMNS,
    PROTOCOLS,
    WorkItem,
    build_work_list,
    get_protocol,
)
from vtbench.eval.records import OUTCOME_FIELDS
from vtbench.eval.tables import (
    CELL_COLUMNS,
    cell_table,
    cells_frame,
    column_name,
    markdown_table,
    success_text,
    table_records,
)

RESULTS_SUBDIR = "results"
CHECK_PROTOCOL = "ci"
# Every per-cell number of the table (not the cell's identity columns) is compared.
TABLE_FIELDS = tuple(c for c in CELL_COLUMNS if c not in ("column", "task", "setting"))

# The paper's real-robot success rates (its results table), shown for reference only.
PAPER_REFERENCE: dict[str, tuple[float, ...]] = {
    "DP": (0.12, 0.05, 0, 0.06, 0, 0, 0.28, 0.10, 0, 0.10, 0, 0.05, 0.20, 0, 0),
    "DP+tactile": (
        0.36,
        0.28,
        0,
        0.32,
        0.20,
        0.08,
        0.33,
        0.15,
        0.13,
        0.30,
        0.10,
        0.10,
        0.48,
        0.25,
        0.15,
    ),
    "KineDex": (
        0.40,
        0.25,
        0,
        0.24,
        0.13,
        0.05,
        0.38,
        0.30,
        0.20,
        0.30,
        0.15,
        0.15,
        0.65,
        0.30,
        0.20,
    ),
    "ForceMimic": (0.33, 0.20, 0, 0.27, 0.18, 0, 0.50, 0.25, 0.05, 0.35, 0.15, 0.10, 0.60, 0.10, 0),
    "RDP": (
        0.50,
        0.38,
        0.42,
        0.48,
        0.36,
        0.45,
        0.65,
        0.50,
        0.43,
        0.60,
        0.50,
        0.35,
        0.88,
        0.50,
        0.50,
    ),
    "OmniVTA w/o RLTC": (
        0.66,
        0.40,
        0.25,
        0.40,
        0.30,
        0.20,
        0.50,
        0.50,
        0.20,
        0.40,
        0.35,
        0.20,
        0.70,
        0.40,
        0.30,
    ),
    "OmniVTA": (
        0.80,
        0.58,
        0.60,
        0.55,
        0.48,
        0.63,
        0.85,
        0.83,
        0.60,
        0.60,
        0.50,
        0.40,
        0.90,
        0.65,
        0.65,
    ),
}


def default_dir() -> Path:
    """``leaderboard/`` of the checkout vtbench is imported from, else of the working directory."""
    import vtbench

    repo = Path(vtbench.__file__).resolve().parents[1] / "leaderboard"
    return repo if repo.is_dir() else Path.cwd() / "leaderboard"


def results_files(directory: str | Path | None = None) -> list[Path]:
    d = Path(directory or default_dir()) / RESULTS_SUBDIR
    return sorted(d.glob("*.json")) if d.is_dir() else []


def load_results(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    doc = json.loads(path.read_text())
    if doc.get("kind") != "vtbench-eval-results":
        raise ValueError(f"{path} is not a vtbench results file (kind={doc.get('kind')!r})")
    return doc


def results_name(doc: dict[str, Any]) -> str:
    return f"{doc['agent']['name']}-{doc['protocol']['name']}.json"


def add_results(
    source: str | Path, directory: str | Path | None = None, merge: bool = False, replace=False
) -> Path:
    """Copies a run's results.json into ``<dir>/results/<agent>-<protocol>.json``.

    ``merge``: add the run's episodes to the committed file of the same agent and protocol
    instead of replacing it (:func:`merge_results`), so that a learned agent's paper row can be
    assembled family by family as its checkpoints are trained; with ``replace`` the run's
    families replace the committed ones."""
    src = Path(source)
    if src.is_dir():
        src = src / "results.json"
    doc = load_results(src)
    if not doc.get("complete"):
        raise ValueError(
            f"{src} is an incomplete run ({doc.get('episodes')} episodes); resume it "
            f"first (vtbench evaluate ... --resume)"
        )
    dest = Path(directory or default_dir()) / RESULTS_SUBDIR / results_name(doc)
    dest.parent.mkdir(parents=True, exist_ok=True)
    if merge and dest.exists():
        from vtbench.eval.records import dumps

        merged = merge_results(load_results(dest), doc, replace=replace)
        dest.write_text(json.dumps(json.loads(dumps(merged)), indent=1, sort_keys=True))
    else:
        shutil.copyfile(src, dest)
    return dest


def _part(doc: dict[str, Any]) -> dict[str, Any]:
    p = doc["provenance"]
    return {
        "tasks": list(doc["work_list"]["tasks"]),
        "episodes": doc["episodes"],
        "git_commit": p.get("git_commit"),
        "checkpoint_sha256": doc["agent"].get("checkpoint_sha256"),
    }


def merge_results(
    base: dict[str, Any], add: dict[str, Any], replace: bool = False
) -> dict[str, Any]:
    """One results document from two runs of the same agent and protocol on other tasks.

    An episode is a function of its work item and the model of its family, so runs of the
    same checkpoints on different families join into one row: the agent (name, options,
    checkpoint), the protocol hash and the work-list overrides must agree, and every family both
    runs evaluated must come from the same checkpoint file (its sha256 in ``agent.training``);
    the merged ``agent.training`` names each family's model from the run that evaluated it. An
    episode in both must be the same episode. The merged file lists its parts (tasks, episodes,
    commit, checkpoint-folder hash) under ``merged_from``; its table is recomputed from the
    records over the union of the tasks.

    ``replace``: the families ``add`` evaluated replace those of ``base`` (their episodes and
    models), for a family re-run after its model, its expert or its env changed; the families
    only ``base`` ran are kept as they are.
    """
    from vtbench.eval.runner import results_document

    a, b = base["agent"], add["agent"]
    for field_name in ("name", "options", "checkpoint"):
        if a.get(field_name) != b.get(field_name):
            raise ValueError(
                f"cannot merge runs of different agents: {field_name} {a.get(field_name)!r} vs "
                f"{b.get(field_name)!r}"
            )
    if base["protocol"]["hash"] != add["protocol"]["hash"]:
        raise ValueError("cannot merge runs of different protocol versions; re-run one of them")
    if base["work_list"]["overrides"] != add["work_list"]["overrides"]:
        raise ValueError(
            f"cannot merge runs with different overrides ({base['work_list']['overrides']} vs "
            f"{add['work_list']['overrides']})"
        )
    if replace:
        ran = set(add["work_list"]["tasks"])
        kept = [r for r in base["records"] if r["task"] not in ran]
        parts = []
        for p in base.get("merged_from", [_part(base)]):
            tasks = [t for t in p["tasks"] if t not in ran]
            if tasks:  # the parts hold disjoint families: recount each one's episodes
                n = sum(r["task"] in tasks for r in kept)
                parts.append({**p, "tasks": tasks, "episodes": n})
        base = {
            **base,
            "records": kept,
            "work_list": {
                **base["work_list"],
                "tasks": [t for t in base["work_list"]["tasks"] if t not in ran],
            },
            "merged_from": parts,
        }
    # A family's model matters where a run evaluated it: the merged file names, per family, the
    # checkpoint of the run that holds its episodes (one family re-trained and re-run joins the
    # others' committed episodes; a folder's other files may have changed in between).
    ran_a, ran_b = set(base["work_list"]["tasks"]), set(add["work_list"]["tasks"])
    train_a, train_b = a.get("training") or {}, b.get("training") or {}
    training = {}
    for fam in sorted({*train_a, *train_b}):
        ta, tb = train_a.get(fam), train_b.get(fam)
        if fam in ran_a and fam in ran_b and (ta or {}).get("sha256") != (tb or {}).get("sha256"):
            raise ValueError(
                f"family {fam!r} was run with checkpoint {str((ta or {}).get('sha256'))[:12]} "
                f"in one file and {str((tb or {}).get('sha256'))[:12]} in the other: its "
                f"episodes are of another model; re-run that family alone and add it without "
                f"--merge"
            )
        training[fam] = ta if fam in ran_a and fam not in ran_b else (tb or ta)
    records = {r["key"]: r for r in base["records"]}
    for r in add["records"]:
        old = records.get(r["key"])
        if old is not None and episode_diff(old, r):
            raise ValueError(f"episode {r['key']} differs between the two runs")
        records.setdefault(r["key"], r)
    proto = get_protocol(base["protocol"]["name"])
    if proto.hash != base["protocol"]["hash"]:
        raise ValueError(f"protocol {proto.name!r} changed since these runs; re-run them")
    tasks = [
        t for t in proto.tasks if t in {*base["work_list"]["tasks"], *add["work_list"]["tasks"]}
    ]
    settings = [
        s
        for s in proto.settings
        if s in {*base["work_list"]["settings"], *add["work_list"]["settings"]}
    ]
    worklist = build_work_list(proto, tasks, settings, base["work_list"]["overrides"])
    unknown = sorted(set(records) - {i.key for i in worklist.items})
    if unknown:
        raise ValueError(f"episodes not in the merged work list: {unknown[:3]}")
    header = {
        "agent": {**b, "training": training},
        "protocol": add["protocol"],
        "work_list": worklist.describe(),
        "provenance": add["provenance"],
    }
    ordered = [records[i.key] for i in worklist.items if i.key in records]
    doc = results_document(header, ordered, worklist)
    doc["merged_from"] = base.get("merged_from", [_part(base)]) + add.get(
        "merged_from", [_part(add)]
    )
    return doc


# -- render ----------------------------------------------------------------------------------------
def _columns_for(protocol: str, docs: list[dict]) -> list[str]:
    cols = []
    if protocol in PROTOCOLS:
        proto = PROTOCOLS[protocol]
        cols = [column_name(t, s) for t, s in PAPER_COLUMNS if s in proto.settings_of(t)]
    for doc in docs:
        cols += [c["column"] for c in doc["table"] if c["column"] not in cols]
    return cols


PRIVILEGED_MARK = "(ref.)"


def is_privileged(doc: dict[str, Any]) -> bool:
    """Whether a result's agent read the privileged state: it asked the env for it."""
    return bool((doc["agent"].get("env_kwargs") or {}).get("privileged"))


def render(directory: str | Path | None = None) -> Path:
    """Writes ``<dir>/README.md`` from the committed results files."""
    d = Path(directory or default_dir())
    docs = [load_results(p) for p in results_files(d)]
    by_protocol: dict[str, list[dict]] = {}
    for doc in docs:
        by_protocol.setdefault(doc["protocol"]["name"], []).append(doc)
    order = [p for p in PROTOCOLS if p in by_protocol] + sorted(
        p for p in by_protocol if p not in PROTOCOLS
    )
    lines = [
        "# vtbench leaderboard",
        "",
        "Success rates per task and evaluation setting (O: object diversity, G: generalisation, "
        "P: perturbation robustness) in the layout of the OmniVTA paper's results table; each cell "
        "is the rate, its Wilson 95% interval and (successes/episodes). Generated by "
        "`vtbench leaderboard render` from `results/*.json`; do not edit by hand.",
        "",
        "Add a run with `vtbench evaluate --agent NAME --protocol P --out DIR` then "
        "`vtbench leaderboard add DIR` and `vtbench leaderboard render`. CI runs "
        "`vtbench leaderboard check --require-exact`, which re-runs every committed `ci` result "
        "and compares it bit-exactly.",
        "",
        "In a column that two or more agents ran, **bold** marks the agents not significantly "
        "worse than the column's best (two-sided exact McNemar test at 0.05 on the episodes "
        "both ran, which share seeds; `vtbench leaderboard compare A B` prints the paired "
        "counts).",
        "",
        f"{PRIVILEGED_MARK} marks a privileged reference: an agent that reads the task's "
        "privileged state, which no real robot has (the scripted expert, or a state-oracle "
        "policy that reads the object's pose and geometry in place of the image). References "
        "are shown beside the methods but take no part in the bold comparison.",
        "",
    ]
    if not order:
        lines += ["No results have been committed yet.", ""]
    for name in order:
        group = sorted(by_protocol[name], key=lambda doc: doc["agent"]["name"])
        proto = group[0]["protocol"]
        cols = _columns_for(name, group)
        lines += [
            f"## Protocol `{name}` v{proto['version']}",
            "",
            f"Protocol hash `{proto['hash']}`. {proto.get('description', '')}",
            "",
        ]
        marked = not_worse_than_best([doc for doc in group if not is_privileged(doc)])
        body = []
        for doc in group:
            cells = {c["column"]: c for c in doc["table"]}
            name = doc["agent"]["name"]
            row = [f"{name} {PRIVILEGED_MARK}" if is_privileged(doc) else name]
            for col in cols:
                c = cells.get(col)
                text = success_text(c) if c is not None else "not run"
                row.append(f"**{text}**" if name in marked.get(col, ()) else text)
            body.append(row)
        lines += [markdown_table(["Method / setting", *cols], body), ""]
        lines += [
            "| Method | episodes | complete | git commit | MuJoCo | CPU | checkpoint |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for doc in group:
            p = doc["provenance"]
            lines.append(
                f"| {doc['agent']['name']} | {doc['episodes']} | {doc['complete']} | "
                f"`{str(p.get('git_commit'))[:12]}` | {p.get('mujoco')} | {p.get('cpu_model')} | "
                f"`{str(p.get('checkpoint_sha256'))[:12]}` |"
            )
        lines.append("")
    cols = [column_name(t, s) for t, s in PAPER_COLUMNS]
    lines += [
        "## Reference: the paper's real-robot results",
        "",
        "Success rates reported in the OmniVTA paper (real robot, 10 trials per object). "
        "They are not simulation results and are shown for the layout and orders of "
        "magnitude only.",
        "",
        markdown_table(
            ["Method / setting", *cols],
            [[m, *(f"{v:.2f}" for v in vals)] for m, vals in PAPER_REFERENCE.items()],
        ),
        "",
    ]
    out = d / "README.md"
    d.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    return out


# -- check -----------------------------------------------------------------------------------------
@dataclass
class CheckReport:
    lines: list[str] = field(default_factory=list)
    failures: int = 0
    checked: int = 0

    @property
    def ok(self) -> bool:
        return self.failures == 0

    def fail(self, text: str) -> None:
        self.failures += 1
        self.lines.append(f"FAIL {text}")

    def info(self, text: str) -> None:
        self.lines.append(text)

    def text(self) -> str:
        return "\n".join(self.lines)


def binomial_acceptance(successes: int, n: int, alpha: float = 0.05) -> tuple[int, int]:
    """Central (1 - alpha) range of Binomial(n, p), p = (successes + 0.5) / (n + 1)."""
    if n <= 0:
        return 0, 0
    p = (successes + 0.5) / (n + 1)
    pmf = [math.comb(n, k) * p**k * (1 - p) ** (n - k) for k in range(n + 1)]
    cdf, acc = [], 0.0
    for v in pmf:
        acc += v
        cdf.append(acc)
    lo = next(k for k in range(n + 1) if cdf[k] > alpha / 2)
    hi = next((k for k in range(n + 1) if cdf[k] >= 1 - alpha / 2), n)
    return lo, hi


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return True
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else repr(v)


def episode_diff(committed: dict, now: dict) -> list[str]:
    return [
        f"{k}: committed {_fmt(committed.get(k))}, now {_fmt(now.get(k))}"
        for k in OUTCOME_FIELDS
        if not _same(committed.get(k), now.get(k))
    ]


def table_diff(committed: list[dict], now: list[dict]) -> list[str]:
    out = []
    a = {c["column"]: c for c in committed}
    b = {c["column"]: c for c in now}
    for col in sorted(set(a) | set(b)):
        if col not in a or col not in b:
            out.append(f"cell {col}: {'missing in committed' if col not in a else 'missing now'}")
            continue
        diffs = [
            f"{k}: committed {_fmt(a[col].get(k))}, now {_fmt(b[col].get(k))}"
            for k in TABLE_FIELDS
            if not _same(a[col].get(k), b[col].get(k))
        ]
        if diffs:
            out.append(f"cell {col}: " + "; ".join(diffs))
    return out


def _checkpoint_now(agent: dict[str, Any]) -> tuple[str, str | None]:
    """(where, sha256) of the checkpoint a recorded agent would run now: the recorded file, or
    the agent's own committed checkpoints when none was given."""
    from vtbench.agents.registry import checkpoint_hash, make_agent

    if agent.get("checkpoint") is not None:
        return agent["checkpoint"], checkpoint_hash(agent["checkpoint"])
    obj = make_agent(agent["name"], None, **dict(agent.get("options") or {}))
    default = getattr(obj, "default_checkpoint", None)
    where = f"of agent {agent['name']!r} (its committed checkpoints)"
    return where, checkpoint_hash(default) if default is not None else None


def check(
    directory: str | Path | None = None,
    backend: str = "local",
    workers: int = 1,
    ray_address: str | None = None,
    files: list[Path] | None = None,
    require_exact: bool = False,
) -> CheckReport:
    """Re-runs every committed ``ci`` results file and compares; see the module docstring."""
    from vtbench.eval.provenance import provenance, reproducibility_differences
    from vtbench.eval.runner import AgentRef, run_items

    report = CheckReport()
    paths = files if files is not None else results_files(directory)
    docs = []
    for path in paths:
        try:
            doc = load_results(path)
        except (ValueError, json.JSONDecodeError) as exc:
            report.fail(f"{path.name}: unreadable results file: {exc}")
            continue
        if doc["protocol"]["name"] == CHECK_PROTOCOL:
            docs.append((path, doc))
    if not docs:
        report.info(
            f"no committed {CHECK_PROTOCOL!r} results under "
            f"{Path(directory or default_dir()) / RESULTS_SUBDIR}; nothing to check"
        )
        return report
    proto = get_protocol(CHECK_PROTOCOL)
    for path, doc in docs:
        name = path.name
        report.checked += 1
        agent = doc["agent"]
        if doc["protocol"]["hash"] != proto.hash:
            report.fail(
                f"{name}: the {CHECK_PROTOCOL!r} protocol changed since these results were "
                f"committed (hash {doc['protocol']['hash'][:12]} -> {proto.hash[:12]}); "
                f"re-run and commit them"
            )
            continue
        if agent.get("checkpoint_sha256") is not None:
            try:
                where, h = _checkpoint_now(agent)
            except (FileNotFoundError, ValueError) as exc:
                report.fail(f"{name}: {exc}")
                continue
            if h != agent.get("checkpoint_sha256"):
                report.fail(
                    f"{name}: checkpoint {where} changed (sha256 "
                    f"{str(agent.get('checkpoint_sha256'))[:12]} -> {str(h)[:12]}); re-run and "
                    f"commit the results of the new checkpoint"
                )
                continue
        wl_info = doc["work_list"]
        worklist = build_work_list(
            CHECK_PROTOCOL,
            tasks=wl_info["tasks"],
            settings=wl_info["settings"],
            overrides=wl_info["overrides"],
        )
        committed = {r["key"]: r for r in doc["records"]}
        current = {i.key: i for i in worklist.items}
        problems = []
        for key in sorted(set(committed) - set(current)):
            problems.append(f"{key}: committed, but no longer in the work list")
        for key in sorted(set(current) - set(committed)):
            problems.append(f"{key}: in the work list, but not in the committed results")
        for key in sorted(set(current) & set(committed)):
            old = WorkItem.from_dict(committed[key])
            if old != current[key]:
                problems.append(f"{key}: work item changed (seed/kwargs/perturbations)")
        if problems:
            report.fail(
                f"{name}: the work list differs from the committed one:\n  " + "\n  ".join(problems)
            )
            continue
        # The committed table must say what its own records say.
        recomputed = table_records(
            cell_table(list(committed.values()), worklist.columns, worklist.notes)
        )
        inner = table_diff(doc["table"], recomputed)
        if inner:
            report.fail(
                f"{name}: the committed table disagrees with its committed records "
                f"(fix or regenerate the file):\n  " + "\n  ".join(inner)
            )
            continue
        ref = AgentRef(agent["name"], agent.get("checkpoint"), dict(agent.get("options") or {}))
        now_records = {
            r["key"]: r for r, _ in run_items(worklist.items, ref, backend, workers, ray_address)
        }
        now_table = table_records(
            cell_table(list(now_records.values()), worklist.columns, worklist.notes)
        )
        here = provenance()
        differences = reproducibility_differences(doc["provenance"], here)
        episode_lines = []
        for key in sorted(current):
            d = episode_diff(committed[key], now_records[key])
            if d:
                episode_lines.append(f"{key}: " + "; ".join(d))
        if not differences:
            report.info(
                f"{name}: bit-reproducible setting (same library versions and CPU instruction "
                f"sets): "
                f"comparing {len(current)} episodes exactly"
            )
            if episode_lines:
                report.fail(
                    f"{name}: {len(episode_lines)} episode(s) differ from the committed "
                    f"results:\n  " + "\n  ".join(episode_lines)
                )
            tdiff = table_diff(doc["table"], now_table)
            if tdiff:
                report.fail(
                    f"{name}: the table differs from the committed one:\n  " + "\n  ".join(tdiff)
                )
            if not episode_lines and not tdiff:
                report.info(f"ok   {name}: {len(current)} episodes identical")
            continue
        if require_exact:
            report.fail(
                f"{name}: cannot compare bit-exactly here ({'; '.join(differences)}). Install "
                f"with the repository's constraints (pip install -c constraints.txt -e .) on a "
                f"CPU with the recorded instruction sets, or re-make the committed results on "
                f"this machine (vtbench evaluate ... then vtbench leaderboard add)"
            )
            continue
        report.info(
            f"{name}: not bit-reproducible here ({'; '.join(differences)}); using a "
            f"binomial tolerance on each cell's success count (central 95% range)"
        )
        committed_cells = {c["column"]: c for c in doc["table"]}
        bad = []
        for cell in now_table:
            old = committed_cells.get(cell["column"])
            if old is None or old["n"] != cell["n"]:
                bad.append(
                    f"cell {cell['column']}: episodes committed "
                    f"{None if old is None else old['n']}, now {cell['n']}"
                )
                continue
            lo, hi = binomial_acceptance(int(old["successes"]), int(old["n"]))
            if not lo <= cell["successes"] <= hi:
                bad.append(
                    f"cell {cell['column']}: successes {cell['successes']}/{cell['n']} "
                    f"outside [{lo}, {hi}] around the committed "
                    f"{old['successes']}/{old['n']}"
                )
        if episode_lines:
            report.info(f"  ({len(episode_lines)} episode(s) differ, expected off this machine)")
        if bad:
            report.fail(f"{name}: success counts outside the tolerance:\n  " + "\n  ".join(bad))
        else:
            report.info(f"ok   {name}: every cell within the binomial tolerance")
    return report


__all__ = ["CheckReport", "add_results", "binomial_acceptance", "cells_frame", "check", "render"]
