"""The benchmark's workloads: the expert replay must be the expert's own episode in every mode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vtbench
from vtbench.bench import ExpertReplay, RandomMotions, interleaved_steps_per_s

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
        {e: RandomMotions(e, steps=20) for e in ids}, "state", rounds=2, block=5
    )
    assert sorted(rates) == sorted(ids)
    assert all(np.isfinite(r) and r > 0 for r in rates.values())
