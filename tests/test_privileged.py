"""The privileged layout: named fields, and every registered task's layout against its vector and page."""

from __future__ import annotations

import inspect
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import vtbench
from vtbench.core.errors import UnknownNameError
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import get_task

ENV_IDS = vtbench.env_ids()


def test_pack_and_read_round_trip():
    layout = PrivilegedLayout.parse("pos(3) yaw ridge(2,3)")
    assert layout.size == 10 and layout.names == ("pos", "yaw", "ridge")
    ridge = np.arange(6.0).reshape(2, 3)
    vec = layout.pack(pos=[1, 2, 3], yaw=0.5, ridge=ridge)
    np.testing.assert_array_equal(vec, [1, 2, 3, 0.5, 0, 1, 2, 3, 4, 5])
    fields = layout.read(vec.astype(np.float32))
    assert fields["yaw"] == np.float32(0.5) and np.ndim(fields["yaw"]) == 0
    np.testing.assert_array_equal(fields["ridge"], ridge)
    assert layout.slice("ridge") == slice(4, 10)


def test_layout_errors_name_what_is_wrong():
    layout = PrivilegedLayout.parse("pos(3) yaw")
    with pytest.raises(ValueError, match=r"missing \['yaw'\], unknown \['speed'\]"):
        layout.pack(pos=[0, 0, 0], speed=1.0)
    with pytest.raises(ValueError, match="'pos' has 2 values"):
        layout.pack(pos=[0, 0], yaw=0.0)
    with pytest.raises(UnknownNameError, match="valid privileged fields: pos, yaw"):
        layout.slice("rate")
    with pytest.raises(ValueError, match="3 values, the layout 4"):
        layout.read(np.zeros(3))
    with pytest.raises(ValueError, match="declared twice"):
        PrivilegedLayout.parse("a a(2)")
    with pytest.raises(ValueError, match="write name, name"):
        PrivilegedLayout.parse("a(2")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_layout_covers_the_privileged_vector(env_id):
    env = gym.make(env_id, obs_mode="tactile", privileged=True)
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step(np.zeros(7, np.float32))
    u = env.unwrapped
    layout = u.task.privileged_layout
    vec = u.task.privileged(u.model, u.data)
    assert vec.shape == (layout.size,) == obs["privileged"].shape
    fields = layout.read(obs["privileged"])
    assert list(fields) == list(layout.names)
    rebuilt = np.concatenate([np.ravel(fields[n]) for n in layout.names])
    np.testing.assert_array_equal(rebuilt, obs["privileged"])
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_layout_names_are_on_the_task_page(env_id):
    cls = get_task(env_id.split("-")[1].lower())
    names = cls.privileged_layout.names
    assert names, f"{cls.__name__} declares no privileged fields"
    doc = inspect.getdoc(cls)
    missing = [n for n in names if f"``{n}``" not in doc]
    assert not missing, f"{cls.__name__}'s docstring does not name {missing}"
    readme = Path(inspect.getfile(cls)).with_name("README.md")
    if readme.exists():
        text = readme.read_text()
        missing = [n for n in names if f"`{n}`" not in text]
        assert not missing, f"{readme.parent.name}/README.md does not name {missing}"


def test_columns_follow_the_names_in_order():
    layout = PrivilegedLayout.parse("pos(3) yaw ridge(2,3)")
    assert layout.columns(("yaw", "pos")) == (3, 0, 1, 2)
    assert layout.columns(("ridge",)) == tuple(range(4, 10))
    with pytest.raises(UnknownNameError, match="valid privileged fields"):
        layout.columns(("mass",))


# What no camera measures: physical parameters, progress, the expert's bookkeeping.
NOT_OBSERVABLE = (
    "mass",
    "friction",
    "crush_force",
    "force",
    "force_band",
    "peeled",
    "frontier",
    "cut_fraction",
    "front_z",
    "erased",
    "ink",
    "success_fraction",
    "erase_length",
    "clearance",
    "estimate_error",
    "start_width",
    "turn_squeeze",
)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_task_declares_which_privileged_fields_a_camera_could_measure(env_id):
    task = get_task(env_id.split("-")[1].lower())
    fields = task.observable_fields
    assert fields, f"{task.name} declares no observable_fields (the state-oracle agents' input)"
    assert len(set(fields)) == len(fields)
    assert set(fields) <= set(task.privileged_layout.names)
    assert not set(fields) & set(NOT_OBSERVABLE), set(fields) & set(NOT_OBSERVABLE)
    env = gym.make(env_id, obs_mode="state", privileged=True)
    obs, _ = env.reset(seed=0)
    state = obs["privileged"][list(task.privileged_layout.columns(fields))]
    assert np.isfinite(state).all()
    env.close()
