"""The paper's TactileVAE table: reconstruction L2 and cosine per family, against PCA and a
PointNet autoencoder at the same latent size, on held-out clips.

``python -m vtbench.omnivta.tactile_vae table [--vae PATH] [--pointnet PATH] [--out DIR]``
writes ``tactile_vae.md`` and ``tactile_vae.json`` under ``leaderboard/components/``. Columns:
each family's held-out demonstration clips (Xense, the standard sets' sensor), then the held-out
probe-bench clips of each sensor. Metrics as :mod:`vtbench.learning.reconstruction` defines them
(L2 in mm over every marker; cosine over the markers that moved more than 0.05 mm). The paper's
L2 is in the units of its marker fields, which it does not state, so compare orderings and
ratios with it, not the absolute L2; its cosines are comparable as they are.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vtbench.omnivta.tactile_vae.baselines import PCAReconstruction
from vtbench.omnivta.tactile_vae.training import (
    DEFAULT_DATA,
    ClipRecipe,
    build_clips,
    load_model,
)

from vtbench.eval.tables import markdown_table
from vtbench.learning.config import config_from_dict
from vtbench.learning.reconstruction import reconstruction_scores

DEFAULT_DIR = "leaderboard/components"
NAME = "tactile_vae"


def columns(clips, recipe: ClipRecipe) -> list[tuple[str, dict[str, str | None]]]:
    """(title, selection) of every column that has held-out clips."""
    cols = [(f, {"origin": f}) for f in recipe.families]
    cols += [(f"probe {s}", {"origin": "probe", "sensor": s}) for s in recipe.sensors]
    return [(t, sel) for t, sel in cols if len(clips.indices(**sel))]


def reconstruction_table(
    vae: str | Path, pointnet: str | Path | None, data_root: str | Path = DEFAULT_DATA
) -> dict[str, Any]:
    """The table's JSON form (see the module docstring)."""
    model, ckpt = load_model(vae)
    recipe = config_from_dict(ClipRecipe, ckpt.configs["clips"])
    held = build_clips(recipe, data_root, held_out=True)
    methods: dict[str, Any] = {
        "PCA": PCAReconstruction(build_clips(recipe, data_root, held_out=False))
    }
    sources = {"PCA": "fitted here on the training clips"}
    if pointnet is not None:
        methods["PointNet-AE"], pn = load_model(pointnet)
        sources["PointNet-AE"] = (
            f"{pointnet} (sha256 {pn.sha256[:12]}, step {pn.extra.get('step')})"
        )
    methods["TactileVAE"] = model
    sources["TactileVAE"] = f"{vae} (sha256 {ckpt.sha256[:12]}, step {ckpt.extra.get('step')})"
    cols = columns(held, recipe)
    rows = {}
    for name, m in methods.items():
        rows[name] = {}
        for title, sel in cols:
            scores = reconstruction_scores(m, held, held.indices(**sel))
            rows[name][title] = next(iter(scores.values()))
    zero = {t: rows["TactileVAE"][t]["zero_l2"] for t, _ in cols}
    return {
        "kind": "vtbench-component-table",
        "component": NAME,
        "metrics": "l2: RMS over markers of the 3-D error (mm); cos: mean over markers moved "
        "> 0.05 mm; zero_l2: the l2 of predicting no displacement",
        "held_out_clips": held.summary(),
        "models": sources,
        "columns": [t for t, _ in cols],
        "zero_l2": zero,
        "rows": rows,
    }


def table_markdown(doc: dict[str, Any]) -> str:
    cols = doc["columns"]
    header = ["method"] + [f"{c} {m}" for c in cols for m in ("L2", "cos")]
    body = [
        [name] + [f"{r[c][m]:.3f}" for c in cols for m in ("l2", "cos")]
        for name, r in doc["rows"].items()
    ]
    body.append(["zero field"] + [v for c in cols for v in (f"{doc['zero_l2'][c]:.3f}", "-")])
    lines = [
        "# TactileVAE reconstruction",
        "",
        "Written by `python -m vtbench.omnivta.tactile_vae table`; held-out clips of 8 frames "
        "(L2 in mm, lower is better; cosine, higher is better).",
        "",
        markdown_table(header, body),
        "",
        "Models: " + "; ".join(f"{k}: {v}" for k, v in doc["models"].items()) + ".",
        "",
        "Held-out clips: " + ", ".join(f"{k} {v}" for k, v in doc["held_out_clips"].items()) + ".",
        "",
    ]
    return "\n".join(lines)


def write_table(doc: dict[str, Any], directory: str | Path = DEFAULT_DIR) -> Path:
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{NAME}.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    path = out / f"{NAME}.md"
    path.write_text(table_markdown(doc))
    return path
