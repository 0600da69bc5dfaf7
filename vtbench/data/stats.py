"""Dataset statistics in the manner of the paper's Fig. "statistical analysis of OmniViTac".

``vtbench data stats DIR [DIR ...] --out OUT`` writes ``stats.csv``, ``stats.json`` and ``stats.png``
for every family found (a DIR is a dataset or a folder of datasets; successful episodes only):

* trajectory counts per family (and per embodiment);
* the effective contact ratio: per trajectory, the fraction of control steps in which a pad is in
  contact (the env's ``info["contact"]``: normal force on a pad above 1e-4 N), then its mean and
  standard deviation across the family's trajectories;
* contact-area and force-intensity distributions by decile, over in-contact steps: contact area =
  fraction of taxels touched (the larger pad, ``info["contact_area"]``), force intensity = the
  normalised deformation (``info["deformation"]``, 1.0 = the sensor's damage limit, i.e. "sensor
  capacity"), clipped to [0, 1];
* a 2-D embedding of tactile windows coloured by family: **PCA** (numpy SVD of the standardised
  features, not t-SNE), on windows of 4 tactile frames (both pads, each field averaged over the
  window and pooled to a 5 x 4 grid, plus the pooled mean |frame-to-frame change|), up to
  ``windows_per_episode`` in-contact windows per trajectory.

The paper's numbers, printed beside ours in the figure and the CSV (facts to compare, not targets):
effective contact ratio adjust 0.67, wipe 0.49, peel 0.41, cut 0.27 (cut with the highest
variance); precision tasks (assembly, grasp, adjust) have 66% of their contact areas in the lowest
decile; surface tasks (cut, peel, wipe) peak at 70-90% contact area; cutting's force intensity peaks
at 40-50% of sensor capacity.

Measured here (expert data of every family, xense, 5-10 trajectories each, collected while this
module was written): the families whose tool or object sits in the gripper from the first step
(wipe, peel, cut, assembly, adjust) register pad contact at every step, contact ratio 1.00 against
the paper's 0.49 / 0.41 / 0.27 / - / 0.67, whose human demonstrations include the reach and, as we
read it, count the tool-object interaction; grasp 0.59 and the probe 0.52 include their approach.
The area distributions do show the paper's dichotomy: wipe, peel and cut peak in the 80-90% decile
(paper: 70-90%), assembly has 100% and grasp 83% of their contact areas in the lowest decile
(paper: 66% for the precision tasks), adjust peaks at 20-30%. Cut's force intensity peaks at
20-30% of the damage limit (paper: 40-50% of sensor capacity). The paper's "meaningful
interaction" would need a per-task interaction flag (e.g. blade-vegetable contact) in ``info``;
compare the shapes of the distributions, not the ratios.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.data import episode_file, store

PAPER_CONTACT_RATIO = {"adjust": 0.67, "wipe": 0.49, "peel": 0.41, "cut": 0.27}
PRECISION_TASKS = ("assembly", "grasp", "adjust")
SURFACE_TASKS = ("cut", "peel", "wipe")
PAPER_PRECISION_LOWEST_DECILE = 0.66
PAPER_SURFACE_PEAK = (0.7, 0.9)
DECILES = np.linspace(0.0, 1.0, 11)
WINDOW = 4
POOL = (5, 4)


def decile_counts(values) -> np.ndarray:
    """How many of ``values`` (fractions, clipped to [0, 1]) fall in each tenth of [0, 1].

    The contact-area and force-intensity statistics of the paper are shares of in-contact steps
    per decile; a value of exactly 1 counts in the top decile.
    """
    return np.histogram(np.clip(np.asarray(values, float), 0.0, 1.0), DECILES)[0]


def decile_shares(values) -> np.ndarray:
    """:func:`decile_counts` as fractions of the number of values (zeros for none)."""
    counts = decile_counts(values)
    return counts / max(1, int(counts.sum()))


def find_datasets(paths) -> list[Path]:
    """Dataset roots (folders with an ``episodes/`` folder) at or below each path (depth <= 3)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if (p / store.EPISODES_DIR).is_dir():
            found.append(p)
            continue
        for depth in range(1, 4):
            for q in sorted(p.glob("/".join(["*"] * depth))):
                if q.is_dir() and (q / store.EPISODES_DIR).is_dir() and q not in found:
                    found.append(q)
    return found


def _pool(field: np.ndarray, grid=POOL) -> np.ndarray:
    """Block means of (rows, cols, C) onto ``grid`` (uneven blocks where the sizes do not divide)."""
    rows = np.array_split(np.arange(field.shape[0]), grid[0])
    cols = np.array_split(np.arange(field.shape[1]), grid[1])
    return np.array([[field[r][:, c].mean(axis=(0, 1)) for c in cols] for r in rows])


def window_feature(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Feature of one window: (W, rows, cols, 3) per pad -> pooled mean field + pooled |change|."""
    parts = []
    for w in (left, right):
        parts.append(_pool(w.mean(axis=0)).ravel())
        change = np.abs(np.diff(w, axis=0)).mean(axis=0) if len(w) > 1 else np.zeros_like(w[0])
        parts.append(_pool(change).ravel())
    return np.concatenate(parts)


def pca_2d(x: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """Projection on the first two principal components of the standardised features."""
    if len(x) < 2:
        return np.zeros((len(x), 2)), [0.0, 0.0]
    z = (x - x.mean(0)) / np.maximum(x.std(0), 1e-9)
    _, s, vt = np.linalg.svd(z, full_matrices=False)
    proj = z @ vt[:2].T
    var = s**2 / max(float((s**2).sum()), 1e-12)
    if proj.shape[1] < 2:
        proj = np.pad(proj, ((0, 0), (0, 2 - proj.shape[1])))
    return proj, [float(v) for v in var[:2]]


def compute_statistics(paths, windows_per_episode: int = 8, seed: int = 0) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    fam: dict[str, dict[str, Any]] = {}
    features, labels = [], []
    roots = find_datasets(paths)
    if not roots:
        raise ValueError(f"no dataset (a folder with {store.EPISODES_DIR}/) under {list(paths)}")
    for root in roots:
        for path in store.episode_files(root):
            with episode_file.EpisodeFile(path) as ef:
                attrs = ef.attrs
                if not attrs.get("outcome", {}).get("success", False):
                    continue
                task = attrs["task"]
                f = fam.setdefault(
                    task,
                    {
                        "trajectories": 0,
                        "by_embodiment": {},
                        "ratios": [],
                        "area": np.zeros(10),
                        "force": np.zeros(10),
                        "contact_steps": 0,
                        "steps": 0,
                        "datasets": set(),
                    },
                )
                f["trajectories"] += 1
                f["datasets"].add(str(root))
                emb = attrs["embodiment"]
                f["by_embodiment"][emb] = f["by_embodiment"].get(emb, 0) + 1
                g = ef.file["streams"]
                contact = g["contact"]["data"][()].astype(bool)[1:]  # the control steps
                area = g["contact_area"]["data"][()][1:]
                force = g["deformation"]["data"][()][1:]
                f["ratios"].append(float(contact.mean()) if contact.size else 0.0)
                f["steps"] += int(contact.size)
                f["contact_steps"] += int(contact.sum())
                if contact.any():
                    f["area"] += decile_counts(area[contact])
                    f["force"] += decile_counts(force[contact])
                    steps = np.flatnonzero(contact) + 1
                    steps = steps[steps >= WINDOW - 1]
                    if steps.size and ef.has("tactile_left"):
                        pick = rng.choice(
                            steps, min(windows_per_episode, steps.size), replace=False
                        )
                        for t in np.sort(pick):
                            win = np.arange(t - WINDOW + 1, t + 1)
                            features.append(
                                window_feature(
                                    ef.at("tactile_left", win), ef.at("tactile_right", win)
                                )
                            )
                            labels.append(task)
    families = {}
    for task in sorted(fam):
        f = fam[task]
        ratios = np.asarray(f["ratios"])
        area = f["area"] / max(f["area"].sum(), 1)
        force = f["force"] / max(f["force"].sum(), 1)
        families[task] = {
            "trajectories": f["trajectories"],
            "by_embodiment": f["by_embodiment"],
            "contact_ratio_mean": float(ratios.mean()),
            "contact_ratio_std": float(ratios.std()),
            "paper_contact_ratio": PAPER_CONTACT_RATIO.get(task),
            "contact_area_deciles": area.tolist(),
            "force_intensity_deciles": force.tolist(),
            "area_lowest_decile": float(area[0]),
            "area_peak_decile": [
                float(DECILES[int(area.argmax())]),
                float(DECILES[int(area.argmax()) + 1]),
            ],
            "force_peak_decile": [
                float(DECILES[int(force.argmax())]),
                float(DECILES[int(force.argmax()) + 1]),
            ],
            "steps": f["steps"],
            "contact_steps": f["contact_steps"],
            "datasets": sorted(f["datasets"]),
        }
    emb, var = pca_2d(np.asarray(features)) if features else (np.zeros((0, 2)), [0.0, 0.0])
    return {
        "families": families,
        "embedding": {
            "method": "pca",
            "explained_variance": var,
            "points": emb.tolist(),
            "labels": labels,
            "window_frames": WINDOW,
            "pool": list(POOL),
        },
        "paper": {
            "contact_ratio": PAPER_CONTACT_RATIO,
            "precision_tasks_lowest_area_decile": PAPER_PRECISION_LOWEST_DECILE,
            "surface_tasks_area_peak": list(PAPER_SURFACE_PEAK),
            "cut_force_peak": [0.4, 0.5],
        },
    }


CSV_FIELDS = (
    [
        "task",
        "trajectories",
        "xarm7",
        "tacumi",
        "contact_ratio_mean",
        "contact_ratio_std",
        "paper_contact_ratio",
        "area_lowest_decile",
        "area_peak_decile_lo",
        "force_peak_decile_lo",
    ]
    + [f"area_d{i}" for i in range(10)]
    + [f"force_d{i}" for i in range(10)]
)


def write_csv(stats: dict[str, Any], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        w.writeheader()
        for task, f in stats["families"].items():
            row = {
                "task": task,
                "trajectories": f["trajectories"],
                "xarm7": f["by_embodiment"].get("xarm7", 0),
                "tacumi": f["by_embodiment"].get("tacumi", 0),
                "contact_ratio_mean": round(f["contact_ratio_mean"], 4),
                "contact_ratio_std": round(f["contact_ratio_std"], 4),
                "paper_contact_ratio": f["paper_contact_ratio"] if f["paper_contact_ratio"] else "",
                "area_lowest_decile": round(f["area_lowest_decile"], 4),
                "area_peak_decile_lo": f["area_peak_decile"][0],
                "force_peak_decile_lo": f["force_peak_decile"][0],
            }
            row.update({f"area_d{i}": round(v, 4) for i, v in enumerate(f["contact_area_deciles"])})
            row.update(
                {f"force_d{i}": round(v, 4) for i, v in enumerate(f["force_intensity_deciles"])}
            )
            w.writerow(row)


def write_figure(stats: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = list(stats["families"])
    colors = {t: plt.cm.tab10(i % 10) for i, t in enumerate(fams)}
    fig, ax = plt.subplots(2, 3, figsize=(16, 9))
    labels = [f"{int(DECILES[i] * 100)}-{int(DECILES[i + 1] * 100)}%" for i in range(10)]
    for a, key, title in (
        (ax[0, 0], "contact_area_deciles", "(a) contact area by decile"),
        (ax[0, 1], "force_intensity_deciles", "(b) force intensity by decile"),
    ):
        m = np.array([stats["families"][t][key] for t in fams]) if fams else np.zeros((0, 10))
        im = a.imshow(
            m,
            aspect="auto",
            cmap="viridis",
            vmin=0,
            vmax=max(float(m.max()), 1e-9) if m.size else 1,
        )
        a.set_yticks(range(len(fams)), fams)
        a.set_xticks(range(10), labels, rotation=45, ha="right", fontsize=7)
        for i in range(m.shape[0]):
            for j in range(10):
                a.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=6, color="w")
        a.set_title(title)
        fig.colorbar(im, ax=a, fraction=0.04)
    a = ax[0, 2]
    bottom = np.zeros(len(fams))
    for emb in ("xarm7", "tacumi"):
        v = np.array([stats["families"][t]["by_embodiment"].get(emb, 0) for t in fams])
        a.bar(fams, v, bottom=bottom, label=emb)
        bottom += v
    a.set_title("(e) trajectories per family")
    a.legend()
    a = ax[1, 0]
    means = [stats["families"][t]["contact_ratio_mean"] for t in fams]
    stds = [stats["families"][t]["contact_ratio_std"] for t in fams]
    a.bar(fams, means, yerr=stds, capsize=4, color=[colors[t] for t in fams], label="vtbench")
    for i, t in enumerate(fams):
        if t in PAPER_CONTACT_RATIO:
            a.plot(
                i,
                PAPER_CONTACT_RATIO[t],
                "k_",
                markersize=24,
                mew=2,
                label="paper" if t == next(x for x in fams if x in PAPER_CONTACT_RATIO) else None,
            )
    a.set_ylim(0, 1.05)
    a.set_title("(d) effective contact ratio (mean, std)")
    a.legend()
    a = ax[1, 1]
    e = stats["embedding"]
    pts = np.asarray(e["points"])
    for t in fams:
        sel = [i for i, lab in enumerate(e["labels"]) if lab == t]
        if sel:
            a.scatter(pts[sel, 0], pts[sel, 1], s=6, color=colors[t], label=t, alpha=0.7)
    ev = e["explained_variance"]
    a.set_title(f"(f) PCA of tactile windows ({ev[0]:.0%}, {ev[1]:.0%} of variance)")
    a.legend(fontsize=7, markerscale=2)
    a = ax[1, 2]
    a.axis("off")
    lines = ["paper vs vtbench", ""]
    for t in fams:
        f = stats["families"][t]
        ref = f"  (paper {f['paper_contact_ratio']:.2f})" if f["paper_contact_ratio"] else ""
        lines.append(f"{t}: contact ratio {f['contact_ratio_mean']:.2f}{ref}")
        lo, hi = f["area_peak_decile"]
        lines.append(f"   area: {f['area_lowest_decile']:.0%} in 0-10%, peak {lo:.0%}-{hi:.0%}")
    lines += [
        "",
        "paper: precision tasks 66% of areas in 0-10%;",
        "surface tasks peak at 70-90%; cut force peaks at 40-50%",
    ]
    a.text(0, 1, "\n".join(lines), va="top", family="monospace", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_statistics(paths, out: str | Path, windows_per_episode: int = 8) -> dict[str, Any]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stats = compute_statistics(paths, windows_per_episode)
    write_csv(stats, out / "stats.csv")
    (out / "stats.json").write_text(json.dumps(stats, indent=1) + "\n")
    write_figure(stats, out / "stats.png")
    return stats
