"""The paper's TactileVAE table: reconstruction L2 and cosine per family, against PCA and a
PointNet autoencoder at the same latent size, on held-out clips.

``vtbench components table tactile_vae`` writes ``tactile_vae.md`` and ``tactile_vae.json``
under ``leaderboard/components/`` from the committed checkpoints. Columns:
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
    HELD_OUT_SEED,
    ClipRecipe,
    build_clips,
    load_model,
)

from vtbench.data.tactile_clips import TactileClips, probe_sources
from vtbench.eval.tables import markdown_table
from vtbench.learning.config import config_from_dict
from vtbench.learning.reconstruction import reconstruction_scores

DEFAULT_DIR = "leaderboard/components"
NAME = "tactile_vae"
CI_SESSIONS = 2  # held-out probe sessions per sensor that the tests re-score (``ci_slice``)
CI_TOLERANCE = 1e-4  # absolute, on L2 (mm) and cosine: float sums differ across CPUs


def columns(clips, recipe: ClipRecipe) -> list[tuple[str, dict[str, str | None]]]:
    """(title, selection) of every column that has held-out clips."""
    cols = [(f, {"origin": f}) for f in recipe.families]
    cols += [(f"probe {s}", {"origin": "probe", "sensor": s}) for s in recipe.sensors]
    return [(t, sel) for t, sel in cols if len(clips.indices(**sel))]


# The paper's TactileVAE ablation: run directories of ``train --set ...`` beside the full model.
ABLATIONS = {
    "w/o implicit decoder": ("runs/train/tactile_vae-grid", "--set model.decoder=grid"),
    "w/ position embedding": ("runs/train/tactile_vae-grid_pe", "--set model.decoder=grid_pe"),
    "w/o spatial feature map": (
        "runs/train/tactile_vae-token",
        "--set model.spatial_latent=false",
    ),
}


def ci_slice(model, recipe: ClipRecipe) -> dict[str, dict]:
    """Per sensor, the scores on the first :data:`CI_SESSIONS` held-out probe sessions: a
    slice the test suite recomputes from the committed checkpoints in seconds (no standard
    sets needed) and compares with the committed table within :data:`CI_TOLERANCE`."""
    seeds = range(HELD_OUT_SEED, HELD_OUT_SEED + CI_SESSIONS)
    sources = [src for s in recipe.sensors for src in probe_sources(s, seeds)]
    clips = TactileClips(sources, recipe.frames, recipe.stride)
    return reconstruction_scores(model, clips, range(len(clips)))


def _describe(path, ckpt) -> str:
    return f"{Path(path).name} (sha256 {ckpt.sha256[:12]}, step {ckpt.extra.get('step')})"


def _score(methods: dict[str, Any], held, cols) -> dict[str, dict[str, dict]]:
    rows: dict[str, dict[str, dict]] = {}
    for name, m in methods.items():
        rows[name] = {}
        for title, sel in cols:
            scores = reconstruction_scores(m, held, held.indices(**sel))
            rows[name][title] = next(iter(scores.values()))
    return rows


def reconstruction_table(
    vae: str | Path,
    pointnet: str | Path | None,
    data_root: str | Path = DEFAULT_DATA,
    ablations: dict[str, str | Path] | None = None,
) -> dict[str, Any]:
    """The table's JSON form (see the module docstring); ``ablations`` maps an ablation's name
    to its ``model.pt`` (those of :data:`ABLATIONS` that exist by default)."""
    model, ckpt = load_model(vae)
    recipe = config_from_dict(ClipRecipe, ckpt.configs["clips"])
    held = build_clips(recipe, data_root, held_out=True)
    train_clips = build_clips(recipe, data_root, held_out=False)
    methods: dict[str, Any] = {
        "PCA": PCAReconstruction(train_clips),
        "PCA-15": PCAReconstruction(train_clips, components=15),
    }
    del train_clips
    sources = {
        "PCA": "fitted here on the training clips, the TactileVAE's latent size per frame",
        "PCA-15": "the same with 15 components per frame (RDP's and DP+tactile's tactile features)",
    }
    trained = [(model, ckpt)]
    if pointnet is not None:
        methods["PointNet-AE"], pn = load_model(pointnet)
        sources["PointNet-AE"] = _describe(pointnet, pn)
        trained.append((methods["PointNet-AE"], pn))
    methods["TactileVAE"] = model
    sources["TactileVAE"] = _describe(vae, ckpt)
    cols = columns(held, recipe)
    rows = _score(methods, held, cols)
    if ablations is None:
        ablations = {
            name: Path(run) / "model.pt"
            for name, (run, _) in ABLATIONS.items()
            if (Path(run) / "model.pt").exists()
        }
    variants = {name: load_model(path) for name, path in ablations.items()}
    sensor_cols = [(s, {"sensor": s}) for s in recipe.sensors if len(held.indices(sensor=s))]
    ablation_models = {name: m for name, (m, _) in variants.items()}
    ablation_models["w/ implicit decoder (full)"] = model
    return {
        "kind": "vtbench-component-table",
        "component": NAME,
        "metrics": "l2: RMS over markers of the 3-D error (mm); cos: mean over markers moved "
        "> 0.05 mm; zero_l2: the l2 of predicting no displacement",
        "held_out_clips": held.summary(),
        "models": sources,
        "columns": [t for t, _ in cols],
        "zero_l2": {t: rows["TactileVAE"][t]["zero_l2"] for t, _ in cols},
        "rows": rows,
        "ci_slice": {
            c.extra["component"]: {"sha256": c.sha256, "scores": ci_slice(m, recipe)}
            for m, c in trained
        },
        "ablation": {
            "models": {n: _describe(ablations[n], c) for n, (_, c) in variants.items()},
            "not_trained": {
                n: f"vtbench train --component tactile_vae {flags} --out {run}"
                for n, (run, flags) in ABLATIONS.items()
                if n not in variants
            },
            "columns": [t for t, _ in sensor_cols],
            "rows": _score(ablation_models, held, sensor_cols),
        },
    }


def _metric_table(rows: dict, cols: list[str], zero: dict | None = None) -> str:
    header = ["method"] + [f"{c} {m}" for c in cols for m in ("L2", "cos")]
    body = [
        [name] + [f"{r[c][m]:.3f}" for c in cols for m in ("l2", "cos")] for name, r in rows.items()
    ]
    if zero is not None:
        body.append(["zero field"] + [v for c in cols for v in (f"{zero[c]:.3f}", "-")])
    return markdown_table(header, body)


def table_markdown(doc: dict[str, Any]) -> str:
    ab = doc["ablation"]
    lines = [
        "# TactileVAE reconstruction",
        "",
        "Written by `vtbench components table tactile_vae`; held-out clips of 8 frames "
        "(L2 in mm, lower is better; cosine, higher is better; definitions in "
        "`vtbench/learning/reconstruction.py`). PCA and PointNet-AE have the TactileVAE's latent "
        "size per frame.",
        "",
        _metric_table(doc["rows"], doc["columns"], doc["zero_l2"]),
        "",
        "Models: " + "; ".join(f"{k}: {v}" for k, v in doc["models"].items()) + ".",
        "",
        "Held-out clips: " + ", ".join(f"{k} {v}" for k, v in doc["held_out_clips"].items()) + ".",
        "",
        "## Ablation over the three sensors",
        "",
        "Every held-out clip of each sensor (Xense: demonstrations and probe bench; the others: "
        "the probe bench).",
        "",
        _metric_table(ab["rows"], ab["columns"]),
        "",
    ]
    if ab["models"]:
        lines += ["Variants: " + "; ".join(f"{k}: {v}" for k, v in ab["models"].items()) + ".", ""]
    for name, command in ab["not_trained"].items():
        lines.append(f"- {name}: not trained yet (`{command}`)")
    return "\n".join(lines) + "\n"


def write_table(doc: dict[str, Any], directory: str | Path = DEFAULT_DIR) -> Path:
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{NAME}.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    path = out / f"{NAME}.md"
    path.write_text(table_markdown(doc))
    return path
