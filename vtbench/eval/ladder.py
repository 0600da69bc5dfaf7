"""The ladder: where a learned policy's gap to the expert lies, family by family.

Four rungs share one learning core and differ in one input each: a state rung reads the task's
observable object state (what a perfect camera would measure) in place of the wrist image, and
each pathway comes with and without touch. Paired on the same protocol seeds, they separate
three limits:

* **imitating the expert**: even with the object's state given, the best state rung solves less
  than half of the family's episodes (:data:`IMITATION_FLOOR`): the demonstrations, not
  perception, are what the policy cannot reproduce;
* **perceiving the object**: the image rung of a pathway is significantly worse than its state
  rung (exact McNemar on the paired episodes at 0.05): the image pathway loses the object;
* **using touch**: within a pathway, the rung with touch is significantly better ("touch
  helps") or worse ("touch misleads") than the one without.

:func:`ladder_markdown` writes, per family, each rung's paper cells (successes / episodes), its
most frequent failure reasons, training steps and time (from the results' provenance), and the
verdicts. Rungs are given as (state, image) pairs per touch setting, by agent name, so the
table is not tied to particular agents.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

from vtbench.eval.compare import ALPHA, mcnemar_exact
from vtbench.eval.protocols import FAMILIES
from vtbench.eval.tables import column_name

IMITATION_FLOOR = 0.5


@dataclass(frozen=True)
class Rungs:
    """Agent names of the four rungs (no touch / touch, state / image)."""

    state: str
    state_touch: str
    image: str
    image_touch: str

    @property
    def names(self) -> tuple[str, str, str, str]:
        return (self.state, self.state_touch, self.image, self.image_touch)


def _family_records(doc: dict[str, Any], family: str) -> dict[str, dict[str, Any]]:
    return {r["key"]: r for r in doc["records"] if r["task"] == family}


def paired_counts(a: dict[str, dict], b: dict[str, dict]) -> tuple[int, int, int, float]:
    """(episodes paired, only a solved, only b solved, exact McNemar p) over the shared keys."""
    keys = sorted(set(a) & set(b))
    only_a = sum(bool(a[k]["success"]) and not b[k]["success"] for k in keys)
    only_b = sum(bool(b[k]["success"]) and not a[k]["success"] for k in keys)
    return len(keys), only_a, only_b, mcnemar_exact(only_a, only_b)


def _compare(a: dict, b: dict, better: str, worse: str | None) -> list[str]:
    """``better`` / ``worse`` where ``a`` beats / loses to ``b`` significantly: over the family's
    paired episodes, and in any single cell whose own test disagrees with the pooled verdict
    (a cell can be hidden by the others)."""

    def verdict(x: dict, y: dict) -> str | None:
        n, only_a, only_b, p = paired_counts(x, y)
        if not n or p >= ALPHA:
            return None
        return better if only_a > only_b else worse

    pooled = verdict(a, b)
    out = [pooled] if pooled else []
    for cell in sorted({column_name(r["task"], r["setting"]) for r in a.values()}):
        pick = {k: r for k, r in a.items() if column_name(r["task"], r["setting"]) == cell}
        v = verdict(pick, {k: b[k] for k in pick if k in b})
        if v and v != pooled:
            out.append(f"{v} in {cell}")
    return out


def family_verdicts(recs: dict[str, dict[str, dict]], rungs: Rungs) -> list[str]:
    """The limits found in one family (see the module docstring), in words."""
    out = []
    states = [recs[n] for n in (rungs.state, rungs.state_touch) if recs.get(n)]
    if states:
        best = max(sum(r["success"] for r in s.values()) / len(s) for s in states)
        if best < IMITATION_FLOOR:
            out.append(f"imitating the expert (best state rung {best:.2f})")
    else:
        out.append("state rungs not run")
    for state, image, label in (
        (rungs.state, rungs.image, "without touch"),
        (rungs.state_touch, rungs.image_touch, "with touch"),
    ):
        if recs.get(state) and recs.get(image):
            for v in _compare(recs[state], recs[image], "perceiving the object", None):
                out.append(f"{v} ({label}: image rung below state rung)")
    for plain, touch, label in (
        (rungs.state, rungs.state_touch, "state"),
        (rungs.image, rungs.image_touch, "image"),
    ):
        if recs.get(plain) and recs.get(touch):
            for v in _compare(recs[touch], recs[plain], "touch helps", "touch misleads"):
                out.append(f"{v} ({label} pathway)")
    return out or ["no limit separated at 0.05"]


def _failures(records: dict[str, dict], top: int = 3) -> str:
    reasons = Counter(r.get("fail") or "time-out" for r in records.values() if not r["success"])
    return ", ".join(f"{k} {v}" for k, v in reasons.most_common(top)) or "-"


def _training(doc: dict[str, Any], family: str) -> str:
    t = (doc["agent"].get("training") or {}).get(family) or {}
    if not t.get("steps"):
        return "-"
    return f"{t['steps']:,} steps, {t['train_seconds'] / 60:.0f} min"


def ladder_markdown(docs: dict[str, dict[str, Any]], rungs: Rungs, expert: dict | None) -> str:
    """The ladder table (one section per family) from results documents keyed by agent name."""
    lines = [
        "| family | rung | cells | failures (of the failed episodes) | training |",
        "| --- | --- | --- | --- | --- |",
    ]
    verdicts = []
    for family in FAMILIES:
        recs = {n: _family_records(docs[n], family) for n in rungs.names if n in docs}
        if not any(recs.values()):
            continue
        for name in (*rungs.names, *(("expert",) if expert else ())):
            doc = expert if name == "expert" else docs.get(name)
            r = _family_records(doc, family) if doc else {}
            if not r:
                lines.append(f"| {family} | {name} | not run | | |")
                continue
            cells = Counter()
            wins = Counter()
            for rec in r.values():
                col = column_name(family, rec["setting"])
                cells[col] += 1
                wins[col] += bool(rec["success"])
            text = ", ".join(f"{c} {wins[c]}/{cells[c]}" for c in cells)
            train = "-" if name == "expert" else _training(doc, family)
            lines.append(f"| {family} | {name} | {text} | {_failures(r)} | {train} |")
        verdicts.append(f"- **{family}**: " + "; ".join(family_verdicts(recs, rungs)))
    return "\n".join([*lines, "", "Limits (exact McNemar on paired episodes, 0.05):", *verdicts])
