"""vtbench.dm_env: specs, time-step semantics, equality with the Gymnasium rollout, Physics."""

from __future__ import annotations

import warnings

import dm_env
import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import vtbench
import vtbench.dm_env as vt_dm

ENV_IDS = vtbench.env_ids()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_specs_match_the_gymnasium_spaces_and_the_first_observation(env_id):
    env = vt_dm.load(env_id, seed=0, obs_mode="all", image_size=32)
    try:
        space = env.gym_env.observation_space
        obs_spec = env.observation_spec()
        assert list(obs_spec) == list(space.spaces)
        for key, spec in obs_spec.items():
            box = space[key]
            assert spec.shape == box.shape and spec.dtype == box.dtype, key
            np.testing.assert_array_equal(spec.minimum, box.low)
            np.testing.assert_array_equal(spec.maximum, box.high)
        act = env.action_spec()
        assert act.shape == (7,) and act.dtype == np.float32
        assert (act.minimum == -1).all() and (act.maximum == 1).all()
        ts = env.reset()
        assert ts.first() and ts.reward is None and ts.discount is None
        for key, spec in obs_spec.items():
            spec.validate(ts.observation[key])
        step = env.step(np.zeros(7, np.float32))
        env.reward_spec().validate(np.float64(step.reward))
        env.discount_spec().validate(np.float64(step.discount))
    finally:
        env.close()


def test_a_seeded_rollout_equals_the_gymnasium_one():
    seed, steps = 11, 40
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 7)).astype(np.float32)
    ref = gym.make("VT-Grasp-v0")
    obs, _ = ref.reset(seed=seed)
    expected = [(obs, None)]
    for a in actions:
        obs, reward, *_ = ref.step(a)
        expected.append((obs, reward))
    ref.close()
    env = vt_dm.load("VT-Grasp-v0", seed=seed)
    got = [env.reset()] + [env.step(a) for a in actions]
    env.close()
    for ts, (obs, reward) in zip(got, expected, strict=True):
        assert ts.reward == reward
        for key, value in obs.items():
            np.testing.assert_array_equal(ts.observation[key], value, err_msg=key)


def test_the_time_limit_is_a_last_step_with_discount_one_and_then_a_new_episode():
    env = vt_dm.load("VT-Probe-v0", seed=0, max_episode_steps=3)
    first = env.reset()
    steps = [env.step(np.zeros(7)) for _ in range(4)]
    env.close()
    kinds = [ts.step_type for ts in (first, *steps)]
    F, M, L = dm_env.StepType.FIRST, dm_env.StepType.MID, dm_env.StepType.LAST
    assert kinds == [F, M, M, L, F]  # step() after LAST begins the next episode (dm_env's rule)
    assert steps[2].discount == 1.0  # cut by the limit, not ended by the task


class Ending(gym.Env):
    """Terminates at its second step: a task failure or success, as far as dm_env can tell."""

    observation_space = spaces.Dict({"x": spaces.Box(-1, 1, (2,), np.float32)})
    action_space = spaces.Box(-1, 1, (7,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return {"x": np.zeros(2, np.float32)}, {}

    def step(self, action):
        self.t += 1
        return {"x": np.zeros(2, np.float32)}, 1.0, self.t == 2, False, {"t": self.t}


def test_a_termination_is_a_last_step_with_discount_zero_and_info_is_kept():
    env = vt_dm.VTDmEnv(Ending())
    env.reset()
    mid, last = env.step(np.zeros(7)), env.step(np.zeros(7))
    assert mid.mid() and mid.discount == 1.0
    assert last.last() and last.discount == 0.0 and last.reward == 1.0
    assert env.last_info == {"t": 2}


def test_physics_is_a_live_view_of_the_env_and_drives_the_viewer_runtime():
    env = vt_dm.load("VT-Grasp-v0", seed=0, max_episode_steps=12, image_size=32)
    data = env.gym_env.unwrapped.data
    physics = env.physics
    assert np.shares_memory(physics.data.qpos, data.qpos)
    env.reset()
    for _ in range(3):
        env.step(env.action_spec().generate_value())
    assert physics.data.time == data.time > 0
    name = physics.model.id2name(0, "body")
    np.testing.assert_array_equal(physics.named.data.xpos[name], data.xpos[0])
    frame = physics.render(height=24, width=32)
    assert frame.shape == (24, 32, 3) and frame.dtype == np.uint8
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore"
        )  # glfw warns that there is no display; the runtime needs none
        from dm_control.viewer import runtime
    viewer = runtime.Runtime(env)
    for _ in range(10):  # the viewer's loop: reset, then step until the time limit ends it
        viewer.tick(0.05, False)
    assert viewer.state == runtime.State.STOPPED and data.time >= 12 * (1 / 60) - 1e-9
    env.close()
