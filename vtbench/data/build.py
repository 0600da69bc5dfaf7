"""Standard demonstration sets from a recipe: ``vtbench data build [--families wipe,grasp]``.

A *recipe* (``vtbench/data/recipes/<name>.json``, data, not code) fixes everything that decides a
training set: per family the objects, episodes per object, embodiment, sensor, image size,
observation mode, seeds and the share of perturbed recovery episodes (its ``defaults``, overridden
per family). :func:`build` runs :func:`vtbench.data.collect.collect` for each family into
``ROOT/<family>`` (resumable: run it again after an interruption; finished episodes are kept),
verifies every file (:func:`vtbench.data.verify.verify_dataset`, every HDF5 chunk read back), and
writes

* ``ROOT/<family>/manifest.json``: the recipe (name, version, sha256 of its content), the family's
  settings, every episode file with its sha256, size, object, seed, steps and whether it was
  perturbed, the totals (episodes, bytes, perturbed share) and the collection time;
* ``ROOT/manifest.json``: the recipe, and per family the sha256 of its manifest, the recipe
  version it was built with, episodes, bytes and time.

A recipe may change between builds (more episodes for one family, say): each family's manifest
records the recipe it was last built with, and a change that would alter the episodes already
collected (sensor, image size, seeds, perturbed share...) is refused by ``vtbench collect``
(collect into another ``--root``).

A model trained on a family's set records the sha256 of that family's ``manifest.json``
(:func:`vtbench.learning.agent.dataset_hash`), so a checkpoint names the exact data it saw.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtbench.data import store
from vtbench.data.episode_file import write_json_atomic

RECIPES_DIR = Path(__file__).parent / "recipes"
DEFAULT_ROOT = "runs/data/{recipe}"
MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "vtbench-data-manifest/v1"


class DataBuildError(RuntimeError):
    """A family's set could not be completed or failed verification."""


@dataclass(frozen=True)
class Recipe:
    name: str
    version: int
    description: str
    defaults: dict[str, Any]
    families: dict[str, dict[str, Any]]

    def settings(self, family: str) -> dict[str, Any]:
        if family not in self.families:
            from vtbench.core.errors import unknown_name

            raise unknown_name(f"family of recipe {self.name!r}", family, list(self.families))
        return {**self.defaults, **self.families[family]}

    @property
    def sha256(self) -> str:
        """Hash of what decides the data (not the prose)."""
        doc = {
            "name": self.name,
            "version": self.version,
            "defaults": self.defaults,
            "families": self.families,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "sha256": self.sha256}


def available_recipes() -> list[str]:
    return sorted(p.stem for p in RECIPES_DIR.glob("*.json"))


def load_recipe(name_or_path: str | Path) -> Recipe:
    """A recipe by name (``vtbench/data/recipes/<name>.json``) or from a JSON file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = RECIPES_DIR / f"{name_or_path}.json"
    if not path.is_file():
        from vtbench.core.errors import unknown_name

        raise unknown_name("recipe", str(name_or_path), available_recipes())
    doc = json.loads(path.read_text())
    recipe = Recipe(
        name=str(doc["name"]),
        version=int(doc["version"]),
        description=str(doc.get("description", "")),
        defaults=dict(doc.get("defaults", {})),
        families={k: dict(v) for k, v in doc["families"].items()},
    )
    from vtbench.data.collect import CollectConfig

    allowed = {f.name for f in dataclasses.fields(CollectConfig)} - {"task", "out", "workers"}
    for fam in recipe.families:
        unknown = sorted(set(recipe.settings(fam)) - allowed)
        if unknown:
            raise ValueError(
                f"recipe {path}: unknown setting(s) {unknown} for {fam!r}; "
                f"valid: {', '.join(sorted(allowed))}"
            )
    return recipe


def family_manifest(
    root: Path, recipe: Recipe, family: str, collect_seconds: float
) -> dict[str, Any]:
    entries = [e for e in store.load_index(root) if e.get("kind") == "episode"]
    entries.sort(key=lambda e: e["file"])
    keep = ("file", "sha256", "bytes", "object", "embodiment", "sensor", "seed", "perturbed")
    episodes = [{**{k: e.get(k) for k in keep}, "steps": e.get("steps")} for e in entries]
    n = len(episodes)
    total = sum(int(e["bytes"]) for e in episodes)
    perturbed = sum(bool(e["perturbed"]) for e in episodes)
    objects = sorted({e["object"] for e in episodes})
    return {
        "format": MANIFEST_FORMAT,
        "recipe": {"name": recipe.name, "version": recipe.version, "sha256": recipe.sha256},
        "family": family,
        "settings": recipe.settings(family),
        "totals": {
            "episodes": n,
            "objects": objects,
            "steps": sum(int(e["steps"] or 0) for e in episodes),
            "bytes": total,
            "mb_per_episode": round(total / n / 1e6, 3) if n else None,
            "perturbed": perturbed,
            "perturbed_share": round(perturbed / n, 4) if n else None,
            "collect_seconds": round(collect_seconds, 1),
        },
        "episodes": episodes,
    }


def _previous_seconds(root: Path) -> float:
    """Collection time already spent on ``root`` (its manifest, else its last collect run)."""
    path = root / MANIFEST_NAME
    if path.exists():
        return float(json.loads(path.read_text())["totals"]["collect_seconds"])
    last = store.load_dataset_meta(root).get("last_collect") or {}
    return float(last.get("seconds", 0.0))


def build_family(
    recipe: Recipe, family: str, root: Path, workers: int = 1, progress: bool = True
) -> dict[str, Any]:
    """Collects (or resumes), verifies and manifests one family's set; returns its manifest."""
    from vtbench.data.collect import CollectConfig, collect
    from vtbench.data.verify import verify_dataset

    out = root / family
    before = _previous_seconds(out) if out.exists() else 0.0
    settings = recipe.settings(family)
    cfg = CollectConfig(
        task=family, out=str(out), workers=workers, progress=progress, **_typed(settings)
    )
    summary = collect(cfg)
    spent = before + (summary.seconds if summary.new else 0.0)
    if summary.errors:
        raise DataBuildError(
            f"{family}: {len(summary.errors)} slot(s) failed with a dead worker; run the build "
            f"again to retry them ({', '.join(sorted(summary.errors)[:5])})"
        )
    report = verify_dataset(out)
    if not report.passed:
        bad = ", ".join(sorted(report.problems)[:5])
        raise DataBuildError(
            f"{family}: verification failed for {len(report.problems)} file(s): {bad}"
        )
    manifest = family_manifest(out, recipe, family, spent)
    exhausted = store.load_dataset_meta(out).get("exhausted_slots") or {}
    manifest["totals"]["slots_given_up"] = sorted(exhausted)
    write_json_atomic(out / MANIFEST_NAME, manifest)
    return manifest


def _typed(settings: dict[str, Any]) -> dict[str, Any]:
    s = dict(settings)
    if isinstance(s.get("objects"), list):
        s["objects"] = tuple(s["objects"])
    return s


def build(
    recipe: Recipe,
    families: list[str] | None = None,
    root: str | Path | None = None,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Builds ``families`` (default: all of the recipe's) under ``root``; writes the manifests."""
    root = Path(root or DEFAULT_ROOT.format(recipe=recipe.name))
    families = list(families or recipe.families)
    for fam in families:
        recipe.settings(fam)  # unknown families fail before any work
    root.mkdir(parents=True, exist_ok=True)
    top_path = root / MANIFEST_NAME
    top: dict[str, Any] = {}
    for fam in families:
        t0 = time.perf_counter()
        manifest = build_family(recipe, fam, root, workers, progress)
        path = root / fam / MANIFEST_NAME
        # Re-read just before writing: builds of other families may run beside this one.
        previous = json.loads(top_path.read_text()) if top_path.exists() else {}
        top = {
            "format": MANIFEST_FORMAT,
            "recipe": recipe.to_dict(),
            "families": dict(previous.get("families", {})),
        }
        top["families"][fam] = {
            "manifest_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "recipe_sha256": manifest["recipe"]["sha256"],
            **{k: v for k, v in manifest["totals"].items() if k != "objects"},
            "this_build_seconds": round(time.perf_counter() - t0, 1),
        }
        write_json_atomic(top_path, top)
    return top


def report_table(top: dict[str, Any]) -> str:
    """The per-family Markdown table of a root manifest (episodes, size, time)."""
    lines = [
        "| family | episodes | perturbed | steps | disk (MB) | MB / episode | collect time (min) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for fam, t in top["families"].items():
        lines.append(
            f"| {fam} | {t['episodes']} | {t['perturbed']} ({t['perturbed_share']:.0%}) | "
            f"{t['steps']} | {t['bytes'] / 1e6:.0f} | {t['mb_per_episode']:.2f} | "
            f"{t['collect_seconds'] / 60:.1f} |"
        )
    return "\n".join(lines)
