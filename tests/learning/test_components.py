"""Learned components: found by name, trained through `vtbench train --component`, loaded by name."""

from __future__ import annotations

import pytest

from vtbench.cli import main
from vtbench.core.errors import UnknownNameError
from vtbench.learning.components import components, get_component, load_component

NAMES = sorted(components())


def test_the_in_tree_components_are_found():
    assert {"tactile_vae", "tactile_pointnet"} <= set(NAMES)
    with pytest.raises(UnknownNameError, match="tactile_vae"):
        get_component("tactile_vea")


@pytest.mark.parametrize("name", NAMES)
def test_a_component_without_its_checkpoint_says_how_to_train_it(name, tmp_path):
    c = get_component(name)
    assert c.name == name and c.description and callable(c.train) and callable(c.load)
    with pytest.raises(FileNotFoundError, match=f"vtbench train --component {name} --install"):
        load_component(name, tmp_path / "missing.pt")


@pytest.mark.parametrize("name", NAMES)
def test_train_refuses_agent_only_flags_and_foreign_overrides(name, capsys):
    assert main(["train", "--component", name, "--task", "grasp"]) == 2
    assert "for agents" in capsys.readouterr().err
    assert main(["train", "--component", name, "--set", "policy.x=1"]) == 2
    assert "policy.x" in capsys.readouterr().err


def test_train_needs_an_agent_or_a_component_and_an_agent_needs_a_task(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--task", "grasp"])
    assert main(["train", "--agent", "dp"]) == 2
    assert "--task FAMILY" in capsys.readouterr().err
