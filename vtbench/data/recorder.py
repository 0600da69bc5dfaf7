"""Recording an episode from a live env into an :class:`~vtbench.data.episode_file.Episode`.

The recorder keeps every stream at its own rate (tactile samples only when the sensor published,
images only when the camera rendered) and the simulator state after reset and after every control
step, which is what replay re-simulates from; :func:`base_attrs` describes the env an episode ran
in (collection and replay share it). The file format is :mod:`vtbench.data.episode_file`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from vtbench.data.episode_file import (
    FORMAT,
    IMAGE_STREAMS,
    SCHEMA_VERSION,
    Episode,
    Stream,
    jsonable,
)


def _state_spec() -> int:
    import mujoco

    return int(mujoco.mjtState.mjSTATE_INTEGRATION)


class EpisodeRecorder:
    """Buffers one episode from a live ``VTEnv`` and turns it into an :class:`Episode`.

    Call :meth:`reset` with the reset observation and info, :meth:`step` after every ``env.step``,
    then :meth:`finish`. The simulator state is read with ``mj_getState(mjSTATE_INTEGRATION)``
    after reset and after every control step. Tactile samples are kept only when the sensor
    published (its stamp moved), image samples only when the camera rendered (15 Hz).
    """

    def __init__(self, env, attrs: dict[str, Any] | None = None):
        import mujoco

        self.env = env
        self.base = env.unwrapped
        self.attrs = dict(attrs or {})
        self._spec = _state_spec()
        self._size = mujoco.mj_stateSize(self.base.model, self._spec)
        self._mujoco = mujoco
        self.dt = float(self.base.control_dt)

    # -- helpers --------------------------------------------------------------------------------
    def _state(self) -> np.ndarray:
        s = np.empty(self._size, np.float64)
        self._mujoco.mj_getState(self.base.model, self.base.data, s, self._spec)
        return s

    def _push(self, name: str, value, step: int) -> None:
        buf = self._buf.setdefault(name, ([], []))
        buf[0].append(np.array(value, copy=True))
        buf[1].append(step)

    def _observe(self, obs: dict, info: dict, step: int) -> None:
        for key in ("proprio", "privileged", "wrench"):
            if key in obs:
                self._push(key, obs[key], step)
        stamp = float(self.base.sensor.stamp)
        if "tactile_left" in obs and (self._tactile_stamp is None or stamp != self._tactile_stamp):
            self._tactile_stamp = stamp
            tstep = round(stamp / self.dt)
            self._push("tactile_left", obs["tactile_left"], tstep)
            self._push("tactile_right", obs["tactile_right"], tstep)
        rgb_stamp = float(obs["timestamps"][2])
        images = [k for k in IMAGE_STREAMS if k in obs]
        if images and (self._rgb_stamp is None or rgb_stamp != self._rgb_stamp):
            self._rgb_stamp = rgb_stamp
            istep = round(rgb_stamp / self.dt)
            for k in images:
                self._push(k, obs[k], istep)
        self._push("contact", np.uint8(bool(info["contact"])), step)
        self._push("contact_area", np.float32(info["contact_area"]), step)
        self._push("deformation", np.float32(info["deformation"]), step)
        self._push("tangential_deformation", np.float32(info["tangential_deformation"]), step)
        self._push("normal_force", np.asarray(info["normal_force"], np.float32), step)
        self._push("progress", np.float32(info["progress"]), step)
        self._states.append(self._state())

    # -- protocol -------------------------------------------------------------------------------
    def reset(self, obs: dict, info: dict) -> None:
        self._buf: dict[str, tuple[list, list]] = {}
        self._states: list[np.ndarray] = []
        self._tactile_stamp = None
        self._rgb_stamp = None
        self._step = 0
        self._return = 0.0
        self._last_info = info
        self._observe(obs, info, 0)

    def step(self, action, obs, reward, terminated, truncated, info, expert_action=None) -> None:
        """One control step; ``expert_action``: the expert's label when it differs from the
        executed ``action`` (DART collection), recorded as the ``expert_action`` stream."""
        self._push("action", np.asarray(action, np.float32), self._step)
        if expert_action is not None:
            self._push("expert_action", np.asarray(expert_action, np.float32), self._step)
        self._step += 1
        self._push("reward", np.float32(reward), self._step)
        self._return += float(reward)
        self._terminated, self._truncated = bool(terminated), bool(truncated)
        self._last_info = info
        self._observe(obs, info, self._step)

    def finish(self, extra_attrs: dict[str, Any] | None = None) -> Episode:
        info = self._last_info
        n = self._step
        streams = {}
        for name, (values, steps) in self._buf.items():
            step = np.asarray(steps, np.int32)
            streams[name] = Stream(np.stack(values), step * self.dt, step)
        outcome = {
            "success": bool(info.get("success", False)),
            "fail": str(info.get("fail", "")),
            "progress": float(info.get("progress", 0.0)),
            "steps": n,
            "terminated": bool(getattr(self, "_terminated", False)),
            "truncated": bool(getattr(self, "_truncated", False)),
            "return": self._return,
            "max_deformation": float(info.get("max_deformation", 0.0)),
        }
        attrs = {**self.attrs, **(extra_attrs or {})}
        attrs.update(
            n_steps=n,
            outcome=outcome,
            perturbations_applied=[dict(p) for p in info.get("perturbations", [])],
        )
        import mujoco

        state_attrs = {"spec": self._spec, "size": self._size, "mujoco": mujoco.__version__}
        return Episode(attrs, streams, np.stack(self._states), state_attrs)


def base_attrs(env, **extra) -> dict[str, Any]:
    """Root attributes describing the env an episode ran in (shared by collection and replay)."""
    base = env.unwrapped
    spec = base.tactile_spec
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "env_id": base.task.env_id(),
        "env_version": int(base.task.version),
        "task": base.task.name,
        "embodiment": base.spec_kwargs["embodiment"],
        "control_hz": float(1.0 / base.control_dt),
        "camera_hz": float(1.0 / (base.control_dt * base.camera_every)),
        "camera_every": int(base.camera_every),
        "tactile_hz": float(spec.rate_hz),
        "spec_kwargs": jsonable(dict(base.spec_kwargs)),
        "sensor_spec": dataclasses.asdict(spec),
        "wrist_camera": jsonable(dict(base.wrist_camera)),
        "provenance": provenance(),
        **extra,
    }


def provenance() -> dict[str, Any]:
    """vtbench version, git commit and library versions of the process writing an episode."""
    import platform

    import mujoco

    import vtbench
    from vtbench.eval.provenance import git_commit

    return {
        "vtbench": vtbench.__version__,
        "git_commit": git_commit(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
