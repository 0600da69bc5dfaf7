"""The built-in agents: ``expert`` (each task's scripted expert) and ``random``."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from vtbench.agents.protocol import EpisodeSpec


class ExpertAgent:
    """Wraps the scripted expert of whichever task the env runs (``env.unwrapped.task.expert()``).

    The experts plan with privileged object state and regulate contact with the tactile fields, so
    this agent asks for ``privileged=True`` and ``obs_mode="tactile"`` (``env_kwargs``). The runner
    calls :meth:`attach_env` when it binds the agent to an env; a fresh task expert is built at
    every reset so no state leaks from one episode into the next.
    """

    env_kwargs: ClassVar[dict[str, Any]] = {"privileged": True, "obs_mode": "tactile"}
    features: tuple[str, ...] = ("proprio", "privileged", "tactile_left", "tactile_right")

    def __init__(self, checkpoint: str | None = None):
        if checkpoint is not None:
            raise ValueError("the expert agent takes no checkpoint")
        self._env = None
        self._expert = None

    def attach_env(self, env) -> None:
        self._env = env.unwrapped

    def reset(self, spec: EpisodeSpec, seed: int) -> None:
        if self._env is not None and self._env.task.env_id() == spec.env_id:
            task = self._env.task
        else:  # not attached: rebuild the task from the spec (experts only read the task config)
            task = _task_from_spec(spec)
        self._expert = task.expert()
        self._expert.reset(spec, seed)
        self.features = tuple(getattr(self._expert, "features", self.features))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self._expert is None:
            raise RuntimeError("call reset() before act()")
        return self._expert.act(obs)


def _task_from_spec(spec: EpisodeSpec):
    import dataclasses

    from vtbench.core.registry import task_for_env_id

    cls = task_for_env_id(spec.env_id)
    fields = {f.name for f in dataclasses.fields(cls.Config)}
    return cls(cls.Config(**{k: v for k, v in spec.env_kwargs.items() if k in fields}))


class RandomAgent:
    """Uniform random actions in [-1, 1]^7 from a generator seeded by the episode seed.

    ``gripper="open"`` (default) holds the gripper fully open, ``"random"`` draws it too. It reads
    no observation, so it runs the env in the cheap ``state`` observation mode.
    """

    env_kwargs: ClassVar[dict[str, Any]] = {"obs_mode": "state"}
    features: tuple[str, ...] = ()

    def __init__(self, checkpoint: str | None = None, gripper: str = "open"):
        if checkpoint is not None:
            raise ValueError("the random agent takes no checkpoint")
        if gripper not in ("open", "random"):
            raise ValueError(f"gripper={gripper!r}; valid: open, random")
        self.gripper = gripper
        self.rng = np.random.default_rng(0)

    def reset(self, spec: EpisodeSpec, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        a = self.rng.uniform(-1.0, 1.0, 7)
        if self.gripper == "open":
            a[6] = 1.0
        return a.astype(np.float32)
