"""The agent protocol: how every policy, scripted or learned, plugs into vtbench.

``act`` is called once per control step (60 Hz). A slow planner (e.g. a diffusion policy emitting
15 Hz action chunks) keeps its own schedule inside ``act``; ``vtbench.agents.runtime`` provides the
chunk-and-correct schedule so agents only implement ``plan`` and ``correct``. Training is outside
the protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class EpisodeSpec:
    """What an agent is told at reset: which env, with which kwargs, at which rates and scales."""

    env_id: str
    env_kwargs: dict[str, Any]
    control_hz: float
    camera_hz: float
    tactile_hz: float
    action_scale: dict[str, float]
    observation_keys: tuple[str, ...]
    # ``"transfer"``: the training-context fields (``sensor``, ``embodiment``) the evaluation
    # varies on purpose (a transfer protocol); absent otherwise.
    extra: dict[str, Any] = field(default_factory=dict)
    # The wrist camera's calibration: ``fovy_deg`` and its mount in the TCP frame (``mount_pos``,
    # ``mount_rot``), for agents that back-project its depth (vtbench.sim.pointcloud).
    wrist_camera: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Agent(Protocol):
    """A policy. ``features`` lists the observation keys it consumes (the runner checks them)."""

    features: tuple[str, ...]

    def reset(self, spec: EpisodeSpec, seed: int) -> None: ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


def episode_spec(env) -> EpisodeSpec:
    """Builds the spec of an (unwrapped) ``VTEnv``."""
    base = env.unwrapped
    s = base.action_scale
    return EpisodeSpec(
        env_id=base.task.env_id(),
        env_kwargs=dict(base.spec_kwargs),
        control_hz=1.0 / base.control_dt,
        camera_hz=1.0 / (base.control_dt * base.camera_every),
        tactile_hz=base.tactile_spec.rate_hz,
        action_scale={
            "max_translation_m": s.max_translation_m,
            "max_rotation_rad": s.max_rotation_rad,
            "max_lead_m": s.max_lead_m,
        },
        observation_keys=tuple(base.observation_space.spaces),
        wrist_camera=dict(base.wrist_camera),
    )


# -- optional parts of the protocol (added with the evaluation layer) -----------------------------
# An agent may also define:
#   env_kwargs: dict   env kwargs it needs (e.g. {"privileged": True, "obs_mode": "tactile"}); the
#                      evaluation runner merges them into every env it makes for the agent.
#   attach_env(env)    called by the runner once per env the agent is bound to (before reset), for
#                      agents that need the env object itself (the scripted-expert wrapper does).


def agent_env_kwargs(agent) -> dict[str, Any]:
    """The env kwargs an agent declares it needs (its ``env_kwargs`` attribute; default none)."""
    kwargs = getattr(agent, "env_kwargs", None) or {}
    if not isinstance(kwargs, dict):
        raise TypeError(
            f"{type(agent).__name__}.env_kwargs must be a dict, got {type(kwargs).__name__}"
        )
    return dict(kwargs)


def attach_env(agent, env) -> None:
    """Tells an agent which env it is bound to, if it wants to know (``attach_env`` hook)."""
    hook = getattr(agent, "attach_env", None)
    if callable(hook):
        hook(env)
