"""VT-Adjust-v0: failure rules, the controlled-slip band, tactile curl, the expert per object."""

from __future__ import annotations

import dataclasses
import os

import gymnasium as gym
import numpy as np
import pytest
from vtbench.tasks.adjust.objects import OBJECTS, spin_radius
from vtbench.tasks.adjust.task import ROTATION_GOAL_DEG

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.errors import UnknownNameError
from vtbench.core.task import UNSEEN_HEIGHTS

os.environ.setdefault("OMP_NUM_THREADS", "1")

ENV_ID = "VT-Adjust-v0"


def make(**kwargs):
    kwargs.setdefault("obs_mode", "tactile")
    kwargs.setdefault("privileged", True)
    return gym.make(ENV_ID, **kwargs)


def width_action(width: float, dz: float = 0.0) -> np.ndarray:
    """Hold the pose (optionally move down/up, normalised) and command a gripper width."""
    a = np.zeros(7, np.float32)
    a[2] = dz
    a[6] = 2.0 * width - 1.0
    return a


def run_expert(env, seed: int, limit: int | None = None, on_step=None):
    expert = env.unwrapped.task.expert()
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    steps = 0
    while limit is None or steps < limit:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        if on_step is not None:
            on_step(obs, info, expert)
        if terminated or truncated:
            break
    return info


# -- names and ranges -----------------------------------------------------------------------------
def test_unknown_object_lists_the_valid_ones():
    with pytest.raises(UnknownNameError) as err:
        make(object="banana")
    for name in OBJECTS:
        assert name in str(err.value)


def test_out_of_range_numbers_are_rejected():
    with pytest.raises(ValueError, match="height_offset"):
        make(height_offset=-0.01)
    with pytest.raises(ValueError, match="start_angle_max_deg"):
        make(start_angle_min_deg=0.0, start_angle_max_deg=-5.0)


def test_object_tables():
    task = gym.make(ENV_ID, obs_mode="state").unwrapped.task
    assert task.train_objects == ("test_tube", "pencil", "cuboid", "cylinder", "triangular_prism")
    assert task.eval_objects == ("cuboid", "cylinder")
    assert task.config.object == "cuboid"  # default: the first evaluation object
    # a line (zero-height patch) spins about a quarter of its length
    assert spin_radius(0.014, 0.0) == pytest.approx(0.0035, rel=1e-3)


# -- the controlled-slip band ---------------------------------------------------------------------
def test_grip_band_tight_holds_loose_drops():
    """Too tight: the object never turns (no progress). Too loose: it slides out (dropped)."""
    env = make(object="cuboid", height_offset=0.0)
    env.reset(seed=3)
    start = env.unwrapped.task.start_width
    for _ in range(150):
        _, _, terminated, _, info = env.step(width_action(start))
        assert not terminated
    assert abs(info["rotation_deg"]) < 3.0 and info["progress"] < 0.05
    assert info["held"] == 1.0
    for _ in range(40):
        _, _, terminated, _, info = env.step(width_action(1.0))
        if terminated:
            break
    assert info["fail"] == "dropped" and not info["success"]


def test_scripted_slip_inside_the_band_succeeds():
    """Open-loop: ease the squeeze in small steps; once it has turned 70 deg, squeeze again."""
    env = make(object="cylinder", height_offset=0.0)
    _, info = env.reset(seed=5)
    width = env.unwrapped.task.start_width
    turned_at = None
    for _ in range(500):
        if turned_at is None:
            if info["rotation_deg"] >= 70.0:
                turned_at = info["grip_force"]
                width -= 0.03
            else:
                width += 0.0008
        _, _, terminated, truncated, info = env.step(width_action(width))
        if terminated or truncated:
            break
    assert info["success"], info
    assert info["rotation_deg"] >= ROTATION_GOAL_DEG
    # it turned at a grip well below the start squeeze
    assert 0.05 < turned_at < 0.8 * env.unwrapped.task.start_grip_n


def test_crushed_when_the_grip_exceeds_the_objects_limit():
    env = make(object="test_tube")
    task = env.unwrapped.task
    task.obj = dataclasses.replace(task.obj, crush_force_n=2.5)  # a fragile tube
    env.reset(seed=0)
    info = {}
    for _ in range(30):
        _, _, terminated, _, info = env.step(width_action(0.0))
        if terminated:
            break
    assert info["fail"] == "crushed"


def test_sensor_damage_when_driven_into_the_stand():
    env = make(object="cuboid", height_offset=0.0)
    env.reset(seed=0)
    info = {}
    for _ in range(150):
        _, _, terminated, _, info = env.step(width_action(0.0, dz=-0.15))
        if terminated:
            break
    assert info["fail"] == "sensor_damage"
    assert info["max_deformation"] > 1.0


# -- G protocol: the stand height matters ---------------------------------------------------------
@pytest.mark.parametrize("obj", ["cuboid", "cylinder"])
def test_raised_stand_is_in_the_way_of_the_turn(obj):
    """At the unseen heights the free end, swung down from the start height, reaches the stand."""
    for height, in_the_way in ((0.0, False), (UNSEEN_HEIGHTS[0], True), (UNSEEN_HEIGHTS[1], True)):
        env = make(object=obj, height_offset=height)
        obs, _ = env.reset(seed=0)
        p = obs["privileged"]
        lowest = p[6] + p[7]  # free length + half width below the TCP
        assert (lowest + p[5] > 0.0) == in_the_way  # p[5]: stand top minus TCP height


# -- the expert, per object class -----------------------------------------------------------------
@pytest.mark.parametrize("obj", list(OBJECTS))
def test_expert_succeeds(obj):
    info = run_expert(make(object=obj), seed=1000)
    assert info["success"], info
    assert info["fail"] == ""


def test_expert_succeeds_at_an_unseen_height_and_on_tacumi():
    assert run_expert(make(object="cylinder", height_offset=UNSEEN_HEIGHTS[1]), seed=7)["success"]
    assert run_expert(make(object="cuboid", embodiment="tacumi"), seed=8)["success"]


def test_the_experts_width_command_is_a_function_of_the_observation(stateless_width_check):
    """While it eases the grip, the expert's width command depends on the observation (and its
    seeded constants), not on its history. An expert that integrates its own command (start
    width plus a step per step) fails this, and a policy cannot imitate what it cannot observe."""

    def prepare(fresh, first, phase):
        fresh.act(first)  # the lift target
        fresh.set_phase(phase)

    info, checked = stateless_width_check(make(object="cuboid"), 3, ("loosen",), prepare)
    assert info["success"] and checked >= 10, (info, checked)


# -- tactile: torsional shear ---------------------------------------------------------------------
def _curl(field: np.ndarray, pitch_mm: float) -> float:
    """sum over markers of (r x u)_z about the contact centroid (z-weighted), pad frame, mm^2."""
    rows, cols = field.shape[:2]
    x = (np.arange(rows) - (rows - 1) / 2)[:, None] * pitch_mm
    y = (np.arange(cols) - (cols - 1) / 2)[None, :] * pitch_mm
    w = np.clip(field[..., 2], 0.0, None)
    cx, cy = (w * x).sum() / w.sum(), (w * y).sum() / w.sum()
    return float(((x - cx) * field[..., 1] - (y - cy) * field[..., 0]).sum())


def test_rotation_shows_a_curl_field_with_the_rotations_sign():
    """While the object turns (free end down, counter-clockwise about the left pad's outward
    normal), tactile_left's x/y field curls counter-clockwise (positive) and tactile_right's
    mirrors it; before the turn, held still, the curl is at the noise level."""
    env = make(object="cylinder")
    pitch = env.unwrapped.tactile_spec.pitch_m * 1000.0
    still, turning = [], []

    def on_step(obs, info, expert):
        c = (_curl(obs["tactile_left"], pitch), _curl(obs["tactile_right"], pitch))
        if expert.phase in ("lift", "settle") or (
            expert.phase == "loosen"
            and abs(info["rotation_deg"]) < 0.5
            and abs(info["rotation_rate_deg_s"]) < 2.0
        ):
            still.append(c)
        elif info["rotation_rate_deg_s"] > 20.0:
            turning.append(c)

    info = run_expert(env, seed=11, on_step=on_step)
    assert info["success"]
    still, turning = np.array(still), np.array(turning)
    assert len(turning) >= 5 and len(still) >= 5
    noise = np.abs(still).max()
    assert np.all(turning[:, 0] > 0) and np.all(turning[:, 1] < 0)
    assert np.median(turning[:, 0]) > 5 * noise and np.median(-turning[:, 1]) > 5 * noise


def test_info_and_privileged():
    env = make()
    obs, info = env.reset(seed=0)
    assert obs["privileged"].shape == (env.unwrapped.task.privileged_layout.size,)
    for key in ("rotation_deg", "rotation_rate_deg_s", "grip_force", "held", "height_offset"):
        assert key in info
    assert 0.0 <= info["height_offset"] <= 0.02  # drawn from the training range
    assert info["contact"] and info["held"] == 1.0  # it starts held
