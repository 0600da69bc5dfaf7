"""VT-Peel-v0: skin model, geometry, failure rules, expert, tactile coupling and user errors."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from vtbench.tasks.peel.skin import SkinStrip
from vtbench.tasks.peel.task import (
    BOARD_TOP_M,
    CAPSULES,
    GOUGE_TRAVEL_M,
    MIN_TRAVEL_M,
    PeelConfig,
    PeelTask,
)
from vtbench.tasks.peel.vegetables import (
    EVAL_OBJECTS,
    TRAIN_OBJECTS,
    VEGETABLES,
    capsule_chain,
    object_table,
)

import vtbench  # noqa: F401
from vtbench.agents.protocol import episode_spec
from vtbench.agents.scripted import shear_mean
from vtbench.core.errors import UnknownNameError
from vtbench.core.task import UNSEEN_HEIGHTS
from vtbench.perturb import VerticalDisplacement

SQUEEZE = 2 * 0.06 - 1  # the held grip command (normalised width 0.06)


def make(**kwargs):
    return gym.make("VT-Peel-v0", obs_mode="tactile", privileged=True, **kwargs)


def run_expert(env, seed, perturb=None, trigger=40):
    """One expert episode; with ``perturb`` the vegetable jumps after ``trigger`` blade steps."""
    expert = env.unwrapped.task.expert()
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    blade = 0
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        blade += bool(info["blade_contact"])
        if perturb and not info["perturbations"] and blade >= trigger:
            env.unwrapped.perturb(VerticalDisplacement(distance_m=0.02, direction=perturb))
        if terminated or truncated:
            return info


def touch_down(env, seed):
    """Runs the expert until the blade first rests on the skin; returns the last observation."""
    expert = env.unwrapped.task.expert()
    obs, _ = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    while expert.phase != "stroke":
        obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        assert not (terminated or truncated)
    return obs


def scripted_stroke(env, target_n, steps=120, seed=7):
    """Strokes along the strip at 0.5 mm/step, holding the true blade force at ``target_n``.

    An integral force loop on ``info["blade_force"]`` (the env integrates the action deltas), with
    the ridge slope fed forward; independent of the expert's tactile estimate.
    """
    obs = touch_down(env, seed)
    ridge = obs["privileged"][7:34].reshape(9, 3).astype(float)
    along = (ridge[-1] - ridge[0]) / np.linalg.norm(ridge[-1] - ridge[0])
    force, info = 0.0, {}
    for _ in range(steps):
        delta = 0.0005 * along
        delta[2] -= 3e-4 * (target_n - force)
        a = np.zeros(7, np.float32)
        a[:3] = np.clip(delta / 0.01, -1, 1)
        a[6] = SQUEEZE
        _, _, terminated, truncated, info = env.step(a)
        force = info["blade_force"]
        if terminated or truncated:
            break
    return info


# -- registration, configuration, names --------------------------------------------------------
def test_registered_with_the_papers_objects():
    assert PeelTask.env_id() == "VT-Peel-v0"
    assert TRAIN_OBJECTS == ("cucumber", "chinese_yam", "radish", "carrot", "white_daikon")
    assert EVAL_OBJECTS == ("cucumber", "chinese_yam", "radish")
    assert PeelConfig().object == "cucumber" and PeelConfig().height_offset is None
    env = make()
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["privileged"].shape == (PeelTask.privileged_layout.size,)
    assert info["progress"] == 0.0 and not info["success"] and info["fail"] == ""
    env.close()


def test_unknown_names_and_ranges_are_actionable():
    with pytest.raises(UnknownNameError, match=r"valid objects: carrot, chinese_yam, cucumber"):
        PeelConfig(object="potato")
    with pytest.raises(ValueError, match=r"unknown object 'potato'.*white_daikon"):
        make(object="potato")
    with pytest.raises(ValueError, match=r"height_offset=0.5 is out of range.*\[0, 0.1\]"):
        PeelConfig(height_offset=0.5)
    with pytest.raises(ValueError, match="success_fraction"):
        PeelConfig(success_fraction=0.0)


def test_env_page_object_table_matches_the_data():
    page = "\n".join(line.strip() for line in PeelTask.__doc__.splitlines())
    for row in object_table().splitlines():
        assert row in page, row


# -- geometry -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", TRAIN_OBJECTS)
def test_capsule_chain_has_a_continuous_ridge(name):
    """The capsules' union reaches the ridge curve everywhere along the strip, with no step."""
    veg = VEGETABLES[name]
    caps = capsule_chain(veg, CAPSULES)
    s0, s1 = veg.strip_range()
    ridge = veg.ridge(np.linspace(s0, s1, 300))
    dz = np.linspace(-0.001, 0.001, 201)
    pts = ridge[:, None, :] + dz[None, :, None] * np.array([0.0, 0.0, 1.0])  # (300, 201, 3)
    inside = np.zeros(pts.shape[:2], dtype=bool)
    for a, b, r in caps:
        d = b - a
        t = np.clip(((pts - a) @ d) / (d @ d), 0.0, 1.0)
        dist = np.linalg.norm(pts - (a + t[..., None] * d), axis=-1)
        inside |= dist <= r
    # Height of the union's surface above each ridge point: the highest sample inside.
    top = np.array([dz[np.flatnonzero(row)[-1]] if row.any() else -1.0 for row in inside])
    assert np.all(np.abs(top) <= 1.5e-4), (name, top.min(), top.max())


# -- skin model, driven directly --------------------------------------------------------------------
def test_skin_peels_only_inside_the_band_and_while_moving():
    veg = VEGETABLES["cucumber"]
    lo, hi = veg.band_n
    skin = SkinStrip(veg, 48, 5)
    s0, s1 = skin.s0, skin.s1
    a, b = s0 + 0.009, s0 + 0.011  # across the boundary of rows 3 and 4 (2.5 mm each)
    assert not skin.stroke(a, b, 0.0, 0.5 * lo, lo, hi, MIN_TRAVEL_M, GOUGE_TRAVEL_M)
    assert skin.fraction == 0.0  # below the band: skids
    assert not skin.stroke(a, a + 0.5 * MIN_TRAVEL_M, 0.0, 0.5 * (lo + hi), lo, hi, 1e-4, 0.005)
    assert skin.fraction == 0.0  # in band but not moving along the strip
    assert not skin.stroke(a, b, 0.0, 0.5 * (lo + hi), lo, hi, MIN_TRAVEL_M, GOUGE_TRAVEL_M)
    row = skin.peeled.any(axis=1)
    assert row.sum() == 2 and skin.fraction == pytest.approx(2 / 48)  # the two rows swept
    assert skin.peeled[row].all()  # a centred cut clears the strip's width
    # An off-centre stroke takes only the cells within half a cut width of the contact.
    skin.stroke(s0 + 0.05, s0 + 0.052, 0.006, 0.5 * (lo + hi), lo, hi, 1e-4, 0.005)
    off = skin.peeled[np.flatnonzero(skin.row_hi > s0 + 0.05)[0]]
    assert 0 < off.sum() < 5 and off[-1] and not off[0]
    assert skin.frontier == pytest.approx(float(np.flatnonzero(~row)[0]) / 48)
    assert s1 > s0


def test_skin_gouges_when_the_blade_covers_5_mm_above_the_band():
    veg = VEGETABLES["carrot"]
    lo, hi = veg.band_n
    skin = SkinStrip(veg, 48, 5)
    s = skin.s0 + 0.02
    # A spike on the spot (blade jitters 1 mm back and forth) is a dent, not a gouge.
    for k in range(20):
        x = s + 0.001 * (k % 2)
        assert not skin.stroke(x, s + 0.001 * ((k + 1) % 2), 0.0, 2 * hi, lo, hi, 1e-4, 0.005)
    assert skin.gouge_travel == pytest.approx(0.001)
    skin.stroke(s, s + 0.001, 0.0, 0.5 * (lo + hi), lo, hi, 1e-4, 0.005)  # back in the band
    assert skin.gouge_travel == 0.0
    peeled_before = skin.peeled.sum()
    hits = [
        skin.stroke(s + i * 1e-3, s + (i + 1) * 1e-3, 0.0, hi + 0.5, lo, hi, 1e-4, 0.005)
        for i in range(7)
    ]
    assert hits[:4] == [False] * 4 and hits[5] and hits[6]  # a gouge once 5 mm are covered
    assert skin.peeled.sum() == peeled_before  # biting into the flesh removes no skin cells


# -- failure rules in the env -------------------------------------------------------------------------
def test_tool_is_held_by_friction_not_welded():
    env = make()
    env.reset(seed=1)
    m, task = env.unwrapped.model, env.unwrapped.task
    tool = task.tool_body
    assert (
        m.body_jntnum[tool] == 1 and m.jnt_type[m.body_jntadr[tool]] == mujoco.mjtJoint.mjJNT_FREE
    )
    welded = {int(m.eq_obj1id[i]) for i in range(m.neq)} | {
        int(m.eq_obj2id[i]) for i in range(m.neq)
    }
    assert tool not in welded and task.head_body not in welded
    pads = env.unwrapped.sensor.pads
    assert all(p.in_contact and p.contact_body == tool for p in pads)
    env.close()


def test_opening_the_gripper_drops_the_tool():
    env = make()
    env.reset(seed=2)
    for _ in range(60):
        _, _, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1], np.float32))
        if terminated:
            break
    assert info["fail"] == "dropped" and not info["success"]
    env.close()


def test_force_band_decides_between_skid_peel_and_gouge():
    env = make(object="cucumber", height_offset=0.0)
    lo, hi = VEGETABLES["cucumber"].band_n
    soft = scripted_stroke(env, 0.4 * lo)
    assert soft["fail"] == "" and soft["progress"] == 0.0  # too soft: no progress
    good = scripted_stroke(env, 0.5 * (lo + hi))
    assert good["fail"] == "" and good["progress"] > 0.3
    hard = scripted_stroke(env, hi + 1.5)
    assert hard["fail"] == "gouged" and not hard["success"]  # too hard: gouge
    env.close()


def test_twisting_the_hand_damages_the_sensor():
    """Turning the hand about the finger axis rolls the handle; its edge overloads the gel."""
    env = make()
    env.reset(seed=5)
    for _ in range(150):
        _, _, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 1, SQUEEZE], np.float32))
        if terminated:
            break
    assert info["fail"] == "sensor_damage" and info["max_deformation"] > 1.0
    env.close()


# -- the expert ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", TRAIN_OBJECTS)
def test_expert_peels_every_object(name):
    env = make(object=name)
    info = run_expert(env, seed=11)
    assert info["success"] and info["fail"] == "" and info["progress"] >= 0.8
    assert info["max_blade_force"] < VEGETABLES[name].band_n[1] + 1.0
    env.close()


def test_expert_at_an_unseen_height_and_on_tacumi():
    env = make(object="radish", height_offset=UNSEEN_HEIGHTS[-1])
    assert run_expert(env, seed=12)["success"]
    veg_z = env.unwrapped.data.mocap_pos[env.unwrapped.task.mocap][2]
    assert veg_z == pytest.approx(BOARD_TOP_M + UNSEEN_HEIGHTS[-1])
    env.close()
    env = make(object="chinese_yam", embodiment="tacumi")
    assert run_expert(env, seed=13)["success"]
    env.close()


@pytest.mark.parametrize("direction", ["up", "down"])
def test_expert_recovers_from_a_vertical_displacement(direction):
    env = make(object="cucumber")
    info = run_expert(env, seed=14, perturb=direction)
    assert info["perturbations"] and info["perturbations"][0]["direction"] == direction
    assert info["success"], info["fail"]
    env.close()


def test_tactile_signal_couples_shear_and_normal_force_along_the_stroke():
    """Pad shear along the fingers follows the blade load; the drag shifts grip pressure."""
    env = make(object="cucumber", height_offset=0.0)
    u = env.unwrapped
    expert = u.task.expert()
    obs, _ = env.reset(seed=3)
    expert.reset(episode_spec(env), 3)
    shear, load, split = [], [], []
    rest_split = None
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        left, right = info["normal_force"]
        if expert.phase == "approach" and rest_split is None:
            rest_split = abs(left - right)
        if expert.phase == "stroke" and info["blade_contact"]:
            shear.append(shear_mean(obs["tactile_left"])[0] + shear_mean(obs["tactile_right"])[0])
            load.append(info["blade_force"])
            split.append(left - right)
        if terminated or truncated:
            break
    assert info["success"] and len(load) > 100
    # The blade load relieves the shear of the peeler's weight (the gel trails by about a step).
    assert np.corrcoef(shear[1:], load[:-1])[0, 1] < -0.9
    assert abs(np.mean(split)) > 0.3 and rest_split < 0.1  # drag loads one pad, relieves the other
    assert 0.7 <= info["contact_area"] <= 0.95  # the handle covers most of the pad
    env.close()


def test_same_seed_same_episode():
    outs = []
    for _ in range(2):
        env = make(object="chinese_yam")
        expert = env.unwrapped.task.expert()
        obs, _ = env.reset(seed=21)
        expert.reset(episode_spec(env), 21)
        trace = []
        for _ in range(140):
            obs, reward, _, _, info = env.step(expert.act(obs))
            trace.append((reward, info["blade_force"], info["progress"]))
        outs.append(np.array(trace))
        env.close()
    np.testing.assert_array_equal(outs[0], outs[1])
