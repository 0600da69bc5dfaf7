"""The paper's prediction table: how well future tactile fields are predicted, per family.

``vtbench components table world_model`` writes ``world_model.md`` and ``world_model.json``
under ``leaderboard/components/`` from the committed checkpoints and the standard sets' held-out
episodes (the first 12 of each family's test split, a window every 3 latent steps, kept when the
true future touches: a marker moves more than 0.05 mm in a reported frame, since free-space
windows are trivially predicted and their cosine is undefined).

For each window the models see the 2 conditioning latent steps (8 tactile frames, 2 camera
frames, the end-effector history) and predict 6 latent steps (24 frames). Reported: L2 (mm) and
cosine (:mod:`vtbench.learning.reconstruction`) of the decoded field against the recorded one at
latent steps 2, 4 and 6, i.e. frames 8, 16 and 24 after the conditioning window (the last frame
of each step), both pads, and averaged over all 24 predicted frames (``avg``, as the paper).
Methods:

- *last frame held*: the last conditioning frame, unchanged;
- *linear extrapolation*: the last two conditioning latents extrapolated linearly, decoded;
- *deterministic (MSE)*: the world model's network trained to regress the future latents
  (component ``world_model_mse``, the same size);
- *VTWM*: the world model (tactile stream, 4 DDIM steps, seeded);
- *TactileVAE (true future)*: the recorded future encoded and decoded, the floor any predictor
  of these latents meets.

The ablation (the paper's world-model ablation) scores variants trained with ``--set`` into run
directories (:data:`VARIANTS`) beside the full model, per family, over all 24 predicted frames:
on the held-out episodes of the standard sets (*seen positions*: the same placement
distribution as training), and the action encodings also on *unseen positions*, as the paper
compares them: every episode of the ``unseen_positions`` set (:data:`UNSEEN_DATA`, built by
``vtbench data build --recipe unseen_positions``: the four families whose object stands on a
support, raised 4 cm where training drew 0-2 cm, with new horizontal placements).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from vtbench.omnivta.world_model.data import FRAMES_PER_STEP, PAD_KEYS, WindowRecipe
from vtbench.omnivta.world_model.training import (
    DEFAULT_DATA,
    REPORT_STEPS,
    build_windows,
    encoders,
    load_model,
)

from vtbench.data import episode_file
from vtbench.data.tactile_clips import CONTACT_MM
from vtbench.eval.tables import markdown_table
from vtbench.learning.config import config_from_dict
from vtbench.learning.reconstruction import FieldScores
from vtbench.learning.trainer import collate

DEFAULT_DIR = "leaderboard/components"
UNSEEN_DATA = "runs/data/unseen_positions"
NAME = "world_model"
BATCH = 16
CI_WINDOWS = 1  # per family: the held-out slice committed beside the table (``ci_slice``)
CI_TOLERANCE = 1e-4  # absolute, on L2 (mm) and cosine: float sums differ across CPUs
FULL = "full (2-D action, weighted, joint)"
MORE_DDIM_STEPS = (8,)  # the VTWM also scored with more sampling steps (quality against latency)
VARIANTS = {
    "action: 3-D absolute": ("runs/train/world_model-3d_abs", "--set model.action_encoding=3d_abs"),
    "action: 3-D relative": ("runs/train/world_model-3d_rel", "--set model.action_encoding=3d_rel"),
    "w/o dynamic and amplitude weights": (
        "runs/train/world_model-unweighted",
        "--set model.dynamic_weight=0 --set model.amplitude_weight=0",
    ),
    "w/o joint generation": (
        "runs/train/world_model-tactile_only",
        "--set model.joint_generation=false",
    ),
}


def _decode(vae, z: torch.Tensor, lattice: tuple[int, int]) -> torch.Tensor:
    """Latents (B, H, pads, C, h, w) -> every decoded frame (B, pads, 4H, rows, cols, 3), mm."""
    return torch.stack([vae.decode_lattice(z[:, :, p], *lattice) for p in range(z.shape[2])], 1)


def report_frames() -> list[int]:
    """Indices, among the predicted frames, of the last frame of each reported latent step."""
    return [k * FRAMES_PER_STEP - 1 for k in REPORT_STEPS]


class FieldWindows:
    """The held-out windows of one family with their recorded fields at the reported frames."""

    def __init__(self, windows, data_root: str | Path, family: str):
        self.windows = windows
        root = Path(data_root) / family
        c, cache = windows.history * FRAMES_PER_STEP, {}
        truth, last, keep = [], [], []
        for i in range(len(windows)):
            ep, s = windows.window(i)
            if ep.family != family:
                continue
            if ep.name not in cache:
                e = episode_file.load_episode(root / ep.name, PAD_KEYS, state=False)
                cache = {
                    ep.name: np.stack([e.streams[p].at(np.arange(e.n_steps)) for p in PAD_KEYS])
                }
            fields = cache[ep.name]  # (pads, T, rows, cols, 3)
            start = s * FRAMES_PER_STEP + c
            t = fields[:, start : start + windows.horizon * FRAMES_PER_STEP]
            if np.abs(t[:, report_frames()]).max() <= CONTACT_MM:
                continue
            keep.append(i)
            truth.append(t)
            last.append(fields[:, start - 1])
        self.indices = np.array(keep, dtype=np.int64)
        self.truth = np.stack(truth) if truth else np.zeros((0,))
        self.last = np.stack(last) if last else np.zeros((0,))

    def batches(self):
        for b in range(0, len(self.indices), BATCH):
            sl = slice(b, b + BATCH)
            yield b, collate(self.windows, self.indices[sl]), self.truth[sl], self.last[sl]

    def first(self, n: int) -> dict[str, np.ndarray]:
        """The first ``n`` windows as arrays (the committed CI slice)."""
        batch = collate(self.windows, self.indices[:n])
        arrays = {k: v.numpy() for k, v in batch.items()}
        return {**arrays, "truth": self.truth[:n], "last": self.last[:n]}


class SliceWindows:
    """Windows stored as arrays (:meth:`FieldWindows.first`), scored like :class:`FieldWindows`."""

    def __init__(self, arrays: dict[str, np.ndarray]):
        self.truth, self.last = arrays["truth"], arrays["last"]
        self.batch = {
            k: torch.from_numpy(v) for k, v in arrays.items() if k not in ("truth", "last")
        }

    def batches(self):
        yield 0, self.batch, self.truth, self.last


@torch.no_grad()
def score_family(methods: dict[str, Any], fw, vae) -> dict[str, dict]:
    """Per method, ``l2`` / ``cos`` at each reported step and averaged over all predicted
    frames (``avg``, as the paper's table)."""
    lattice = fw.truth.shape[-3:-1]
    frames = report_frames()
    scores = {m: {k: FieldScores() for k in (*REPORT_STEPS, "avg")} for m in methods}
    for b, batch, truth, last in fw.batches():
        for name, method in methods.items():
            pred = method(batch, b, lattice, last)
            for j, k in zip(frames, REPORT_STEPS, strict=True):
                scores[name][k].add(pred[:, :, j], truth[:, :, j])
            scores[name]["avg"].add(pred, truth)
    return {
        name: {(f"step{k}" if k != "avg" else k): s.result() for k, s in per.items()}
        for name, per in scores.items()
    }


def predictors(vae, models: dict[str, Any], history: int) -> dict[str, Any]:
    """The table's methods as functions of (batch, batch offset, lattice, last frame) -> fields
    (B, pads, 24, rows, cols, 3); ``models`` maps a name to (model, DDIM steps or None for the
    model's own)."""

    def held(batch, b, lattice, last):
        frames = (batch["tactile"].shape[1] - history) * FRAMES_PER_STEP
        return np.repeat(last[:, :, None], frames, axis=2)

    def linear(batch, b, lattice, last):
        z = batch["tactile"]
        now, before = z[:, history - 1], z[:, history - 2]
        steps = torch.arange(1, z.shape[1] - history + 1, dtype=z.dtype)
        future = now[:, None] + steps.reshape(1, -1, 1, 1, 1, 1) * (now - before)[:, None]
        return _decode(vae, future, lattice).numpy()

    def true_future(batch, b, lattice, last):
        return _decode(vae, batch["tactile"][:, history:], lattice).numpy()

    def learned(model, steps):
        def run(batch, b, lattice, last):
            g = torch.Generator().manual_seed(b)
            pred = model.predict(batch, generator=g, steps=steps)
            return _decode(vae, pred, lattice).numpy()

        return run

    out = {"last frame held": held, "linear extrapolation": linear}
    out.update({name: learned(*m) for name, m in models.items()})
    out["TactileVAE (true future)"] = true_future
    return out


@torch.no_grad()
def generation_panels(model, vae, fw: FieldWindows, family: str) -> dict[str, np.ndarray]:
    """The paper's generation figure for one family: the held-out window whose recorded field
    at step 6 presses hardest, its more loaded pad, recorded and predicted at steps 2, 4, 6."""
    load = np.abs(fw.truth[:, :, report_frames()[-1], ..., 2]).sum(axis=(-2, -1))  # (windows, pads)
    i, pad = np.unravel_index(int(np.argmax(load)), load.shape)
    batch = collate(fw.windows, fw.indices[i : i + 1])
    g = torch.Generator().manual_seed(0)
    pred = _decode(vae, model.predict(batch, generator=g), fw.truth.shape[-3:-1]).numpy()
    out = {}
    for j in report_frames():
        out[f"{family} +{j + 1}: recorded"] = fw.truth[i, pad, j]
        out[f"{family} +{j + 1}: VTWM"] = pred[0, pad, j]
    return out


def prediction_latency(model, arrays: dict[str, np.ndarray], repeats: int = 20) -> dict:
    """Milliseconds of one chunk's prediction (one window, tactile stream, one thread) at the
    configured DDIM steps and :data:`MORE_DDIM_STEPS`: the fastest of ``repeats`` runs, the
    estimate of the compute itself on a machine shared with other jobs (medians there vary by
    half with the load)."""
    import time

    batch = {k: torch.from_numpy(v[:1]) for k, v in arrays.items() if k not in ("truth", "last")}
    torch.set_num_threads(1)
    out = {}
    for steps in (model.cfg.diffusion.inference_steps, *MORE_DDIM_STEPS):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            model.predict(batch, steps=steps)
            times.append(time.perf_counter() - t0)
        out[str(steps)] = round(1000 * float(np.min(times)), 1)
    return out


def _describe(path: Path) -> str:
    from vtbench.agents.checkpoint import load_model_checkpoint

    ckpt = load_model_checkpoint(path)
    return f"{path.name} (sha256 {ckpt.sha256[:12]}, step {ckpt.extra.get('step')})"


def prediction_table(
    vtwm: str | Path,
    mse: str | Path | None,
    data_root: str | Path = DEFAULT_DATA,
    variants: dict[str, str | Path] | None = None,
    figure: str | Path | None = None,
    unseen_root: str | Path | None = UNSEEN_DATA,
) -> dict[str, Any]:
    """The table's JSON form (see the module docstring); with ``figure``, also the generation
    figure there (:func:`generation_panels`); without an ``unseen_root`` set on disk, the
    unseen-position rows are listed as not measured, with the command that builds the set."""
    from vtbench.agents.checkpoint import load_model_checkpoint

    model = load_model(vtwm)
    ckpt = load_model_checkpoint(vtwm)
    recipe = config_from_dict(WindowRecipe, ckpt.configs["windows"])
    encoded = encoders()
    vae = encoded[0]
    models = {"VTWM": (model, None)}
    described = {"VTWM": _describe(Path(vtwm))}
    for n in MORE_DDIM_STEPS:
        models[f"VTWM, {n} DDIM steps"] = (model, n)
    if mse is not None:
        models = {"deterministic (MSE)": (load_model(mse), None), **models}
        described["deterministic (MSE)"] = _describe(Path(mse))
    if variants is None:
        variants = {
            n: Path(run) / "model.pt"
            for n, (run, _) in VARIANTS.items()
            if (Path(run) / "model.pt").exists()
        }
    variant_models = {n: load_model(p) for n, p in variants.items()}
    rows: dict[str, dict] = {}
    ablation: dict[str, dict] = {}
    counts = {}
    panels: dict[str, np.ndarray] = {}
    ci: dict[str, dict[str, np.ndarray]] = {}
    for family in recipe.families:
        one = WindowRecipe(**{**vars(recipe), "families": (family,)})
        by_cfg = {}
        for m in (model, *variant_models.values()):
            key = m.cfg.action_encoding
            if key not in by_cfg:
                by_cfg[key] = FieldWindows(
                    build_windows(one, m.cfg, data_root, True, encoded), data_root, family
                )
        fw = by_cfg[model.cfg.action_encoding]
        counts[family] = len(fw.indices)
        rows[family] = score_family(predictors(vae, models, model.cfg.history), fw, vae)
        if len(fw.indices):
            ci[family] = fw.first(CI_WINDOWS)
        if figure is not None and len(fw.indices):
            panels.update(generation_panels(model, vae, fw, family))
        for name, m in variant_models.items():
            method = {name: predictors(vae, {name: (m, None)}, m.cfg.history)[name]}
            got = score_family(method, by_cfg[m.cfg.action_encoding], vae)
            ablation.setdefault(name, {})[family] = got[name]
        ablation.setdefault(FULL, {})[family] = rows[family]["VTWM"]
    encodings = {FULL: model}
    for name, m in variant_models.items():
        if m.cfg.action_encoding not in {e.cfg.action_encoding for e in encodings.values()}:
            encodings[name] = m
    unseen, unseen_counts = unseen_positions(encodings, recipe, unseen_root, encoded)
    if figure is not None:
        from vtbench.sensors.cli import draw_fields

        title = "recorded (left) and VTWM-predicted (right) fields, 8 / 16 / 24 frames ahead"
        draw_fields(panels, Path(figure), title, columns=2 * len(REPORT_STEPS))
    checked = {n: m for n, m in models.items() if m[1] is None}  # the configured models
    learned = predictors(vae, checked, model.cfg.history)
    ci_scores = {
        f: score_family({n: learned[n] for n in checked}, SliceWindows(a), vae)
        for f, a in ci.items()
    }
    sample = next(iter(ci.values()), None)
    return {
        "ci_slice": {"windows": ci, "scores": ci_scores},
        "kind": "vtbench-component-table",
        "component": NAME,
        "metrics": "l2: RMS over markers of the 3-D error (mm); cos: mean over markers moved "
        "> 0.05 mm; at latent steps 2, 4, 6 (frames 8, 16, 24 ahead) and over all 24 predicted "
        "frames (avg), both pads",
        "held_out_windows": counts,
        "latency_ms": prediction_latency(model, sample) if sample is not None else {},
        "models": described,
        "families": list(recipe.families),
        "rows": rows,
        "ablation": {
            "models": {n: _describe(Path(p)) for n, p in variants.items()},
            "not_trained": {
                n: f"vtbench train --component world_model {flags} --out {run}"
                for n, (run, flags) in VARIANTS.items()
                if n not in variants
            },
            "rows": ablation,
            "unseen_positions": {
                "data": str(unseen_root) if unseen_counts else None,
                "build": "vtbench data build --recipe unseen_positions",
                "windows": unseen_counts,
                "rows": unseen,
            },
        },
    }


def unseen_positions(
    encodings: dict[str, Any], recipe: WindowRecipe, root: str | Path | None, encoded
) -> tuple[dict[str, dict], dict[str, int]]:
    """Per model (one per action encoding) and family of the unseen-position set at ``root``,
    the scores over all predicted frames, with the last frame held for reference; the window
    counts per family. Empty if the set is not there."""
    rows: dict[str, dict] = {}
    counts: dict[str, int] = {}
    if root is None:
        return rows, counts
    vae = encoded[0]
    for family in recipe.families:
        if not (Path(root) / family / "dataset.json").exists():
            continue
        one = WindowRecipe(**{**vars(recipe), "families": (family,)})
        for i, (name, m) in enumerate(encodings.items()):
            windows = build_windows(one, m.cfg, root, True, encoded, held_out_split=None)
            fw = FieldWindows(windows, root, family)
            methods = predictors(vae, {name: (m, None)}, m.cfg.history)
            keep = [name] if i else ["last frame held", name]
            got = score_family({n: methods[n] for n in keep}, fw, vae)
            for n in keep:
                rows.setdefault(n, {})[family] = got[n]["avg"]
            counts[family] = len(fw.indices)
    return rows, counts


def _cells(r: dict) -> list[str]:
    keys = [f"step{k}" for k in REPORT_STEPS] + ["avg"]
    return [f"{r[k]['l2']:.3f} / {r[k]['cos']:.3f}" for k in keys]


def table_markdown(doc: dict[str, Any]) -> str:
    header = ["family", "method"] + [f"step {k}" for k in REPORT_STEPS] + ["avg"]
    body = [
        [family, name, *_cells(r)]
        for family in doc["families"]
        for name, r in doc["rows"][family].items()
    ]
    ab = doc["ablation"]
    ab_header = ["variant"] + [f"{f} avg" for f in doc["families"]]
    ab_body = [
        [name] + [_cells(per[f])[-1] if f in per else "-" for f in doc["families"]]
        for name, per in ab["rows"].items()
    ]
    lines = [
        "# Visuo-tactile world model: tactile prediction",
        "",
        "Written by `vtbench components table world_model`. Cells: L2 (mm, lower is better) / "
        "cosine (higher is better) of the predicted field against the recorded one at latent "
        "steps 2, 4 and 6 (frames 8, 16 and 24 after the 8 conditioning frames) and over all 24 "
        "predicted frames (avg), both pads, on "
        "held-out windows whose future touches (definitions in "
        "`omnivta/world_model/table.py`).",
        "",
        markdown_table(header, body),
        "",
        "Models: " + "; ".join(f"{k}: {v}" for k, v in doc["models"].items()) + ".",
        "",
        "Prediction of one chunk (one window, one thread, fastest of 20): "
        + ", ".join(f"{v} ms at {k} DDIM steps" for k, v in doc["latency_ms"].items())
        + " (budget 40 ms; measured while the table ran).",
        "",
        "Held-out windows: " + ", ".join(f"{k} {v}" for k, v in doc["held_out_windows"].items()),
        "",
        "## World-model ablation",
        "",
        "### Seen positions",
        "",
        "The held-out episodes above (placements drawn like the training sets'); L2 / cosine "
        "over all 24 predicted frames, per family.",
        "",
        markdown_table(ab_header, ab_body),
        "",
    ]
    for name, command in ab["not_trained"].items():
        lines.append(f"- {name}: not trained yet (`{command}`)")
    unseen = ab.get("unseen_positions", {})
    lines += ["", "### Action encoding on unseen positions", ""]
    if unseen.get("rows"):
        fams = list(unseen["windows"])
        body = [
            [name]
            + [f"{per[f]['l2']:.3f} / {per[f]['cos']:.3f}" if f in per else "-" for f in fams]
            for name, per in unseen["rows"].items()
        ]
        lines += [
            f"Every episode of `{unseen['data']}` (built by `{unseen['build']}`: the support "
            "raised 4 cm, where the training sets drew 0-2 cm, and new horizontal placements); "
            "L2 / cosine over all 24 predicted frames. Windows: "
            + ", ".join(f"{k} {v}" for k, v in unseen["windows"].items())
            + ".",
            "",
            markdown_table(["action encoding"] + [f"{f} avg" for f in fams], body),
        ]
    else:
        lines.append(f"Not measured: the set is not built (`{unseen.get('build')}`).")
    return "\n".join(lines) + "\n"


def ci_path(directory: str | Path = DEFAULT_DIR) -> Path:
    return Path(directory) / f"{NAME}_ci_slice.npz"


def ci_scores(directory: str | Path = DEFAULT_DIR) -> dict[str, dict]:
    """The learned predictors' scores on the committed CI slice, recomputed from the committed
    checkpoints (no standard sets needed); the test suite compares them with the table's."""
    from vtbench.omnivta.world_model.training import CHECKPOINT_DIR

    with np.load(ci_path(directory)) as z:
        arrays = {k: z[k] for k in z.files}
    families = sorted({k.split("/")[0] for k in arrays})
    vae = encoders()[0]
    models = {"VTWM": (load_model(CHECKPOINT_DIR / "world_model.pt"), None)}
    mse = CHECKPOINT_DIR / "world_model_mse.pt"
    if mse.exists():
        models["deterministic (MSE)"] = (load_model(mse), None)
    learned = predictors(vae, models, models["VTWM"][0].cfg.history)
    out = {}
    for f in families:
        windows = SliceWindows(
            {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith(f + "/")}
        )
        out[f] = score_family({n: learned[n] for n in models}, windows, vae)
    return out


def write_table(doc: dict[str, Any], directory: str | Path = DEFAULT_DIR) -> Path:
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(doc)
    ci = doc.pop("ci_slice")
    arrays = {f"{f}/{k}": v for f, a in ci["windows"].items() for k, v in a.items()}
    np.savez_compressed(ci_path(out), **arrays)
    doc["ci_slice"] = {"file": ci_path(out).name, "scores": ci["scores"], "tolerance": CI_TOLERANCE}
    (out / f"{NAME}.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    path = out / f"{NAME}.md"
    path.write_text(table_markdown(doc))
    return path
