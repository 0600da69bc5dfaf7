"""Perturbations move what they say, when they say, and show up in info."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import vtbench  # noqa: F401
from vtbench.agents.protocol import episode_spec
from vtbench.perturb import (
    CameraShift,
    FrictionScale,
    MassScale,
    PerturbContext,
    Push,
    TactileNoise,
    VerticalDisplacement,
)


def _three_kinds_model():
    spec = mujoco.MjSpec()
    spec.worldbody.add_body(name="mocap", mocap=True, pos=[0, 0, 1])
    free = spec.worldbody.add_body(name="free", pos=[1, 0, 1])
    free.add_freejoint()
    free.add_geom(size=[0.1, 0, 0], mass=1)
    static = spec.worldbody.add_body(name="static", pos=[2, 0, 1])
    static.add_geom(size=[0.1, 0, 0])
    hinge = spec.worldbody.add_body(name="hinged", pos=[3, 0, 1])
    hinge.add_joint(type=mujoco.mjtJoint.mjJNT_HINGE)
    hinge.add_geom(size=[0.1, 0, 0], mass=1)
    model = spec.compile()
    return model, mujoco.MjData(model)


@pytest.mark.parametrize("body", ["mocap", "free", "static"])
def test_translate_body_moves_each_body_kind(body):
    model, data = _three_kinds_model()
    mujoco.mj_forward(model, data)
    ctx = PerturbContext(model, data, body, None)
    before = data.xpos[model.body(body).id].copy()
    ctx.translate_body(model.body(body).id, np.array([0, 0, 0.02]))
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.xpos[model.body(body).id] - before, [0, 0, 0.02], atol=1e-12)


def test_translate_body_refuses_jointed_bodies():
    model, data = _three_kinds_model()
    ctx = PerturbContext(model, data, None, None)
    with pytest.raises(ValueError, match="hinged"):
        ctx.translate_body(model.body("hinged").id, np.zeros(3))


def _grasped_probe(seed=0):
    env = gym.make("VT-Probe-v0", obs_mode="tactile", privileged=True)
    obs, _ = env.reset(seed=seed)
    expert = env.unwrapped.task.expert()
    expert.reset(episode_spec(env), seed)
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if expert.phase == "lift" and info["contact"]:
            return env, expert, obs
        assert not (terminated or truncated)
    raise AssertionError("the probe expert did not grasp")


def test_vertical_displacement_moves_object_by_requested_amount():
    env = gym.make("VT-Probe-v0", obs_mode="state")
    env.reset(seed=0)
    u = env.unwrapped
    z0 = u.data.xpos[u.task.body][2]
    env.unwrapped.perturb(VerticalDisplacement(distance_m=0.03, direction="up", duration_s=0.0))
    _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    dz = u.data.xpos[u.task.body][2] - z0
    # moved up 3 cm in one control step, less the fall under gravity during that step
    assert dz == pytest.approx(0.03, abs=0.003)
    assert info["perturbations"][0]["kind"] == "vertical_displacement"
    assert info["perturbations"][0]["direction"] == "up"


def test_vertical_displacement_breaks_contact_of_a_grasp():
    env, expert, _ = _grasped_probe()
    env.unwrapped.perturb(VerticalDisplacement(distance_m=0.06, direction="up", duration_s=0.05))
    contacts = []
    for _ in range(10):
        action = np.zeros(7, np.float32)
        action[6] = 2 * expert.width - 1
        _, _, terminated, truncated, info = env.step(action)
        contacts.append(info["contact"])
        if terminated or truncated:
            break
    # The grasped indenter is torn out of the pads (an episode may then end in sensor damage
    # when it comes back down between them).
    assert not contacts[0], info


def test_scheduled_perturbation_triggers_after_contact_and_is_reproducible():
    def run(seed):
        env = gym.make("VT-Probe-v0", obs_mode="tactile", privileged=True)
        p = VerticalDisplacement(distance_m=0.01, direction="random", after_contact_steps=5)
        obs, _ = env.reset(seed=seed, options={"perturbations": [p]})
        expert = env.unwrapped.task.expert()
        expert.reset(episode_spec(env), seed)
        for _ in range(150):
            obs, _, term, trunc, info = env.step(expert.act(obs))
            if term or trunc:
                break
        return info["perturbations"]

    first, again = run(7), run(7)
    assert first and first == again
    assert first[0]["step"] > 0 and first[0]["direction"] in ("up", "down")


def test_model_changes_are_undone_at_reset():
    env = gym.make("VT-Probe-v0", obs_mode="state")
    env.reset(seed=0)
    u = env.unwrapped
    friction = u.model.geom_friction.copy()
    mass = u.model.body_mass.copy()
    cam = u.model.cam_pos.copy()
    for p in (FrictionScale(factor=0.2), MassScale(factor=3.0), CameraShift(offset=(0.05, 0, 0))):
        u.perturb(p)
    assert not np.allclose(u.model.geom_friction, friction)
    env.reset(seed=0)
    np.testing.assert_array_equal(u.model.geom_friction, friction)
    np.testing.assert_array_equal(u.model.body_mass, mass)
    np.testing.assert_array_equal(u.model.cam_pos, cam)


def test_push_applies_force_for_its_duration_only():
    env = gym.make("VT-Probe-v0", obs_mode="state")
    env.reset(seed=0)
    u = env.unwrapped
    u.perturb(Push(force=(3.0, 0.0, 0.0), duration_s=2 / 60))
    assert u.data.xfrc_applied[u.task.body, 0] == 3.0
    for _ in range(3):
        env.step(np.zeros(7))
    assert u.data.xfrc_applied[u.task.body, 0] == 0.0


def test_tactile_noise_perturbs_published_field():
    env = gym.make("VT-Probe-v0", obs_mode="tactile")
    env.reset(seed=0)
    env.unwrapped.perturb(TactileNoise(noise_mm=0.5, dropout=0.0, duration_s=0.5))
    obs, *_ = env.step(np.zeros(7))
    assert np.abs(obs["tactile_left"]).max() > 0.5
