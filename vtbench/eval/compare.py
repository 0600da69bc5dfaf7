"""Paired comparisons of two agents evaluated under the same protocol.

Every agent evaluated under a protocol runs the same work list: per episode key the same env,
object, seed and perturbation schedule. Two results files therefore pair episode by episode, and
whether agent A succeeds more often than agent B in a cell has an exact answer that uses the
pairing: McNemar's exact test. Only the discordant pairs carry information about the difference
(``only_a``: A succeeded and B failed; ``only_b``: the reverse). Under the null hypothesis that
the two agents are equally likely to be the one that succeeds on a discordant episode, ``only_a``
is Binomial(only_a + only_b, 1/2); the two-sided p-value is the probability of a split at least as
uneven. A paired test is far more sensitive than comparing two independent success rates when
both agents succeed on the same easy seeds.

``vtbench leaderboard compare A B [--protocol P]`` prints the per-cell counts and p-values as
Markdown (or JSON with ``--json``); :func:`not_worse_than_best` is what the rendered leaderboard
uses to mark, per cell, the agents that are not significantly worse than the cell's best agent.
No correction for multiple comparisons is applied: each cell is its own question.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from vtbench.eval.tables import column_name, markdown_table

ALPHA = 0.05


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value from the discordant pair counts (1.0 when there are none)."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"discordant counts must be non-negative, got {only_a}, {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2.0 * tail)


@dataclass(frozen=True)
class PairedCell:
    """Paired outcomes of agents A and B on the episodes of one (task, setting) cell both ran."""

    column: str
    task: str
    setting: str
    n: int
    both: int
    only_a: int
    only_b: int
    neither: int
    p_value: float

    @property
    def rate_a(self) -> float | None:
        return (self.both + self.only_a) / self.n if self.n else None

    @property
    def rate_b(self) -> float | None:
        return (self.both + self.only_b) / self.n if self.n else None

    def verdict(self, alpha: float = ALPHA) -> str:
        if self.n == 0:
            return "not paired"
        if self.p_value >= alpha:
            return "no significant difference"
        return "A better" if self.only_a > self.only_b else "B better"


def _agent_label(doc: dict[str, Any]) -> str:
    return doc["agent"]["name"]


def paired_cells(doc_a: dict[str, Any], doc_b: dict[str, Any]) -> list[PairedCell]:
    """Per-cell paired counts of two results documents of the same protocol.

    Episodes pair by their work-list key; a key whose seed differs between the two files, or a
    different protocol hash, means the runs are not paired and is an error. Cells follow the order
    of A's table, then any cell only B has.
    """
    pa, pb = doc_a["protocol"], doc_b["protocol"]
    if pa["hash"] != pb["hash"]:
        raise ValueError(
            f"{_agent_label(doc_a)} ran protocol {pa['name']!r} (hash {pa['hash'][:12]}) and "
            f"{_agent_label(doc_b)} ran {pb['name']!r} (hash {pb['hash'][:12]}): episodes pair "
            f"only under the same protocol version; re-run one of them"
        )
    a = {r["key"]: r for r in doc_a["records"]}
    b = {r["key"]: r for r in doc_b["records"]}
    common = sorted(set(a) & set(b))
    for key in common:
        if a[key]["seed"] != b[key]["seed"]:
            raise ValueError(
                f"episode {key} has seed {a[key]['seed']} for {_agent_label(doc_a)} and "
                f"{b[key]['seed']} for {_agent_label(doc_b)}: the runs are not paired"
            )
    order: list[tuple[str, str]] = []
    for doc in (doc_a, doc_b):
        for c in doc["table"]:
            if (c["task"], c["setting"]) not in order:
                order.append((c["task"], c["setting"]))
    counts = {cell: [0, 0, 0, 0] for cell in order}
    for key in common:
        cell = (a[key]["task"], a[key]["setting"])
        sa, sb = bool(a[key]["success"]), bool(b[key]["success"])
        slot = 0 if sa and sb else 1 if sa else 2 if sb else 3
        counts.setdefault(cell, [0, 0, 0, 0])[slot] += 1
    return [
        PairedCell(
            column=column_name(task, setting),
            task=task,
            setting=setting,
            n=sum(c),
            both=c[0],
            only_a=c[1],
            only_b=c[2],
            neither=c[3],
            p_value=mcnemar_exact(c[1], c[2]),
        )
        for (task, setting), c in counts.items()
    ]


def comparison(
    doc_a: dict[str, Any], doc_b: dict[str, Any], alpha: float = ALPHA
) -> dict[str, Any]:
    """The JSON form of :func:`paired_cells`, with the pooled counts over all paired episodes."""
    cells = paired_cells(doc_a, doc_b)
    pooled = [sum(getattr(c, f) for c in cells) for f in ("both", "only_a", "only_b", "neither")]
    return {
        "kind": "vtbench-paired-comparison",
        "protocol": {k: doc_a["protocol"][k] for k in ("name", "version", "hash")},
        "a": _agent_label(doc_a),
        "b": _agent_label(doc_b),
        "test": "two-sided exact McNemar on the discordant pairs",
        "alpha": alpha,
        "cells": [
            {**asdict(c), "rate_a": c.rate_a, "rate_b": c.rate_b, "verdict": c.verdict(alpha)}
            for c in cells
        ],
        "all": {
            "n": sum(pooled),
            "both": pooled[0],
            "only_a": pooled[1],
            "only_b": pooled[2],
            "neither": pooled[3],
            "p_value": mcnemar_exact(pooled[1], pooled[2]),
        },
    }


def comparison_markdown(result: dict[str, Any]) -> str:
    a, b = result["a"], result["b"]

    def rate(v):
        return "-" if v is None else f"{v:.2f}"

    rows = [
        [
            c["column"],
            c["n"],
            rate(c["rate_a"]),
            rate(c["rate_b"]),
            c["both"],
            c["only_a"],
            c["only_b"],
            c["neither"],
            f"{c['p_value']:.3g}" if c["n"] else "-",
            c["verdict"],
        ]
        for c in result["cells"]
    ]
    t = result["all"]
    pooled = [t["both"], t["only_a"], t["only_b"], t["neither"], f"{t['p_value']:.3g}"]
    rows.append(["all paired", t["n"], "", "", *pooled, ""])
    header = ["cell", "paired", a, b, "both", f"only {a}", f"only {b}", "neither", "p", "verdict"]
    proto = result["protocol"]
    return (
        f"Paired comparison of A = {a} and B = {b} on protocol `{proto['name']}` "
        f"v{proto['version']} ({result['test']}, alpha {result['alpha']}).\n\n"
        + markdown_table(header, rows)
        + "\n"
    )


def not_worse_than_best(docs: list[dict[str, Any]], alpha: float = ALPHA) -> dict[str, set[str]]:
    """Per column, the agents not significantly worse than the column's best agent.

    The best agents of a column are those with its highest success rate; another agent is kept
    when, paired with every best agent, the exact McNemar test does not find it worse at
    ``alpha``. Columns that fewer than two agents ran are left out (nothing to compare).
    """
    rates: dict[str, dict[str, float]] = {}
    for doc in docs:
        for c in doc["table"]:
            if c.get("n"):
                rates.setdefault(c["column"], {})[_agent_label(doc)] = c["success_rate"]
    by_name = {_agent_label(d): d for d in docs}
    pairs: dict[tuple[str, str], dict[str, PairedCell]] = {}
    out: dict[str, set[str]] = {}
    for column, per_agent in rates.items():
        if len(per_agent) < 2:
            continue
        top = max(per_agent.values())
        best = [name for name, r in per_agent.items() if r == top]
        kept = set(best)
        for name in per_agent:
            if name in kept:
                continue
            worse = False
            for leader in best:
                if (name, leader) not in pairs:
                    cells = paired_cells(by_name[name], by_name[leader])
                    pairs[(name, leader)] = {c.column: c for c in cells}
                cell = pairs[(name, leader)].get(column)
                if cell is not None and cell.p_value < alpha and cell.only_b > cell.only_a:
                    worse = True
            if not worse:
                kept.add(name)
        out[column] = kept
    return out


def resolve_results(ref: str, protocol: str, directory: str | Path | None = None) -> Path:
    """A results file from a path (file or run directory) or a committed agent name."""
    from vtbench.eval.leaderboard import RESULTS_SUBDIR, default_dir

    path = Path(ref)
    if path.is_file() or (path / "results.json").is_file():
        return path  # a folder without results (e.g. the repo's omnivta/) is not a run directory
    committed = Path(directory or default_dir()) / RESULTS_SUBDIR / f"{ref}-{protocol}.json"
    if committed.exists():
        return committed
    raise FileNotFoundError(
        f"{ref!r} is neither a results file nor a run directory, and no {committed} is "
        f"committed; evaluate it first (vtbench evaluate --agent {ref} --protocol {protocol}) "
        f"or pass the path of its results.json"
    )
