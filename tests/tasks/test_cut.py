"""VT-Cut-v0: material model, failure rules, expert, and user-facing errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from vtbench.tasks.cut.expert import CutExpert
from vtbench.tasks.cut.material import KNIVES, VEGETABLES, CutMaterial, layer_resistance
from vtbench.tasks.cut.task import EVAL_OBJECTS, TRAIN_OBJECTS, CutConfig, CutTask

import vtbench  # noqa: F401
from vtbench.agents.protocol import episode_spec
from vtbench.core.errors import UnknownNameError
from vtbench.perturb import VerticalDisplacement

DT = 1.0 / 60.0


def make(**kwargs):
    return gym.make("VT-Cut-v0", obs_mode="tactile", privileged=True, **kwargs)


def run_expert(env, seed, expert=None, perturb=None, max_steps=900):
    expert = expert or env.unwrapped.task.expert()
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    peak = 0.0
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        peak = max(peak, info["object_force"])
        if perturb and not info["perturbations"] and info["cut_fraction"] >= 0.3:
            env.unwrapped.perturb(VerticalDisplacement(direction=perturb))
        if terminated or truncated:
            break
    return info, peak


def expert_until_contact(env, seed):
    """Runs the expert until it first touches the vegetable; returns obs, info and its grip."""
    expert = env.unwrapped.task.expert()
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    for _ in range(300):
        a = expert.act(obs)
        if expert.phase == "touch":
            return obs, info, float(a[6])
        obs, _, _, _, info = env.step(a)
    raise AssertionError("expert never reached the vegetable")


def scripted(env, width, steps, dz=0.0):
    """Holds the hand still (or moves it down by ``dz`` m per step) with a fixed grip command."""
    info = {}
    for _ in range(steps):
        a = np.zeros(7, np.float32)
        a[2] = dz / 0.01
        a[6] = width
        _, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            break
    return info


# -- configuration and names ------------------------------------------------------------------------
def test_registered_with_documented_objects():
    assert CutTask.env_id() == "VT-Cut-v0"
    assert TRAIN_OBJECTS == ("cucumber", "chinese_yam", "carrot", "pepper", "banana")
    assert EVAL_OBJECTS == ("cucumber", "chinese_yam", "pepper", "banana")
    assert CutConfig().object == "cucumber" and CutConfig().tool == "knife"
    env = make()
    obs, info = env.reset(seed=0)
    assert obs["privileged"].shape == (CutTask.privileged_layout.size,)
    assert env.observation_space.contains(obs)
    assert info["cut_fraction"] == 0.0 and not info["success"]
    env.close()


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(UnknownNameError, match=r"valid objects: banana, carrot, chinese_yam"):
        CutConfig(object="potato")
    with pytest.raises(UnknownNameError, match="small_knife"):
        make(tool="cleaver")
    with pytest.raises(ValueError, match="success_fraction"):
        CutConfig(success_fraction=1.5)
    with pytest.raises(TypeError, match="task kwargs"):
        make(height_offset=0.04)  # cut has no height setting: its G protocol is the unseen knife


# -- the material model -----------------------------------------------------------------------------
def test_resistance_reflects_structure_and_toughness():
    knife = KNIVES["knife"]
    peak = {k: layer_resistance(v, knife, 0.0005).max() for k, v in VEGETABLES.items()}
    assert peak["carrot"] > peak["chinese_yam"] > peak["cucumber"] > peak["pepper"] > peak["banana"]
    pepper = layer_resistance(VEGETABLES["pepper"], knife, 0.0005)
    mid = len(pepper) // 2
    assert pepper[mid] < 0.35 * pepper.max()  # the hollow middle: only the side walls resist
    small = layer_resistance(VEGETABLES["cucumber"], KNIVES["small_knife"], 0.0005)
    assert np.all(small < layer_resistance(VEGETABLES["cucumber"], knife, 0.0005) + 1e-12)
    for veg in VEGETABLES.values():  # the crush force sits above a sawn cut's needs
        assert veg.crush_n > 1.5 * layer_resistance(veg, knife, 0.0005).max() * 0.45


def test_material_progresses_only_inside_its_force_band():
    veg = VEGETABLES["cucumber"]
    m = CutMaterial(veg, KNIVES["knife"])
    m.index = m.n_layers // 2
    r = float(m.resistance[m.index])
    start = m.index
    for _ in range(120):  # too soft, even with fast sawing: no progress, no damage
        m.update(0.4 * r, 0.4 * r, 0.08, DT)
    assert m.index == start and not (m.stuck or m.crushed)
    m.update(0.9 * r, 0.9 * r, 0.08, DT)  # inside the band while sawing: layers give way
    assert m.index > start
    # Pushing straight down needs about twice the force: the same force makes no progress ...
    m2 = CutMaterial(veg, KNIVES["knife"])
    m2.index = m2.n_layers // 2
    for _ in range(30):
        m2.update(0.8 * r, 0.8 * r, 0.0, DT)
    assert m2.index == m2.n_layers // 2
    # ... and pushing hard without progress for 1 s is "stuck".
    for _ in range(35):
        m2.update(0.8 * r, 0.8 * r, 0.0, DT)
    assert m2.stuck and not m2.crushed
    m3 = CutMaterial(veg, KNIVES["knife"])  # far too hard: crushed within 50 ms
    for _ in range(4):
        m3.update(0.0, veg.crush_n + 5.0, 0.0, DT)
    assert m3.crushed


def test_force_drops_when_the_last_layers_go():
    m = CutMaterial(VEGETABLES["cucumber"], KNIVES["knife"])
    m.index = m.n_layers - 3
    # The edge reaches the board while still pressing: it pinches the last layers through.
    m.update(0.2, 0.2, 0.08, DT, edge_height=0.0002)
    assert m.through and m.fraction == 1.0 and m.current_resistance() == 0.0


# -- failure rules in the simulation ----------------------------------------------------------------
def test_resting_knife_makes_no_progress():
    env = make(object="cucumber")
    _, _, width = expert_until_contact(env, seed=5)
    info = scripted(env, width, 150)
    assert info["cut_fraction"] < 0.03 and not info["fail"] and not info["success"]
    env.close()


@pytest.mark.parametrize(
    "obj, allowed", [("banana", {"crushed"}), ("carrot", {"sensor_damage", "crushed", "dropped"})]
)
def test_plunging_without_sawing_fails(obj, allowed):
    env = make(object=obj)
    _, _, width = expert_until_contact(env, seed=5)
    info = scripted(env, width, 40, dz=-0.01)
    assert info["fail"] in allowed and not info["success"]
    env.close()


def test_opening_the_gripper_drops_the_knife():
    env = make(object="cucumber")
    expert_until_contact(env, seed=5)
    info = scripted(env, 1.0, 40)
    assert info["fail"] == "dropped"
    env.close()


class _OffMark(CutExpert):
    """The expert aiming 12 mm beside the mark: its blade lands on uncut vegetable."""

    def act(self, obs):
        obs = dict(obs)
        p = obs["privileged"].copy()
        p[9:12] += 0.012 * p[12:15]
        obs["privileged"] = p
        return super().act(obs)


@pytest.mark.parametrize("obj, reason", [("cucumber", "stuck"), ("banana", "crushed")])
def test_pressing_beside_the_mark_gets_stuck_or_crushes(obj, reason):
    env = make(object=obj)
    info, _ = run_expert(env, seed=3, expert=_OffMark(), max_steps=400)
    assert info["fail"] == reason and info["cut_fraction"] < 0.05
    env.close()


# -- the expert -------------------------------------------------------------------------------------
@pytest.mark.parametrize("obj", [*EVAL_OBJECTS, "carrot"])
def test_expert_cuts_through(obj):
    env = make(object=obj)
    info, peak = run_expert(env, seed=11)
    assert info["success"], info["fail"]
    assert info["cut_fraction"] >= 0.95 and info["max_deformation"] < 1.0
    assert peak > 2.0  # the cut needs real force ...
    assert info["object_force"] + info["board_force"] < 1.0  # ... and ends released
    env.close()


def test_expert_with_the_unseen_knife_and_under_perturbation():
    env = make(object="cucumber", tool="small_knife")
    info, _ = run_expert(env, seed=12)
    assert info["success"], info["fail"]
    env.close()
    env = make(object="cucumber")
    info, _ = run_expert(env, seed=13, perturb="up")
    assert info["success"], info["fail"]
    assert info["perturbations"] and info["perturbations"][0]["direction"] == "up"
    env.close()


def test_same_seed_same_episode():
    env = make(object="pepper")
    traces = []
    for _ in range(2):
        expert = env.unwrapped.task.expert()
        obs, _ = env.reset(seed=21)
        expert.reset(episode_spec(env), 21)
        trace = []
        for _ in range(60):
            obs, reward, *_ = env.step(expert.act(obs))
            trace.append((reward, *obs["privileged"]))
        traces.append(np.array(trace))
    np.testing.assert_array_equal(traces[0], traces[1])
    env.close()
