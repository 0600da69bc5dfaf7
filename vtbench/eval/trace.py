"""Per-step traces of one episode: what the env measured and what the agent reported.

A mechanism figure (a gate's weights against contact, a reflex's residual after a push) needs
the inside of an episode, not its outcome. :class:`EpisodeTrace` is an observer of the runner's
episode loop (:func:`vtbench.eval.runner.run_episode`): after the reset and after every step it
records the env's interaction contact (``info["contact"]``), the pads' summed normal load
(:func:`vtbench.data.labels.field_load`, mm) and the agent attributes it was asked for (e.g. an
agent's ``last_contact_probability``), whatever they hold then. :func:`trace_episode` runs one
work item of a protocol that way.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vtbench.eval.protocols import WorkItem


class EpisodeTrace:
    """Rows of (step, contact, load, the agent's ``attributes``) of one episode."""

    def __init__(self, env, agent, attributes: tuple[str, ...] = ()):
        self.env = env.unwrapped
        self.agent = agent
        self.attributes = tuple(attributes)
        self.rows: list[dict[str, Any]] = []

    def capture(self, force: bool = False) -> None:
        from vtbench.data.labels import field_load

        del force  # every step is kept
        env = self.env
        row: dict[str, Any] = {
            "step": int(env._step),
            "contact": bool(env._contact),
            "load_mm": float(sum(field_load(f) for f in env.sensor.fields)),
        }
        for name in self.attributes:
            value = getattr(self.agent, name, None)
            row[name] = None if value is None else np.asarray(value, np.float64).tolist()
        self.rows.append(row)


def trace_episode(agent, item: WorkItem, attributes: tuple[str, ...]) -> tuple[dict, list[dict]]:
    """Runs ``item`` with ``agent`` (its env kwargs merged as the runner merges them) and returns
    the episode's record and its trace."""
    import gymnasium as gym

    from vtbench.agents.protocol import agent_env_kwargs, attach_env
    from vtbench.eval.runner import merge_env_kwargs, run_episode

    env = gym.make(item.env_id, **merge_env_kwargs(agent_env_kwargs(agent), item.env_kwargs))
    try:
        attach_env(agent, env)
        trace = EpisodeTrace(env, agent, attributes)
        record = run_episode(env, agent, item, trace)
    finally:
        env.close()
    return record, trace.rows
