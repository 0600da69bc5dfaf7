"""Checks shared by the task tests."""

import pytest

from vtbench.agents.protocol import episode_spec


def width_commands_depend_on_the_observation(env, seed: int, phases, prepare) -> tuple[dict, int]:
    """Runs the task's expert; at every step in one of ``phases`` (past its first 3 steps) a fresh
    expert with the same seed, brought into that phase by ``prepare(fresh, first_obs, phase)``,
    must command the same width on the same observation: the command is a function of what a
    policy observes, not of the expert's history. Returns the final info and the steps checked."""
    obs, _ = env.reset(seed=seed)
    spec = episode_spec(env)
    expert = env.unwrapped.task.expert()
    expert.reset(spec, seed)
    first, checked = obs, 0
    while True:
        phase = expert.phase
        action = expert.act(obs)
        if phase in phases and expert.phase == phase and expert.phase_steps > 3:
            fresh = env.unwrapped.task.expert()
            fresh.reset(spec, seed)
            prepare(fresh, first, phase)
            assert fresh.act(obs)[6] == pytest.approx(float(action[6]), abs=1e-6), phase
            checked += 1
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info, checked


@pytest.fixture
def stateless_width_check():
    return width_commands_depend_on_the_observation
