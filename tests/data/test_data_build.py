"""``vtbench data build``: recipes as data, verified sets and manifests with content hashes."""

import hashlib
import json

import pytest

from vtbench.data.build import build, load_recipe, report_table
from vtbench.data.store import sha256_file

RECIPE = {
    "name": "tiny",
    "version": 1,
    "description": "two probe episodes, one perturbed",
    "defaults": {"objects": "box", "episodes": 2, "image_size": 32, "recovery_fraction": 0.5},
    "families": {"probe": {"max_attempts": 10}},
}


def write(tmp_path, doc):
    path = tmp_path / "recipe.json"
    path.write_text(json.dumps(doc))
    return path


def test_the_standard_recipe_covers_the_six_families_with_recovery_episodes():
    recipe = load_recipe("standard")
    assert set(recipe.families) == {"wipe", "peel", "cut", "assembly", "grasp", "adjust"}
    for fam in recipe.families:
        s = recipe.settings(fam)
        assert s["episodes"] >= 30 and s["recovery_fraction"] >= 0.2 and s["objects"] == "train"


def test_build_writes_verified_manifests_and_resumes(tmp_path):
    recipe = load_recipe(write(tmp_path, RECIPE))
    root = tmp_path / "sets"
    top = build(recipe, root=root, progress=False)
    manifest_path = root / "probe" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    assert manifest["recipe"]["sha256"] == recipe.sha256
    assert manifest["totals"]["episodes"] == 2 and manifest["totals"]["perturbed"] == 1
    for ep in manifest["episodes"]:
        assert ep["sha256"] == sha256_file(root / "probe" / ep["file"])
    digest = hashlib.sha256(manifest_path.read_bytes()).hexdigest()
    assert top["families"]["probe"]["manifest_sha256"] == digest
    assert "| probe | 2 | 1 (50%) |" in report_table(top)
    again = build(recipe, root=root, progress=False)  # nothing new to collect
    assert again["families"]["probe"]["episodes"] == 2
    assert json.loads(manifest_path.read_text())["episodes"] == manifest["episodes"]
    more = load_recipe(
        write(tmp_path, {**RECIPE, "defaults": {**RECIPE["defaults"], "episodes": 3}})
    )
    grown = build(more, root=root, progress=False)
    assert grown["families"]["probe"]["episodes"] == 3
    assert grown["families"]["probe"]["recipe_sha256"] == more.sha256 != recipe.sha256
    other = {**RECIPE["defaults"], "episodes": 3, "image_size": 48}
    changed = load_recipe(write(tmp_path, {**RECIPE, "defaults": other}))
    with pytest.raises(ValueError, match="image_size"):
        build(changed, root=root, progress=False)


def test_recipe_errors_name_what_is_wrong(tmp_path):
    bad = {**RECIPE, "families": {"probe": {"episode": 3}}}
    with pytest.raises(ValueError, match=r"unknown setting.*'episode'"):
        load_recipe(write(tmp_path, bad))
    with pytest.raises(Exception, match="standard"):
        load_recipe("no_such_recipe")
    with pytest.raises(Exception, match="probe"):
        load_recipe(write(tmp_path, RECIPE)).settings("wipe")


def test_a_build_keeps_the_families_a_concurrent_build_wrote(tmp_path, monkeypatch):
    """Two ``vtbench data build --families X`` jobs on one root both land in its manifest."""
    import vtbench.data.build as build_module

    recipe = load_recipe(write(tmp_path, RECIPE))
    root = tmp_path / "sets"
    build_family = build_module.build_family

    def beside_another_build(*args, **kwargs):
        manifest = build_family(*args, **kwargs)
        # Another job finishes its family while this one collects.
        (root / "manifest.json").write_text(json.dumps({"families": {"other": {"episodes": 5}}}))
        return manifest

    monkeypatch.setattr(build_module, "build_family", beside_another_build)
    top = build(recipe, root=root, progress=False)
    assert set(top["families"]) == {"other", "probe"}
    assert json.loads((root / "manifest.json").read_text()) == top
