"""A runtime for slow/fast agents: a 15 Hz chunk planner plus a 60 Hz residual corrector.

The paper's policies (and every baseline) see a short multi-rate observation window and emit a chunk
of future actions at the visual rate; the chunk is interpolated to the control rate and executed
while the next chunk is planned. OmniVTA adds a fast controller that, every control step, adds a
small residual to the interpolated ("slow") action. :class:`ChunkedAgent` implements that schedule
once, so an agent only writes ``plan`` (and optionally ``correct``)::

    class MyPolicy(ChunkedAgent):
        features = ("rgb_wrist", "tactile_left", "tactile_right", "proprio")

        def plan(self, window):           # every ``replan_every`` control steps
            return self.net(window)       # (chunk_len, 7) actions at ``chunk_hz``

        def correct(self, obs, slow):     # every control step; default: zero residual
            return self.reflex(obs, slow)

Schedule (defaults are the paper's): at control steps 0, 4, 8, ... (``replan_every=4``) ``plan`` is
called with the observation window and returns ``chunk_len=6`` actions at ``chunk_hz=15``. Action
``chunk[i]`` is the action at time ``t_plan + i / chunk_hz``; the control step ``j`` steps after the
plan executes the chunk interpolated at ``t_plan + j / control_hz``: linearly for translation and
gripper, by spherical interpolation of the rotations for the axis-angle part. Past the last chunk
entry the last action is held. Every control step the agent returns
``clip(slow + residual_scale * correct(obs, slow), -1, 1)``. A plan that is not an action chunk
(RDP's latent codes, decoded every control step with that step's touch) overrides
:meth:`ChunkedAgent.schedule` and :meth:`ChunkedAgent.slow_action`.

Observation window (the paper's: 2 visual frames, the 8 tactile frames of the same window, 2
proprioceptive samples): :class:`ObservationHistory` keeps the last control steps' observations and
stacks, per key, a leading time axis, oldest first. Visual keys (``rgb_*``, ``depth_*``) are sampled
every ``visual_stride`` control steps (the camera period: 4 at 15 Hz camera / 60 Hz control),
tactile keys (``tactile_*``) every control step, the other keys (``proprio``, ``privileged``,
``timestamps``) every ``proprio_stride`` steps (default: the camera period, so the 2 proprio samples
are taken at the two visual frames, Diffusion Policy's convention). Before enough steps have passed
in an episode the earliest observation is repeated.
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

import numpy as np

from vtbench.agents.protocol import EpisodeSpec

VISUAL_PREFIXES = ("rgb_", "depth_")
TACTILE_PREFIXES = ("tactile_",)


def stream_of(key: str) -> str:
    """Which stream an observation key belongs to: "visual", "tactile" or "proprio"."""
    if key.startswith(VISUAL_PREFIXES):
        return "visual"
    if key.startswith(TACTILE_PREFIXES):
        return "tactile"
    return "proprio"


class ObservationHistory:
    """The multi-rate observation window of the last control steps.

    ``push(obs)`` once per control step (the reset observation included); ``window()`` returns a
    dict key -> array with a leading time axis: ``visual_frames`` entries for visual keys,
    ``tactile_frames`` for tactile keys, ``proprio_samples`` for the rest, oldest first, the newest
    being the current step. ``steps(stream)`` gives the (possibly negative, i.e. padded) episode
    step index of each entry, which the unit tests use to check the window.
    """

    def __init__(
        self,
        visual_frames: int = 2,
        tactile_frames: int = 8,
        proprio_samples: int = 2,
        visual_stride: int = 4,
        proprio_stride: int | None = None,
        tactile_stride: int = 1,
    ):
        for name, v in (
            ("visual_frames", visual_frames),
            ("tactile_frames", tactile_frames),
            ("proprio_samples", proprio_samples),
            ("visual_stride", visual_stride),
            ("tactile_stride", tactile_stride),
        ):
            if int(v) < 1:
                raise ValueError(f"{name}={v!r} must be a positive integer")
        self.counts = {
            "visual": int(visual_frames),
            "tactile": int(tactile_frames),
            "proprio": int(proprio_samples),
        }
        self.strides = {
            "visual": int(visual_stride),
            "tactile": int(tactile_stride),
            "proprio": int(proprio_stride or visual_stride),
        }
        self.length = max((self.counts[s] - 1) * self.strides[s] + 1 for s in self.counts)
        self._buffer: deque[dict[str, np.ndarray]] = deque(maxlen=self.length)
        self.step = -1

    def reset(self) -> None:
        self._buffer.clear()
        self.step = -1

    def push(self, obs: dict[str, Any]) -> None:
        self._buffer.append({k: np.array(v, copy=True) for k, v in obs.items()})
        self.step += 1

    def steps(self, stream: str) -> list[int]:
        """Episode step of each window entry of ``stream`` (before padding), oldest first."""
        n, stride = self.counts[stream], self.strides[stream]
        return [self.step - (n - 1 - i) * stride for i in range(n)]

    def window(self) -> dict[str, np.ndarray]:
        if not self._buffer:
            raise RuntimeError("the observation history is empty: push() the reset observation")
        newest = len(self._buffer) - 1
        out = {}
        for key in self._buffer[-1]:
            stream = stream_of(key)
            frames = []
            for s in self.steps(stream):
                # Buffer index of episode step s; steps before the episode start repeat step 0's,
                # steps that fell out of the buffer cannot occur (the buffer spans every stream).
                idx = max(newest - (self.step - s), newest - self.step, 0)
                frames.append(self._buffer[idx][key])
            out[key] = np.stack(frames)
        return out


def _quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]]) / np.sqrt(
            1.0 + 0.25 * float(v @ v)
        )
    axis = v / angle
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-12:
        return 2.0 * q[1:]
    angle = 2.0 * np.arctan2(s, q[0])
    return q[1:] / s * angle


def slerp_rotvec(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """Spherical interpolation between two axis-angle rotations (t in [0, 1])."""
    qa, qb = _quat_from_rotvec(np.asarray(a, float)), _quat_from_rotvec(np.asarray(b, float))
    dot = float(qa @ qb)
    if dot < 0:
        qb, dot = -qb, -dot
    if dot > 0.9995:
        q = qa + t * (qb - qa)
    else:
        theta = np.arccos(dot)
        q = (np.sin((1 - t) * theta) * qa + np.sin(t * theta) * qb) / np.sin(theta)
    return _rotvec_from_quat(q)


def interpolate_chunk(
    chunk: np.ndarray, chunk_hz: float, control_hz: float, n_steps: int
) -> np.ndarray:
    """Resamples a chunk of 7-D actions at ``chunk_hz`` to ``n_steps`` actions at ``control_hz``.

    ``chunk[i]`` is the action at ``i / chunk_hz``; output ``j`` is the chunk at ``j / control_hz``:
    linear in translation (0:3) and gripper (6), slerp in rotation (3:6), the last entry held.
    """
    chunk = np.asarray(chunk, dtype=np.float64)
    if chunk.ndim != 2 or chunk.shape[1] != 7 or chunk.shape[0] < 1:
        raise ValueError(f"an action chunk must have shape (k >= 1, 7), got {chunk.shape}")
    if not np.isfinite(chunk).all():
        raise ValueError("the action chunk has non-finite entries")
    out = np.empty((n_steps, 7))
    last = chunk.shape[0] - 1
    for j in range(n_steps):
        x = j * chunk_hz / control_hz
        i = min(int(np.floor(x + 1e-9)), last)
        if i >= last:
            out[j] = chunk[last]
            continue
        t = x - i
        lo, hi = chunk[i], chunk[i + 1]
        out[j, :3] = (1 - t) * lo[:3] + t * hi[:3]
        out[j, 6] = (1 - t) * lo[6] + t * hi[6]
        out[j, 3:6] = slerp_rotvec(lo[3:6], hi[3:6], t) if t > 0 else lo[3:6]
    return out


def interpolate_linear(chunk: np.ndarray, chunk_hz: float, control_hz: float, n: int) -> np.ndarray:
    """(k, d) values at ``chunk_hz`` (a chunk's predicted forces) -> (n, d) at ``control_hz``,
    linear, the last one held past the end."""
    chunk = np.asarray(chunk, np.float64)
    times = np.arange(len(chunk)) / chunk_hz
    at = np.arange(n) / control_hz
    return np.stack([np.interp(at, times, chunk[:, d]) for d in range(chunk.shape[1])], axis=1)


class ChunkedAgent:
    """Base class of slow/fast agents: implements ``reset``/``act`` on top of ``plan``/``correct``.

    Subclasses set ``features`` and override :meth:`plan` (required), :meth:`correct` (optional
    residual; default zero) and :meth:`on_reset` (per-episode setup). ``self.spec``, ``self.seed``
    and ``self.rng`` (seeded per episode) are available in all three.
    """

    features: tuple[str, ...] = ()
    env_kwargs: ClassVar[dict[str, Any]] = {}

    def __init__(
        self,
        chunk_hz: float = 15.0,
        replan_every: int = 4,
        residual_scale: float = 1.0,
        visual_frames: int = 2,
        tactile_frames: int = 8,
        proprio_samples: int = 2,
        proprio_stride: int | None = None,
    ):
        if replan_every < 1:
            raise ValueError(f"replan_every={replan_every!r} must be a positive integer")
        if chunk_hz <= 0:
            raise ValueError(f"chunk_hz={chunk_hz!r} must be positive")
        self.chunk_hz = float(chunk_hz)
        self.replan_every = int(replan_every)
        self.residual_scale = float(residual_scale)
        self._history_args = dict(
            visual_frames=visual_frames,
            tactile_frames=tactile_frames,
            proprio_samples=proprio_samples,
            proprio_stride=proprio_stride,
        )
        self.history = ObservationHistory(**self._history_args)
        self.spec: EpisodeSpec | None = None
        self.seed: int | None = None
        self.rng = np.random.default_rng(0)
        self.step = 0
        self.plans = 0
        self._slow: np.ndarray | None = None
        self._since_plan = 0

    # -- to override -----------------------------------------------------------------------------
    def plan(self, window: dict[str, np.ndarray]) -> np.ndarray:
        """Returns a chunk of actions, shape (k, 7), at ``chunk_hz``; ``chunk[0]`` is for now."""
        raise NotImplementedError

    def schedule(self, plan: Any) -> Any:
        """What the control steps until the next plan read (:meth:`slow_action`): by default
        ``plan``, a (k, 7) chunk at ``chunk_hz``, interpolated to ``replan_every`` actions at the
        control rate. A policy whose plan is not an action chunk (a latent code decoded per
        control step, as RDP's) overrides this and :meth:`slow_action`."""
        chunk = np.asarray(plan, dtype=np.float64)
        if chunk.ndim == 1:
            chunk = chunk[None]
        return interpolate_chunk(chunk, self.chunk_hz, self.control_hz, self.replan_every)

    def slow_action(self, obs: dict[str, np.ndarray], j: int) -> np.ndarray:
        """The action of the ``j``-th control step since the plan, before the residual; it may
        read this step's observation (a fast decoder does)."""
        return self._slow[j]

    def correct(self, obs: dict[str, np.ndarray], slow_action: np.ndarray) -> np.ndarray:
        """Returns a residual (7,) added, times ``residual_scale``, to this step's slow action."""
        return np.zeros(7)

    def on_reset(self, spec: EpisodeSpec, seed: int) -> None:
        """Per-episode setup hook (called at the end of :meth:`reset`)."""

    # -- the protocol ----------------------------------------------------------------------------
    def reset(self, spec: EpisodeSpec, seed: int) -> None:
        self.spec = spec
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        stride = max(1, round(spec.control_hz / spec.camera_hz))
        self.history = ObservationHistory(visual_stride=stride, **self._history_args)
        self.step = 0
        self.plans = 0
        self._slow = None
        self._since_plan = 0
        self.on_reset(spec, seed)

    @property
    def control_hz(self) -> float:
        return float(self.spec.control_hz) if self.spec is not None else 60.0

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self.history.push(obs)
        if self._slow is None or self._since_plan >= self.replan_every:
            self._slow = self.schedule(self.plan(self.history.window()))
            self._since_plan = 0
            self.plans += 1
        slow = np.asarray(self.slow_action(obs, self._since_plan), dtype=np.float64)
        if slow.shape != (7,):
            raise ValueError(f"slow_action() must return shape (7,), got {slow.shape}")
        residual = np.asarray(self.correct(obs, slow.copy()), dtype=np.float64)
        if residual.shape != (7,):
            raise ValueError(f"correct() must return shape (7,), got {residual.shape}")
        self._since_plan += 1
        self.step += 1
        return np.clip(slow + self.residual_scale * residual, -1.0, 1.0).astype(np.float32)
