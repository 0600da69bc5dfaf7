"""The benchmark's workloads: the expert replay must be the expert's own episode in every mode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vtbench
from vtbench.bench import ExpertReplay, RandomMotions, _TimedEnv, interleaved_steps_per_s

CASES = [(env_id, "state") for env_id in vtbench.env_ids()] + [("VT-Probe-v0", "rgb_tactile")]


@pytest.mark.parametrize(("env_id", "obs_mode"), CASES)
def test_expert_replay_reproduces_the_recorded_episode(env_id, obs_mode):
    workload = ExpertReplay(env_id, steps=1)
    _, actions = workload.episodes[0]
    env = gym.make(env_id, obs_mode=obs_mode, image_size=64)
    workload.start(env, 0)
    for t in range(len(actions)):
        *_, terminated, truncated, info = env.step(workload.action(env, t))
        if terminated or truncated:
            break
    env.close()
    assert t == len(actions) - 1, "the replay ended at another step than the expert's episode"
    assert info["success"]


def test_interleaved_rates_cover_every_env_and_are_positive():
    ids = ["VT-Probe-v0", "VT-Grasp-v0"]
    rates = interleaved_steps_per_s(
        {e: RandomMotions(e, steps=20) for e in ids}, "state", rounds=2, steps=12, block=5
    )
    assert sorted(rates) == sorted(ids)
    assert all(np.isfinite(r) and r > 0 for r in rates.values())


@pytest.mark.parametrize("workload_cls", [RandomMotions, ExpertReplay])
def test_every_round_replays_the_same_work(workload_cls):
    # 200 steps cross an episode boundary of the probe's expert.
    timed = _TimedEnv("VT-Probe-v0", "state", workload_cls("VT-Probe-v0", steps=200))
    ends = []
    for _ in range(2):
        timed.restart()
        timed.advance(120)
        timed.advance(80)
        ends.append(timed.env.unwrapped.data.qpos.copy())
    timed.env.close()
    np.testing.assert_array_equal(ends[0], ends[1])
