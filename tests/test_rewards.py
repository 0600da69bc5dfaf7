"""The staged dense reward: potential-based terms that guide a learner and cannot be farmed."""

from __future__ import annotations

import collections

import gymnasium as gym
import numpy as np
import pytest

import vtbench
from vtbench.agents.builtin import ExpertAgent
from vtbench.agents.protocol import episode_spec
from vtbench.core.reward import STAGE_TERMS, WEIGHTS, Stages, StageShaping

ENV_IDS = vtbench.env_ids()
SEED = 5


def test_staged_terms_telescope_to_the_change_of_the_potentials():
    rng = np.random.default_rng(0)
    stages = [Stages(*rng.uniform(-0.1, 1.2, 3)) for _ in range(50)]
    progress = rng.uniform(0, 1, 50)
    shaping = StageShaping()
    shaping.reset(stages[0], progress[0])
    sums = collections.Counter()
    for s, p in zip(stages[1:], progress[1:], strict=True):
        sums.update(shaping.step(s, p))
    first, last = stages[0].potentials(progress[0]), stages[-1].potentials(progress[-1])
    for k in STAGE_TERMS:
        assert sums[k] == pytest.approx(WEIGHTS[k] * (last[k] - first[k]))
        assert 0.0 <= last[k] <= 1.0
    assert Stages(0.0, 0, 0).potentials(0)["reach"] == 1.0  # at the target
    assert Stages(1.0, 0, 0).potentials(0)["reach"] < 1e-6  # a metre away


def episode(env_id: str, motion: str) -> tuple[float, collections.Counter, dict]:
    """One seeded episode of a scripted motion; its return, summed terms and last info."""
    expert = ExpertAgent()
    env = gym.make(env_id, **expert.env_kwargs)
    expert.attach_env(env)
    base = env.unwrapped
    obs, info = env.reset(seed=SEED)
    expert.reset(episode_spec(env), SEED)
    rng = np.random.default_rng(0)
    sums: collections.Counter = collections.Counter()
    total, steps, contact_at, done = 0.0, 0, None, False
    while not done:
        if motion == "expert":
            a = expert.act(obs)
        elif motion == "still":  # hold the start pose and grip forever
            a = base.hold_action()
        elif motion == "drop":  # open the gripper: let go of the tool or never close on the object
            a = base.hold_action()
            a[6] = 1.0
        elif motion == "random":
            a = rng.uniform(-1, 1, 7).astype(np.float32)
        else:  # "press": the expert until 30 steps into the interaction, then press there forever
            late = contact_at is not None and steps >= contact_at + 30
            a = base.hold_action() if late else expert.act(obs)
        obs, reward, terminated, truncated, info = env.step(a)
        steps += 1
        total += reward
        sums.update(info["reward_terms"])
        contact_at = steps if contact_at is None and info["contact"] else contact_at
        done = terminated or truncated
    env.close()
    return total, sums, info


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_no_scripted_farming_motion_earns_what_the_expert_earns(env_id):
    """Holding still, letting go, random motion and pressing forever in contact all earn less
    than solving the task on the same seed; no staged term sums to more than its weight."""
    expert, sums, info = episode(env_id, "expert")
    assert info["success"], (env_id, info["fail"])
    assert set(STAGE_TERMS) <= set(info["reward_terms"])
    for motion in ("still", "drop", "random", "press"):
        farmed, farm_sums, farm_info = episode(env_id, motion)
        assert not farm_info["success"], (env_id, motion)
        assert farmed < expert, (env_id, motion, farmed, expert, dict(farm_sums))
        for k in STAGE_TERMS:
            assert farm_sums[k] <= WEIGHTS[k] + 1e-9, (env_id, motion, k, farm_sums[k])
    for k in STAGE_TERMS:
        assert abs(sums[k]) <= WEIGHTS[k] + 1e-9


@pytest.mark.parametrize("env_id", ["VT-Probe-v0", "VT-Grasp-v0"])
def test_random_motion_sees_a_reward_gradient(env_id):
    """The shaping answers motion: random actions change the reach term (the old rewards of
    these envs were exactly zero until the object left the table)."""
    _, sums, _ = episode(env_id, "random")
    assert sums["reach"] != 0.0


def test_a_task_term_named_like_a_stage_is_refused(monkeypatch):
    env = gym.make("VT-Probe-v0", obs_mode="state")
    env.reset(seed=0)
    monkeypatch.setattr(env.unwrapped.task, "reward", lambda *a: {"progress": 1.0})
    with pytest.raises(ValueError, match=r"reward terms \['progress'\] clash"):
        env.step(np.zeros(7, np.float32))
    env.close()


def test_the_progress_reward_mode_keeps_only_the_tasks_progress_term():
    """``reward_mode="progress"`` (the reward before staging, for before/after learning curves):
    the same episode, with reach, touch and grasp at zero and everything else unchanged."""
    runs = {}
    for mode in ("staged", "progress"):
        env = gym.make("VT-Probe-v0", obs_mode="state", privileged=True, reward_mode=mode)
        env.reset(seed=SEED)
        rng = np.random.default_rng(1)
        rows = []
        for _ in range(40):
            a = rng.uniform(-1, 1, 7).astype(np.float32)
            obs, _, terminated, truncated, info = env.step(a)
            rows.append((obs["proprio"].copy(), dict(info["reward_terms"])))
            if terminated or truncated:
                break
        env.close()
        runs[mode] = rows
    assert len(runs["staged"]) == len(runs["progress"])
    assert any(t["reach"] != 0 for _, t in runs["staged"])
    for (p_staged, staged), (p_progress, progress) in zip(*runs.values(), strict=True):
        np.testing.assert_array_equal(p_staged, p_progress)
        assert progress["reach"] == progress["touch"] == progress["grasp"] == 0.0
        for k in set(staged) - {"reach", "touch", "grasp"}:
            assert progress[k] == staged[k], k
    with pytest.raises(ValueError, match="reward_mode"):
        gym.make("VT-Probe-v0", reward_mode="sparse")
