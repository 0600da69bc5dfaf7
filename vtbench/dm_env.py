"""Every VT env as a ``dm_env.Environment``, with its model bound to dm-control's ``Physics``.

Users of dm_control, Acme-style loops and ``dm_control.viewer`` expect the dm_env interface:
``reset()`` and ``step(action)`` return ``TimeStep`` tuples, the specs are ``dm_env.specs``
arrays, and ``step`` after a last time step starts the next episode. :func:`load` wraps the very
Gymnasium env that ``gym.make`` builds (its TimeLimit included), so there is one step loop and a
seeded dm_env rollout equals the Gymnasium one step for step:

- ``observation_spec()`` is a dict of ``BoundedArray`` with the shapes, dtypes and bounds of the
  Gymnasium ``Dict`` space; ``action_spec()`` is the 7-D relative action in [-1, 1];
- a task's termination (success or failure) is a LAST step with discount 0; the time limit is a
  LAST step with discount 1 (the episode was cut, not ended, so bootstrapping is right);
- the step's ``info`` dict (reward terms, contact, evaluation) has no place in a ``TimeStep``;
  it is kept as :attr:`VTDmEnv.last_info`;
- :attr:`VTDmEnv.physics` is a ``dm_control.mujoco.Physics`` over the env's own ``MjData`` (no
  copy), so named indexing (``physics.named.data.qpos``), ``physics.render`` and the viewer see
  the live simulation. On a machine with a display::

      from dm_control import viewer
      import vtbench.dm_env
      viewer.launch(lambda: vtbench.dm_env.load("VT-Grasp-v0", seed=0))
"""

from __future__ import annotations

from typing import Any

import dm_env
import gymnasium as gym
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco.wrapper import MjData
from dm_env import specs
from gymnasium import spaces

import vtbench.core.registry  # noqa: F401  (registers the VT-*-v0 ids)


def _spec(space: gym.Space, name: str) -> specs.Array:
    if not isinstance(space, spaces.Box):
        raise TypeError(f"{name}: no dm_env spec for a {type(space).__name__} space")
    return specs.BoundedArray(space.shape, space.dtype, space.low, space.high, name=name)


class VTDmEnv(dm_env.Environment):
    """A VT env behind the dm_env interface; build it with :func:`load`."""

    def __init__(self, env: gym.Env, seed: int | None = None):
        self.gym_env = env
        self._seed = seed
        self._needs_reset = True
        self._physics: dm_mujoco.Physics | None = None
        self.last_info: dict[str, Any] = {}
        space = env.observation_space
        self._observation_spec = {k: _spec(s, k) for k, s in space.spaces.items()}
        self._action_spec = _spec(env.action_space, "action")

    @property
    def physics(self) -> dm_mujoco.Physics:
        """dm-control's ``Physics`` over the env's live ``MjData`` (built on first use)."""
        if self._physics is None:
            self._physics = dm_mujoco.Physics(MjData(self.gym_env.unwrapped.data))
        return self._physics

    def reset(self) -> dm_env.TimeStep:
        # The first reset takes the seed; later ones continue the env's random stream, as
        # repeated gym resets without a seed do.
        obs, info = self.gym_env.reset(seed=self._seed)
        self._seed = None
        self._needs_reset = False
        self.last_info = info
        return dm_env.restart(obs)

    def step(self, action) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        obs, reward, terminated, truncated, info = self.gym_env.step(np.asarray(action))
        self.last_info = info
        if terminated or truncated:
            self._needs_reset = True
        if terminated:
            return dm_env.termination(reward, obs)
        if truncated:
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self) -> dict[str, specs.Array]:
        return dict(self._observation_spec)

    def action_spec(self) -> specs.BoundedArray:
        return self._action_spec

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, name="reward")

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="discount")

    def close(self) -> None:
        if self._physics is not None:
            self._physics.free()
            self._physics = None
        self.gym_env.close()


def load(env_id: str, seed: int | None = None, **env_kwargs: Any) -> VTDmEnv:
    """``VTDmEnv`` of ``gym.make(env_id, **env_kwargs)``; ``seed`` seeds its first reset."""
    return VTDmEnv(gym.make(env_id, **env_kwargs), seed=seed)
