"""The held-tool rules and helpers, and the collision bits of every registered env's scene."""

from __future__ import annotations

import importlib
from types import SimpleNamespace

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import vtbench
from vtbench.sim.gripper import GripperConfig
from vtbench.sim.held_tool import (
    DROPPED,
    SLIPPED,
    Collision,
    DropRule,
    GripWatch,
    gripper_width,
    mat_to_quat,
    yaw_mat,
    yaw_quat,
)

TOOL = 7


def pads(*forces):
    """Pad states: a pad with a force touches the tool, one with None touches nothing."""
    return [
        SimpleNamespace(
            in_contact=f is not None, contact_body=TOOL if f else -1, normal_force=f or 0
        )
        for f in forces
    ]


def test_dropped_after_the_lost_steps_and_reset_by_a_touch():
    watch = GripWatch(DropRule(steps=3))
    assert [watch.update(pads(None, None), TOOL) for _ in range(2)] == ["", ""]
    assert watch.update(pads(2.0, None), TOOL) == ""  # one pad back on it: counting restarts
    assert [watch.update(pads(None, None), TOOL) for _ in range(3)] == ["", "", DROPPED]
    watch.reset()
    assert watch.update(pads(None, None), TOOL) == ""


def test_a_slip_past_the_lost_limit_counts_as_lost():
    watch = GripWatch(DropRule(steps=2, lost_slip_m=0.015))
    both = pads(3.0, 3.0)
    assert watch.update(both, TOOL, slip_m=0.02) == ""
    assert watch.update(both, TOOL, slip_m=0.02) == DROPPED


def test_away_drops_at_once_and_slipped_needs_both_pads_squeezing():
    rule = DropRule(steps=3, away_m=0.02, slip_m=0.006, slip_rad=0.35, grip_min_n=1.0)
    assert GripWatch(rule).update(pads(3.0, 3.0), TOOL, away_m=0.03) == DROPPED
    assert GripWatch(rule).update(pads(3.0, 3.0), TOOL, slip_m=0.007) == SLIPPED
    assert GripWatch(rule).update(pads(3.0, 3.0), TOOL, slip_rad=0.4) == SLIPPED
    assert GripWatch(rule).update(pads(3.0, 0.5), TOOL, slip_m=0.007) == ""  # grip too light
    assert GripWatch(rule).update(pads(3.0, None), TOOL, slip_m=0.007) == ""


def test_width_and_yaw_helpers():
    g = GripperConfig()
    assert gripper_width(g.max_opening_m, g) == 1.0
    assert gripper_width(0.0425, g) == pytest.approx(0.5)
    yaw = 0.4
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, yaw_quat(yaw))
    np.testing.assert_allclose(mat.reshape(3, 3), yaw_mat(yaw), atol=1e-12)
    np.testing.assert_allclose(mat_to_quat(yaw_mat(yaw)), yaw_quat(yaw), atol=1e-12)


@pytest.mark.parametrize("env_id", vtbench.env_ids())
def test_scene_uses_only_the_collision_bits(env_id):
    env = gym.make(env_id, obs_mode="tactile")
    model = env.unwrapped.model
    known = int(sum(Collision))
    bits = model.geom_contype | model.geom_conaffinity
    unknown = sorted({int(b) & ~known for b in bits} - {0})
    assert not unknown, f"{env_id} uses collision bits outside vtbench.sim.held_tool.Collision"
    # The two pads (a gel and its rigid backing each) never collide with each other.
    pad = model.geom_contype == Collision.PAD
    assert pad.sum() == 4 and not (model.geom_conaffinity[pad] & Collision.PAD).any()
    env.close()


@pytest.mark.parametrize(
    ("env_id", "tool"), [("VT-Wipe-v0", "wipe/tool"), ("VT-Cut-v0", "cut/knife")]
)
def test_grip_pairs_carry_the_pads_contact_with_the_tasks_fix(env_id, tool):
    env = gym.make(env_id, obs_mode="tactile")
    u = env.unwrapped
    model = u.model
    grip = importlib.import_module(type(u.task).__module__).GRIP
    pads = u.embodiment.gripper_config
    pairs = [model.pair(i) for i in range(model.npair) if model.pair(i).name.startswith(tool)]
    assert len(pairs) == 2
    for pair in pairs:
        assert pair.dim[0] == grip.condim
        assert pair.solref[0] == pytest.approx(pads.pad_solref[0])
        assert pair.solref[1] == pytest.approx(grip.damping_scale * pads.pad_solref[1])
        expected = grip.solref_friction or (0.0, 0.0)
        np.testing.assert_allclose(model.pair_solreffriction[pair.id], expected)
    body = model.body(tool).id
    excluded = [(sig >> 16, sig & 0xFFFF) for sig in model.exclude_signature.tolist()]
    assert sum(body in pair for pair in excluded) == (2 if grip.exclude else 0)
    env.close()
