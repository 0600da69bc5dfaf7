"""docs/readme_tables.py: every family README's measured section is generated, under its command."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

import vtbench

ROOT = Path(__file__).resolve().parent.parent
SPEC = importlib.util.spec_from_file_location("readme_tables", ROOT / "docs" / "readme_tables.py")
readme_tables = importlib.util.module_from_spec(SPEC)
sys.modules[SPEC.name] = readme_tables  # its dataclasses look their module up
SPEC.loader.exec_module(readme_tables)


def test_every_task_readme_has_a_generated_section():
    vtbench.env_ids()  # discovers the tasks
    from vtbench.core.registry import TASKS

    assert set(readme_tables.families()) == set(TASKS)


def _record(setting, obj, success, trial):
    return {
        "key": f"VT-Grasp-v0/{setting}/{obj}/default/{trial}",
        "protocol": "paper",
        "env_id": "VT-Grasp-v0",
        "task": "grasp",
        "setting": setting,
        "object": obj,
        "variant": "default",
        "trial": trial,
        "seed": 100_000_000 + trial,
        "env_kwargs": {"object": obj},
        "perturbations": [],
        "success": success,
        "fail": None if success else "crushed",
        "truncated": False,
        "progress": 1.0 if success else 0.5,
        "contact_ratio": 0.5,
        "peak_pad_force_n": 1.0,
        "contact_area_deciles": [4] + [0] * 9,
        "stats": {"max_slip_mm": 0.1},
    }


def test_render_fills_the_section_from_the_leaderboard(tmp_path, monkeypatch):
    records = [_record("O", "grape", True, 0), _record("O", "grape", False, 1)]
    runs = readme_tables.families()["grasp"][:1]
    readme = tmp_path / "tasks" / "grasp" / "README.md"
    readme.parent.mkdir(parents=True)
    readme.write_text(f"# Grasp\n\n{readme_tables.BEGIN}\nstale\n{readme_tables.END}\n\ntail\n")
    board = tmp_path / "expert-paper.json"
    other = {**_record("O", "cuboid", True, 0), "task": "adjust"}
    board.write_text(json.dumps({"complete": True, "records": [*records, other]}))
    monkeypatch.setattr(readme_tables, "ROOT", tmp_path)
    monkeypatch.setattr(readme_tables, "LEADERBOARD", board)

    readme_tables.render("grasp", runs)
    text = readme.read_text()
    assert "stale" not in text and text.endswith("\n\ntail\n")
    assert "vtbench evaluate --agent expert --protocol paper --tasks grasp" in text
    assert "| O | grape | default | 1/2 = 0.50 [0.09, 0.91] | 0.75 | crushed 1 |" in text
    assert "cuboid" not in text  # another family's episodes stay out
    assert "max_slip_mm (mean / max)" in text and "episodes of the leaderboard's expert row" in text

    # A leaderboard row made before the per-episode statistics existed is refused.
    del records[0]["contact_ratio"]
    board.write_text(json.dumps({"complete": True, "records": records}))
    with pytest.raises(SystemExit, match="re-make it"):
        readme_tables.render("grasp", runs)


def test_unknown_family_lists_the_valid_ones():
    with pytest.raises(SystemExit, match=r"valid: .*grasp"):
        readme_tables.main(["laundry", "--render"])
