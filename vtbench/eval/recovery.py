"""Recovery after a perturbation: how often agents lose contact and how fast they restore it.

The P protocol displaces the object after contact. For every perturbed episode the runner
records the step of the first perturbation, whether the interaction contact broke after it
(``contact_broken``) and, if contact came back, the control steps from the perturbation to its
return (``recovery_steps``, 60 Hz by default). This module turns those records into the
recovery comparison the paper makes between a policy with a reflex and one without.

Per agent and P cell: the perturbed episodes, how many broke contact, how many recovered, the
median and range of the recovery steps, and the cell's successes. Paired against the first
agent, on the episodes where both broke contact and recovered: the median recovery of each and
how often each was the faster, with a two-sided sign test (the exact McNemar p-value is the same
binomial test on the two counts; ties are dropped). Episodes pair by their work-list key, as in
:mod:`vtbench.eval.compare`, which checks that the two runs share the protocol and seeds.

``vtbench leaderboard recovery A B [C ...] [--protocol paper] [--out FILE]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vtbench.eval.compare import mcnemar_exact, paired_cells
from vtbench.eval.tables import column_name, markdown_table


def perturbed_records(doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The episodes of ``doc`` in which a perturbation was applied, by work-list key."""
    return {r["key"]: r for r in doc["records"] if r.get("perturbation_step") is not None}


def _steps_text(values: list[int]) -> str:
    if not values:
        return "-"
    return f"{np.median(values):g} ({min(values)}-{max(values)})"


def agent_rows(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """Per perturbed cell of ``doc``: episodes, contact broken, recovered, recovery steps."""
    cells: dict[str, list[dict]] = {}
    for r in perturbed_records(doc).values():
        cells.setdefault(column_name(r["task"], r["setting"]), []).append(r)
    rows = []
    for column, rs in cells.items():
        broken = [r for r in rs if r.get("contact_broken")]
        steps = [int(r["recovery_steps"]) for r in broken if r.get("recovery_steps") is not None]
        rows.append(
            {
                "column": column,
                "agent": doc["agent"]["name"],
                "perturbed": len(rs),
                "successes": sum(bool(r["success"]) for r in rs),
                "contact_broken": len(broken),
                "recovered": len(steps),
                "recovery_steps": steps,
            }
        )
    return rows


def paired_recovery(doc_a: dict[str, Any], doc_b: dict[str, Any]) -> list[dict[str, Any]]:
    """Per perturbed cell, A against B on the episodes both broke contact in and recovered."""
    paired_cells(doc_a, doc_b)  # raises unless the two runs pair episode by episode
    a, b = perturbed_records(doc_a), perturbed_records(doc_b)
    cells: dict[str, list[tuple[int, int]]] = {}
    for key in sorted(set(a) & set(b)):
        ra, rb = a[key], b[key]
        column = column_name(ra["task"], ra["setting"])
        pairs = cells.setdefault(column, [])
        both = all(
            r.get("contact_broken") and r.get("recovery_steps") is not None for r in (ra, rb)
        )
        if both:
            pairs.append((int(ra["recovery_steps"]), int(rb["recovery_steps"])))
    out = []
    for column, pairs in cells.items():
        faster_a = sum(x < y for x, y in pairs)
        faster_b = sum(y < x for x, y in pairs)
        out.append(
            {
                "column": column,
                "a": doc_a["agent"]["name"],
                "b": doc_b["agent"]["name"],
                "pairs": len(pairs),
                "steps_a": [x for x, _ in pairs],
                "steps_b": [y for _, y in pairs],
                "faster_a": faster_a,
                "faster_b": faster_b,
                "p_value": mcnemar_exact(faster_a, faster_b),
            }
        )
    return out


def recovery_markdown(docs: list[dict[str, Any]]) -> str:
    """The per-agent table, then the first agent paired against each of the others."""
    if not docs:
        raise ValueError("no results to compare")
    if not any(perturbed_records(d) for d in docs):
        names = ", ".join(d["agent"]["name"] for d in docs)
        raise ValueError(f"no perturbed episodes in the results of {names}: run a P protocol")
    rows = [
        [
            r["column"],
            r["agent"],
            r["perturbed"],
            r["successes"],
            r["contact_broken"],
            r["recovered"],
            _steps_text(r["recovery_steps"]),
        ]
        for doc in docs
        for r in agent_rows(doc)
    ]
    rows.sort(key=lambda row: row[0])  # stable: agents keep their order within a cell
    header = ["cell", "agent", "perturbed", "successes", "contact broken", "recovered"]
    text = markdown_table([*header, "recovery steps, median (range)"], rows) + "\n"
    first = docs[0]
    for other in docs[1:]:
        a, b = first["agent"]["name"], other["agent"]["name"]
        paired = [
            [
                c["column"],
                c["pairs"],
                _steps_text(c["steps_a"]),
                _steps_text(c["steps_b"]),
                c["faster_a"],
                c["faster_b"],
                f"{c['p_value']:.3g}" if c["pairs"] else "-",
            ]
            for c in paired_recovery(first, other)
        ]
        head = ["cell", "both recovered", a, b, f"{a} faster", f"{b} faster", "p (sign test)"]
        text += f"\nPaired on the episodes both lost contact in, {a} against {b}:\n\n"
        text += markdown_table(head, paired) + "\n"
    return text
