"""Checks every registered env gets for free: the registry is the test list."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vtbench

ENV_IDS = vtbench.env_ids()

# The SB3 checker treats every 3-D Box as an image; the tactile fields are (H, W, 3) float32
# marker displacements in mm by design (the paper's 3-D displacement field), not images. Its
# image warnings about those keys (dtype, bounds, and the 36x36 minimum that follows them without
# naming the key) are accepted; every other warning fails the test.
ACCEPTED_SB3 = ("tactile_left", "tactile_right")


def unexpected_sb3_warnings(messages: list[str]) -> list[str]:
    unexpected, after_tactile = [], False
    for msg in messages:
        if any(k in msg for k in ACCEPTED_SB3):
            after_tactile = True
        elif after_tactile and msg.startswith("The minimal resolution for an image"):
            after_tactile = False
        else:
            unexpected.append(msg)
    return unexpected


def rollout_digest(env_id: str, seed: int, steps: int, obs_mode: str = "all") -> str:
    env = gym.make(env_id, obs_mode=obs_mode, image_size=32)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    obs, info = env.reset(seed=seed)
    h.update(_digest(obs, info))
    for _ in range(steps):
        a = rng.uniform(-1, 1, 7).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        h.update(_digest(obs, info))
        h.update(np.float64(reward).tobytes())
        h.update(bytes([terminated, truncated]))
        if terminated or truncated:
            obs, info = env.reset()
    env.close()
    return h.hexdigest()


def _digest(obs, info) -> bytes:
    parts = [np.ascontiguousarray(obs[k]).tobytes() for k in sorted(obs)]
    parts.append(json.dumps(info, sort_keys=True, default=str).encode())
    return b"".join(parts)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id, obs_mode="all", image_size=48, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped, skip_render_check=False)
    env.close()
    env.close()  # idempotent


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_env_checker(env_id):
    env = gym.make(env_id, obs_mode="rgb_tactile", image_size=48)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped, warn=True)
    unexpected = unexpected_sb3_warnings([str(w.message) for w in caught])
    assert not unexpected, unexpected
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_rollout_in_process(env_id):
    assert rollout_digest(env_id, 3, 25) == rollout_digest(env_id, 3, 25)
    assert rollout_digest(env_id, 3, 25) != rollout_digest(env_id, 4, 25)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_rollout_across_processes(env_id):
    tests_dir = str(Path(__file__).parent)
    code = (
        f"import vtbench, sys; sys.path.insert(0, {tests_dir!r});"
        "from test_envs import rollout_digest;"
        f"print(rollout_digest({env_id!r}, 5, 20))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == rollout_digest(env_id, 5, 20)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_observation_modes_select_keys(env_id):
    expected = {
        "state": {"proprio", "timestamps"},
        "tactile": {"proprio", "timestamps", "tactile_left", "tactile_right"},
        "rgb_tactile": {"proprio", "timestamps", "tactile_left", "tactile_right", "rgb_wrist"},
    }
    for mode, keys in expected.items():
        env = gym.make(env_id, obs_mode=mode, image_size=32)
        obs, _ = env.reset(seed=0)
        assert set(obs) == keys, mode
        assert env.observation_space.contains(obs)
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_multirate_streams(env_id):
    """Camera at 15 Hz (every 4th control step), proprio at 60 Hz, tactile at the sensor's rate."""
    env = gym.make(env_id, obs_mode="rgb_tactile", image_size=32, sensor="gelsight_mini")
    obs, _ = env.reset(seed=0)
    stamps = []
    for _ in range(12):
        obs, *_ = env.step(env.unwrapped.hold_action())
        stamps.append(obs["timestamps"].astype(float))
    stamps = np.array(stamps)
    dt = 1 / 60
    np.testing.assert_allclose(stamps[:, 0], dt * np.arange(1, 13), atol=1e-6)
    rgb_steps = np.unique(np.round(stamps[:, 2] / dt).astype(int))
    assert np.all(rgb_steps % 4 == 0)
    # gelsight_mini publishes 25 fields a second, at the first control step of each 1/25 s slot:
    # over these 0.2 s five new fields, two or three control steps apart.
    tactile_steps = np.unique(np.round(stamps[:, 1] / dt).astype(int))
    assert tactile_steps.tolist() == [0, 3, 5, 8, 10, 12]  # 0: the reset field, held
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_info_contract(env_id):
    env = gym.make(env_id, obs_mode="state")
    env.reset(seed=1)
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    for key in (
        "is_success",
        "success",
        "fail",
        "progress",
        "contact",
        "max_deformation",
        "perturbations",
        "reward_terms",
    ):
        assert key in info
    assert 0.0 <= info["progress"] <= 1.0
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    env.close()


def test_make_with_module_prefix_imports_vtbench():
    code = "import gymnasium as gym; env = gym.make('vtbench:VT-Probe-v0'); print(env.spec.id)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "VT-Probe-v0" in out.stdout


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(mode):
    # Async workers start through forkserver: forking a parent whose renderer threads are live
    # can deadlock, and an EGL context cannot be pickled (renderers are created in the workers).
    vector_kwargs = {"context": "forkserver"} if mode == "async" else {}
    envs = gym.make_vec(
        ENV_IDS[0],
        num_envs=2,
        vectorization_mode=mode,
        vector_kwargs=vector_kwargs,
        obs_mode="rgb_tactile",
        image_size=32,
    )
    obs, _ = envs.reset(seed=0)
    assert obs["rgb_wrist"].shape == (2, 32, 32, 3)
    obs, reward, *_ = envs.step(np.zeros((2, 7), np.float32))
    assert reward.shape == (2,)
    envs.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reset_leaves_nothing_of_the_previous_episode(env_id):
    """An episode run after another in the same env equals one in a fresh env (workers reuse envs)."""
    used = gym.make(env_id, obs_mode="tactile")
    used.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(30):
        *_, terminated, truncated, _ = used.step(rng.uniform(-1, 1, 7).astype(np.float32))
        if terminated or truncated:
            break
    fresh = gym.make(env_id, obs_mode="tactile")
    for env in (used, fresh):
        env.reset(seed=5)
    for _ in range(15):
        a = rng.uniform(-1, 1, 7).astype(np.float32)
        out_used, out_fresh = used.step(a), fresh.step(a)
        assert _digest(out_used[0], out_used[4]) == _digest(out_fresh[0], out_fresh[4])
        if out_fresh[2] or out_fresh[3]:
            break
    used.close()
    fresh.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_random_actions_make_no_progress(env_id):
    """``progress`` measures the task's objective: uniform random actions, which never solve a
    task, must not score it (a plug dropped beside its port, an object turning as it falls)."""
    env = gym.make(env_id, obs_mode="state")
    for seed in (0, 1):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
            done = terminated or truncated
        assert info["progress"] < 0.1, (seed, info["progress"], info["fail"])
    env.close()


def _state(value, depth: int = 0):
    """A comparable copy of a task's state: arrays copied, objects walked through ``__dict__``."""
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, dict):
        return {k: _state(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_state(v, depth + 1) for v in value]
    if type(value).__module__.startswith("mujoco") or depth > 6:
        return type(value).__name__
    if hasattr(value, "__dict__"):
        return {"__type__": type(value).__name__, **_state(vars(value), depth + 1)}
    return value


def _sim_state(env) -> list[bytes]:
    m, d = env.model, env.data
    arrays = (
        d.qpos,
        d.qvel,
        d.ctrl,
        d.mocap_pos,
        m.geom_size,
        m.geom_quat,
        m.geom_rgba,
        m.body_pos,
    )
    return [a.tobytes() for a in arrays]


def _pure(base, name: str, calls: list[str]):
    """Wraps ``base.task.<name>``: each call runs twice, and both answers and the task's and the
    simulation's state before, between and after must agree."""
    original = getattr(base.task, name)

    def twice(*args):
        state = (_state(vars(base.task)), _sim_state(base))
        first = original(*args)
        between = (_state(vars(base.task)), _sim_state(base))
        again = original(*args)
        assert again == first, (
            f"{name}() gave another answer when called again (call {len(calls) + 1})"
        )
        assert state == between == (_state(vars(base.task)), _sim_state(base)), (
            f"{name}() changed the task's or the simulation's state (call {len(calls) + 1})"
        )
        calls.append(name)
        return first

    setattr(base.task, name, twice)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_evaluate_and_reward_are_pure_reads(env_id):
    """Under its expert, at reset and at every step, each task's evaluate(), reward() and stages() called
    twice give the same answer and change neither the task nor the simulation: the per-step
    bookkeeping lives in after_step and after_sensing."""
    from vtbench.agents.builtin import ExpertAgent
    from vtbench.agents.protocol import episode_spec

    expert = ExpertAgent()
    env = gym.make(env_id, **expert.env_kwargs)
    expert.attach_env(env)
    calls: list[str] = []
    for name in ("evaluate", "reward", "stages"):
        _pure(env.unwrapped, name, calls)
    obs, _ = env.reset(seed=3)
    expert.reset(episode_spec(env), 3)
    for _ in range(60):
        obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert all(calls.count(name) > 1 for name in ("evaluate", "reward", "stages"))
    env.close()
