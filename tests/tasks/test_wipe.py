"""VT-Wipe-v0: the ink model's force band, the failure rules, the expert, the object table."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from vtbench.tasks.wipe.ink import InkLayer, scribble
from vtbench.tasks.wipe.objects import EVAL_OBJECTS, OBJECTS, TRAIN_OBJECTS
from vtbench.tasks.wipe.task import HEAD_HALF, RISER_M, WipeTask

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.errors import UnknownNameError
from vtbench.perturb import VerticalDisplacement
from vtbench.sim.held_tool import DROPPED, SLIPPED

BAND = (1.5, 8.0)
ERASE_LENGTH = 0.01


def make(obj="vase_white", **kw):
    return gym.make("VT-Wipe-v0", object=obj, obs_mode="tactile", privileged=True, **kw)


def flat_patch_layer():
    """Cells on a 2 mm grid in the head frame plane z = face (touching a flat face)."""
    x, y = np.meshgrid(np.linspace(-0.02, 0.02, 21), np.linspace(-0.03, 0.03, 31), indexing="ij")
    cells = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, HEAD_HALF[2])])
    layer = InkLayer(cells, ERASE_LENGTH, BAND)
    layer.reset(np.ones(len(cells), bool))
    return layer, cells


def rub(layer, cells, force, slide_per_step=0.001, steps=30, compression=0.002):
    """Slides the (flat) surface under the head along y, returns the ink removed."""
    removed = 0.0
    for k in range(steps):
        q = cells.copy()
        q[:, 1] += k * slide_per_step
        removed += layer.step(q, HEAD_HALF, force, compression)
    return removed


# -- the ink model ---------------------------------------------------------------------------------
def test_ink_erases_only_inside_the_force_band():
    for force, expect in (
        (0.5, False),
        (BAND[0] - 0.01, False),
        (3.0, True),
        (BAND[1], True),
        (BAND[1] + 0.5, False),
        (20.0, False),
    ):
        layer, cells = flat_patch_layer()
        removed = rub(layer, cells, force)
        assert (removed > 0) == expect, (force, removed)


def test_ink_needs_sliding_and_scales_with_distance():
    layer, cells = flat_patch_layer()
    assert rub(layer, cells, 3.0, slide_per_step=0.0) == 0.0  # pressing without sliding
    layer, cells = flat_patch_layer()
    short = rub(layer, cells, 3.0, slide_per_step=0.0002, steps=10)
    layer, cells = flat_patch_layer()
    long = rub(layer, cells, 3.0, slide_per_step=0.0004, steps=10)
    assert long == pytest.approx(2 * short, rel=0.15)
    # A cell rubbed over its erase length (10 mm) is gone, one rubbed over half of it is not.
    layer, cells = flat_patch_layer()
    rub(layer, cells, 3.0, slide_per_step=0.001, steps=15)  # 14 mm of sliding
    centre = int(np.argmin(np.linalg.norm(cells[:, :2], axis=1)))
    assert layer.ink[centre] == 0.0
    assert 0.0 < layer.erased_fraction < 1.0 and 0.0 < layer.ink_removed < 1.0
    layer, cells = flat_patch_layer()
    rub(layer, cells, 3.0, slide_per_step=0.001, steps=6)  # 5 mm
    assert layer.ink[centre] == pytest.approx(0.5) and layer.erased_fraction == 0.0


def test_ink_patch_is_the_sponge_footprint():
    layer, cells = flat_patch_layer()
    q = cells.copy()
    q[:, 2] = HEAD_HALF[2] + 0.003  # 3 mm in front of the compressed face
    layer.step(q, HEAD_HALF, 3.0, 0.002)
    assert not layer.patch.any()  # compressed by 2 mm: does not reach
    layer.step(q, HEAD_HALF, 3.0, 0.004)
    inside = (np.abs(cells[:, 0]) < HEAD_HALF[0]) & (np.abs(cells[:, 1]) < HEAD_HALF[1])
    assert np.array_equal(layer.patch, inside)  # compressed by 4 mm: the face's footprint


def test_scribble_marks_at_least_a_quarter():
    for seed in range(5):
        m = scribble(32, 16, np.random.default_rng(seed))
        assert m.shape == (512,) and 0.25 <= m.mean() < 1.0


# -- configuration ---------------------------------------------------------------------------------
def test_unknown_object_lists_the_valid_ones():
    with pytest.raises(UnknownNameError) as err:
        make("vase_purple")
    for name in OBJECTS:
        assert name in str(err.value)
    with pytest.raises(ValueError, match="height_offset"):
        make(height_offset=0.5)


def test_object_sets_and_height_offset():
    assert set(EVAL_OBJECTS) <= set(TRAIN_OBJECTS) == set(OBJECTS)
    assert WipeTask.eval_objects == EVAL_OBJECTS
    env = make(height_offset=0.06)
    obs, _ = env.reset(seed=3)
    assert obs["privileged"][2] == pytest.approx(RISER_M + 0.06, abs=1e-6)
    assert env.observation_space.contains(obs)


def test_cameras_see_the_ink_fade():
    """The ink texture follows the cells, and the env re-uploads it: a wiped band renders
    differently, and restoring the ink restores the frame."""
    env = gym.make("VT-Wipe-v0", object="plate", obs_mode="state", render_mode="rgb_array")
    env.reset(seed=1)
    task, scene = env.unwrapped.task, env.unwrapped.scene
    dark = task._ink_texels.max(axis=-1) < 64
    assert dark.sum() == np.count_nonzero(task.ink.marked)
    inked = env.render()
    saved = task.ink.ink.copy()
    task.ink.ink[:] = 0.0
    task._update_ink_texture(scene)
    wiped = env.render()
    assert not (task._ink_texels.max(axis=-1) < 64).any()
    assert np.count_nonzero(np.abs(wiped.astype(int) - inked).max(axis=-1) > 40) >= 5
    task.ink.ink[:] = saved
    task._update_ink_texture(scene)
    assert np.array_equal(env.render(), inked)
    env.close()


# -- failure rules ---------------------------------------------------------------------------------
def _push(env, speed_m, steps):
    _, info = env.reset(seed=0)
    approach = env.unwrapped.embodiment.tcp_pose(env.unwrapped.data)[1][:, 2]
    for _ in range(steps):
        a = np.zeros(7, np.float32)
        a[6] = -1.0
        a[:3] = approach * speed_m / 0.01
        _, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            break
    return info


def test_pressing_too_hard_fails():
    info = _push(make("vase_white"), 0.0005, 300)
    assert info["fail"] == "excess_force"
    assert info["peak_surface_force"] > OBJECTS["vase_white"].force_band[1]
    assert info["progress"] == 0.0


def test_too_little_force_makes_no_progress():
    env = make("whiteboard")
    expert = env.unwrapped.task.expert()
    expert.target_force = 0.5 * OBJECTS["whiteboard"].force_band[0]
    obs, info = env.reset(seed=1)
    expert.reset(episode_spec(env), 1)
    touched = 0
    for _ in range(300):
        obs, _, terminated, _, info = env.step(expert.act(obs))
        touched += int(info["surface_contact"] > 0)
        assert not terminated
    assert touched > 100 and info["progress"] == 0.0 and info["ink_removed"] == 0.0


def test_opening_the_gripper_drops_the_tool():
    env = make("whiteboard")
    env.reset(seed=0)
    a = np.zeros(7, np.float32)
    a[6] = 1.0
    for _ in range(60):
        _, _, terminated, _, info = env.step(a)
        if terminated:
            break
    assert info["fail"] == DROPPED


def test_tool_moved_in_the_grasp_is_a_slip():
    env = make("whiteboard")
    env.reset(seed=0)
    u = env.unwrapped
    a = np.zeros(7, np.float32)
    a[6] = -1.0
    env.step(a)
    tcp_mat = u.embodiment.tcp_pose(u.data)[1]
    qadr = u.task.tool_qadr
    u.data.qpos[qadr : qadr + 3] += tcp_mat[:, 2] * 0.009  # 9 mm out along the fingers
    _, _, terminated, _, info = env.step(a)
    assert terminated and info["fail"] == SLIPPED


# -- the expert --------------------------------------------------------------------------------------
def _expert_episode(obj, seed, perturb=None, **kw):
    env = make(obj, **kw)
    expert = env.unwrapped.task.expert()
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    while True:
        if perturb and not info["perturbations"] and info["surface_contact_steps"] >= 120:
            env.unwrapped.perturb(VerticalDisplacement(direction=perturb))
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            return info


@pytest.mark.parametrize("obj", ["vase_red", "plate", "whiteboard"])
def test_expert_succeeds_per_object_class(obj):
    info = _expert_episode(obj, 7)
    assert info["success"], info["fail"]
    assert info["max_deformation"] < 1.0


def test_expert_recovers_from_vertical_displacement():
    info = _expert_episode("whiteboard", 11, perturb="down")
    assert info["perturbations"] and info["perturbations"][0]["kind"] == "vertical_displacement"
    assert info["success"], info["fail"]
