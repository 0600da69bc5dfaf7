"""Tables from episode records: the success table (Wilson 95% intervals) and metric tables.

One row per table cell (task, setting) in the paper's column order: episodes ``n``, successes,
rate, Wilson interval, and the extra metrics: mean final progress, tangential deformation (mean of
the per-episode means over contact steps, and the maximum), normalised deformation (mean of the
per-episode maxima, and the maximum), recovery after a perturbation (episodes whose contact broke,
how many re-established it, mean steps to do so) and the sensor-damage rate (with its interval).
A cell that cannot run says why in ``note`` ("n/a: task not installed"); ``errors`` counts its
episodes recorded as errors (a worker died on every try; they count as failures), and the Markdown
success table gets a note line when there are any.

Written as Markdown (a one-row table in the paper's layout plus a per-cell table), CSV (tidy, one
row per cell, provenance as leading ``#`` comment lines: ``pandas.read_csv(path, comment="#")``)
and JSON (``{"provenance": ..., "cells": [...]}``). Each output carries the cell's text as the
success table shows it (``success_text``), errored episodes counted in it: "0.00 [0.00, 0.49]
(0/4, 4 errors)".
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pandas as pd

from vtbench.eval.protocols import TASK_TITLES

Z95 = 1.959963984540054  # two-sided 95% normal quantile

CELL_COLUMNS = [
    "column",
    "task",
    "setting",
    "n",
    "successes",
    "success_rate",
    "ci_low",
    "ci_high",
    "progress_mean",
    "tangential_deformation_mean",
    "tangential_deformation_max",
    "deformation_mean",
    "deformation_max",
    "perturbed",
    "contact_broken",
    "recovered",
    "recovery_steps_mean",
    "sensor_damage",
    "sensor_damage_rate",
    "sensor_damage_ci_low",
    "sensor_damage_ci_high",
    "errors",
    "note",
]


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (nan, nan) for n = 0."""
    if n <= 0:
        return math.nan, math.nan
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} must lie in [0, n={n}]")
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def column_name(task: str, setting: str) -> str:
    return f"{TASK_TITLES.get(task, task.capitalize())} {setting}"


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(sum(values) / len(values)) if values else None


def _max(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(max(values)) if values else None


def cell_table(
    records: list[dict[str, Any]],
    columns: list[tuple[str, str]],
    notes: dict[tuple[str, str], str] | None = None,
) -> pd.DataFrame:
    """One row per (task, setting) column with the success statistics and metrics."""
    notes = notes or {}
    by_cell: dict[tuple[str, str], list[dict]] = {c: [] for c in columns}
    for r in records:
        cell = (r["task"], r["setting"])
        if cell in by_cell:
            by_cell[cell].append(r)
    rows = []
    for task, setting in columns:
        rs = by_cell[(task, setting)]
        n = len(rs)
        k = sum(bool(r["success"]) for r in rs)
        lo, hi = wilson_interval(k, n)
        damage = sum(r.get("fail") == "sensor_damage" for r in rs)
        dlo, dhi = wilson_interval(damage, n)
        perturbed = [r for r in rs if r.get("perturbation_step") is not None]
        broken = [r for r in perturbed if r.get("contact_broken")]
        recovered = [r for r in broken if r.get("recovery_steps") is not None]
        errors = sum(bool(r.get("error")) for r in rs)
        note = notes.get((task, setting), "" if n else "no episodes")
        rows.append(
            {
                "column": column_name(task, setting),
                "task": task,
                "setting": setting,
                "n": n,
                "successes": k,
                "success_rate": k / n if n else None,
                "ci_low": lo if n else None,
                "ci_high": hi if n else None,
                "progress_mean": _mean(r.get("progress") for r in rs),
                "tangential_deformation_mean": _mean(
                    r.get("tangential_deformation_mean") for r in rs
                ),
                "tangential_deformation_max": _max(r.get("tangential_deformation_max") for r in rs),
                "deformation_mean": _mean(r.get("deformation_max") for r in rs),
                "deformation_max": _max(r.get("deformation_max") for r in rs),
                "perturbed": len(perturbed),
                "contact_broken": len(broken),
                "recovered": len(recovered),
                "recovery_steps_mean": _mean(r["recovery_steps"] for r in recovered),
                "sensor_damage": damage,
                "sensor_damage_rate": damage / n if n else None,
                "sensor_damage_ci_low": dlo if n else None,
                "sensor_damage_ci_high": dhi if n else None,
                "errors": errors,
                "note": note,
            }
        )
    return pd.DataFrame(rows, columns=CELL_COLUMNS)


def table_records(df: pd.DataFrame) -> list[dict[str, Any]]:
    """The cell table as JSON-ready dicts (exact floats; NaN as None)."""
    out = []
    for row in df.to_dict(orient="records"):
        clean = {}
        for k, v in row.items():
            if hasattr(v, "item"):
                v = v.item()
            if isinstance(v, float) and math.isnan(v):
                v = None
            clean[k] = v
        out.append(clean)
    return out


def cells_frame(cells: list[dict[str, Any]]) -> pd.DataFrame:
    """Back from :func:`table_records` (e.g. a committed results file) to a cell table."""
    return pd.DataFrame(cells, columns=CELL_COLUMNS)


# -- episode statistics ----------------------------------------------------------------------------
SHARED_STATS = ("contact_ratio", "peak_pad_force_n")
DECILE_LABELS = tuple(f"{10 * i}-{10 * i + 10}%" for i in range(10))


def episode_statistics(record: dict[str, Any]) -> dict[str, float]:
    """One episode's statistics: the ones the runner records for every task, then the task's."""
    out = {k: record[k] for k in SHARED_STATS if record.get(k) is not None}
    out.update(record.get("stats") or {})
    return out


def stats_table(
    records: list[dict[str, Any]], groups: list[tuple], keys: tuple[str, ...] = ("task", "setting")
) -> pd.DataFrame:
    """One row per group (the values of ``keys``, in the order of ``groups``): episodes ``n``, the
    mean and maximum of every episode statistic (``<name>_mean``, ``<name>_max``; ``statistics``
    lists the names in order), and the contact-area decile shares pooled over the group's contact
    steps (``area_deciles``, fractions summing to 1)."""
    by: dict[tuple, list[dict]] = {tuple(g): [] for g in groups}
    for r in records:
        g = tuple(r.get(k) for k in keys)
        if g in by:
            by[g].append(r)
    rows = []
    for g, rs in by.items():
        stats = [episode_statistics(r) for r in rs]
        names = list(dict.fromkeys(n for st in stats for n in st))
        row: dict[str, Any] = dict(zip(keys, g, strict=True))
        row.update({"n": len(rs), "statistics": names})
        for name in names:
            row[f"{name}_mean"] = _mean(st.get(name) for st in stats)
            row[f"{name}_max"] = _max(st.get(name) for st in stats)
        counts = [r["contact_area_deciles"] for r in rs if r.get("contact_area_deciles")]
        total = [sum(c[i] for c in counts) for i in range(10)]
        row["area_deciles"] = [c / sum(total) for c in total] if sum(total) else None
        rows.append(row)
    return pd.DataFrame(rows)


def stats_markdown(df: pd.DataFrame, label_keys: tuple[str, ...] = ("column",)) -> str:
    """Mean / max of each statistic per row. Rows that share their statistics get one column each;
    otherwise a last column lists the task statistics of each row by name."""
    shared = [n for n in SHARED_STATS if any(n in names for names in df["statistics"])]
    own = [[n for n in names if n not in SHARED_STATS] for names in df["statistics"]]
    same = all(o == own[0] for o in own)
    header = [*label_keys, "n", *(f"{n} (mean / max)" for n in shared)]
    header += [f"{n} (mean / max)" for n in own[0]] if same else ["task statistics (mean / max)"]

    def pair(r, n):
        return f"{_num(r.get(f'{n}_mean'))} / {_num(r.get(f'{n}_max'))}"

    rows = []
    for (_, r), names in zip(df.iterrows(), own, strict=True):
        row = [str(r[k]) for k in label_keys] + [str(int(r["n"]))]
        row += [pair(r, n) for n in shared]
        if same:
            row += [pair(r, n) for n in names]
        else:
            row.append("; ".join(f"{n} {pair(r, n)}" for n in names) or "–")
        rows.append(row)
    return markdown_table(header, rows)


def deciles_markdown(df: pd.DataFrame, label_keys: tuple[str, ...] = ("column",)) -> str:
    """The contact-area decile shares per row (fractions of the contact steps)."""
    rows = []
    for _, r in df.iterrows():
        shares = r["area_deciles"]
        cells = [_num(v) for v in shares] if isinstance(shares, list) else ["–"] * 10
        rows.append([*(str(r[k]) for k in label_keys), *cells])
    return markdown_table([*label_keys, *DECILE_LABELS], rows)


# -- formatting ------------------------------------------------------------------------------------
def _num(v, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}f}"


def _errors(row) -> int:
    v = row.get("errors")
    return int(v) if v is not None and pd.notna(v) else 0


def success_text(row, intervals: bool = True) -> str:
    """'0.80 [0.49, 0.94] (8/10)', or the cell's note when it has no episodes; a cell with
    errored episodes says how many ('0.00 [0.00, 0.49] (0/4, 4 errors)'): they are not the
    agent's failures."""
    if not row["n"]:
        return str(row["note"] or "–")
    text = f"{row['success_rate']:.2f}"
    if intervals:
        text += f" [{row['ci_low']:.2f}, {row['ci_high']:.2f}]"
    errors = _errors(row)
    tally = f"{int(row['successes'])}/{int(row['n'])}"
    if errors:
        tally += f", {errors} error{'s' if errors > 1 else ''}"
    return f"{text} ({tally})"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    def esc(s: str) -> str:
        return str(s).replace("|", "\\|").replace("\n", " ")

    lines = [
        "| " + " | ".join(esc(h) for h in header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
    ]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def error_note(df: pd.DataFrame) -> str:
    """A note line on episodes recorded as errors (a worker died), or "" when there are none."""
    if "errors" not in df.columns:
        return ""
    counts = [(r["column"], _errors(r)) for _, r in df.iterrows()]
    counts = [(c, k) for c, k in counts if k]
    if not counts:
        return ""
    total = sum(k for _, k in counts)
    cells = ", ".join(f"{c}: {k}" for c, k in counts)
    return (
        f"Note: {total} episode(s) errored (their worker died twice): {cells}. They count in n "
        f"but are not failures of the agent; the records' `error` field says why."
    )


def wide_success_markdown(rows_by_agent: dict[str, pd.DataFrame], intervals: bool = True) -> str:
    """The paper's layout: one row per agent, one column per (task, setting)."""
    columns: list[str] = []
    for df in rows_by_agent.values():
        columns += [c for c in df["column"] if c not in columns]
    body = []
    for agent, df in rows_by_agent.items():
        cells = {row["column"]: success_text(row, intervals) for _, row in df.iterrows()}
        body.append([agent] + [cells.get(c, "–") for c in columns])
    return markdown_table(["Method / setting", *columns], body)


def metrics_markdown(df: pd.DataFrame) -> str:
    header = [
        "Cell",
        "n",
        "progress",
        "tang. def. mean",
        "tang. def. max",
        "def. mean of max",
        "def. max",
        "contact broken",
        "recovered",
        "recovery steps",
        "sensor damage",
    ]
    rows = []
    for _, r in df.iterrows():
        if not r["n"]:
            rows.append([r["column"], "0", *(["–"] * 8), str(r["note"] or "–")])
            continue
        damage = (
            f"{r['sensor_damage_rate']:.2f} [{r['sensor_damage_ci_low']:.2f}, "
            f"{r['sensor_damage_ci_high']:.2f}]"
        )
        rows.append(
            [
                r["column"],
                str(int(r["n"])),
                _num(r["progress_mean"]),
                _num(r["tangential_deformation_mean"]),
                _num(r["tangential_deformation_max"]),
                _num(r["deformation_mean"]),
                _num(r["deformation_max"]),
                f"{int(r['contact_broken'])}/{int(r['perturbed'])}" if r["perturbed"] else "–",
                str(int(r["recovered"])) if r["perturbed"] else "–",
                _num(r["recovery_steps_mean"], 1),
                damage,
            ]
        )
    return markdown_table(header, rows)


def provenance_markdown(prov: dict[str, Any]) -> str:
    proto = prov.get("protocol") or {}
    items = [
        ("vtbench", prov.get("vtbench")),
        ("git commit", prov.get("git_commit")),
        (
            "protocol",
            f"{proto.get('name')} v{proto.get('version')} ({str(proto.get('hash'))[:12]})",
        ),
        ("agent", prov.get("agent")),
        ("checkpoint sha256", prov.get("checkpoint_sha256")),
        ("MuJoCo", prov.get("mujoco")),
        ("numpy", prov.get("numpy")),
        ("torch", prov.get("torch")),
        ("Python", prov.get("python")),
        ("CPU", prov.get("cpu_model")),
    ]
    return "\n".join(f"- {k}: `{v}`" for k, v in items)


def write_tables(
    out: Path,
    df: pd.DataFrame,
    agent: str,
    prov: dict[str, Any],
    stats: pd.DataFrame | None = None,
) -> dict[str, Path]:
    """table.md / table.csv / table.json and metrics.md / metrics.csv under ``out``; with
    ``stats`` (:func:`stats_table` per cell) metrics.md gets the episode statistics and the
    contact-area deciles."""
    out = Path(out)
    files = {}
    md = [
        f"# Success rate: {agent}",
        "",
        "Success rate per cell with the Wilson 95% interval and (successes/episodes).",
        "",
        wide_success_markdown({agent: df}),
        "",
        *([error_note(df), ""] if error_note(df) else []),
        "## Per cell",
        "",
        markdown_table(
            ["Cell", "success", "note"],
            [[r["column"], success_text(r), str(r["note"] or "")] for _, r in df.iterrows()],
        ),
        "",
        "## Provenance",
        "",
        provenance_markdown(prov),
        "",
    ]
    files["table_md"] = out / "table.md"
    files["table_md"].write_text("\n".join(md))
    comment = "".join(f"# {k}: {v}\n" for k, v in sorted(prov.items()) if k != "cpu_flags")
    comment += f"# cpu_flags: {prov.get('cpu_flags', '')}\n"
    shown = df.assign(success_text=[success_text(r) for _, r in df.iterrows()])
    success_cols = [
        "column",
        "success_text",
        "task",
        "setting",
        "n",
        "successes",
        "success_rate",
        "ci_low",
        "ci_high",
        "errors",
        "note",
    ]
    files["table_csv"] = out / "table.csv"
    files["table_csv"].write_text(comment + shown[success_cols].to_csv(index=False))
    files["table_json"] = out / "table.json"
    files["table_json"].write_text(
        json.dumps(
            {"agent": agent, "provenance": prov, "cells": table_records(shown)},
            indent=1,
            sort_keys=True,
        )
    )
    files["metrics_md"] = out / "metrics.md"
    files["metrics_md"].write_text(
        f"# Metrics: {agent}\n\n"
        + metrics_markdown(df)
        + (_stats_sections(stats) if stats is not None and len(stats) else "")
        + "\n\n## Provenance\n\n"
        + provenance_markdown(prov)
        + "\n"
    )
    files["metrics_csv"] = out / "metrics.csv"
    files["metrics_csv"].write_text(comment + df.to_csv(index=False))
    return files


def _stats_sections(stats: pd.DataFrame) -> str:
    stats = stats.assign(
        column=[column_name(t, s) for t, s in zip(stats["task"], stats["setting"], strict=True)]
    )
    return (
        "\n\n## Episode statistics\n\nPer episode: the effective contact ratio, the peak pad "
        "normal force (N) and the task's own statistics; mean and maximum over the cell.\n\n"
        + stats_markdown(stats)
        + "\n\n## Contact area\n\nShares of the contact steps by decile of the pad's contact "
        "area.\n\n" + deciles_markdown(stats)
    )
