"""The slow/fast runtime: plan schedule, chunk interpolation, residual correction, obs window."""

from __future__ import annotations

import numpy as np
import pytest

from vtbench.agents.protocol import Agent, EpisodeSpec
from vtbench.agents.runtime import (
    ChunkedAgent,
    ObservationHistory,
    interpolate_chunk,
    slerp_rotvec,
)


def make_spec(control_hz=60.0, camera_hz=15.0) -> EpisodeSpec:
    return EpisodeSpec(
        "VT-Probe-v0",
        {},
        control_hz,
        camera_hz,
        60.0,
        {"max_translation_m": 0.01, "max_rotation_rad": 0.05, "max_lead_m": 0.03},
        ("proprio", "tactile_left", "rgb_wrist"),
    )


def fake_obs(step: int) -> dict[str, np.ndarray]:
    camera_step = step - step % 4  # the camera refreshes every 4 control steps
    return {
        "proprio": np.full(10, step, np.float32),
        "tactile_left": np.full((3, 2, 3), step, np.float32),
        "rgb_wrist": np.full((4, 4, 3), camera_step, np.uint8),
    }


class CountingPlanner(ChunkedAgent):
    """Chunk p (the p-th plan): x = 0.1 p + 0.01 i, rot z = 0.1 i, gripper = -1 + 0.2 i."""

    features = ("proprio", "tactile_left", "rgb_wrist")

    def __init__(self, **kw):
        super().__init__(**kw)
        self.plan_steps: list[int] = []
        self.windows: list[dict] = []
        self.corrections: list[tuple[int, np.ndarray]] = []

    def on_reset(self, spec, seed):
        self.plan_steps, self.windows, self.corrections = [], [], []

    def plan(self, window):
        p = len(self.plan_steps)
        self.plan_steps.append(self.step)
        self.windows.append(window)
        chunk = np.zeros((6, 7))
        i = np.arange(6)
        chunk[:, 0] = 0.1 * p + 0.01 * i
        chunk[:, 5] = 0.1 * i
        chunk[:, 6] = -1.0 + 0.2 * i
        return chunk

    def correct(self, obs, slow_action):
        self.corrections.append((self.step, slow_action.copy()))
        r = np.zeros(7)
        r[1] = 0.2
        return r


def run(agent, steps):
    agent.reset(make_spec(), seed=3)
    return np.array([agent.act(fake_obs(t)) for t in range(steps)])


def test_is_an_agent():
    assert isinstance(CountingPlanner(), Agent)


def test_plans_every_four_steps_and_interpolates_linearly():
    agent = CountingPlanner(residual_scale=0.5)
    actions = run(agent, 12)
    assert agent.plan_steps == [0, 4, 8]
    assert agent.plans == 3
    for t in range(12):
        p, j = divmod(t, 4)
        frac = j * 15.0 / 60.0  # position between chunk[0] and chunk[1]
        assert actions[t, 0] == pytest.approx(0.1 * p + 0.01 * frac, abs=1e-6)
        assert actions[t, 5] == pytest.approx(0.1 * frac, abs=1e-6)  # slerp about one axis
        assert actions[t, 6] == pytest.approx(-1.0 + 0.2 * frac, abs=1e-6)
        assert actions[t, 1] == pytest.approx(0.5 * 0.2)  # slow + scale * residual
    # correct() runs every control step and sees the slow (interpolated) action
    assert [s for s, _ in agent.corrections] == list(range(12))
    assert agent.corrections[5][1][0] == pytest.approx(0.1 + 0.01 * 0.25)


def test_full_chunk_execution_holds_the_last_action():
    agent = CountingPlanner(replan_every=24)
    actions = run(agent, 24)
    assert agent.plan_steps == [0]
    expected = [0.01 * min(t / 4.0, 5.0) for t in range(24)]
    np.testing.assert_allclose(actions[:, 0], expected, atol=1e-6)
    assert actions[23, 6] == pytest.approx(0.0)  # -1 + 0.2 * 5


def test_plans_exactly_every_four_steps_and_meets_the_chunk_at_its_knots():
    """Over a long episode the plan steps are exactly 0, 4, 8, ...; executing a whole chunk, the
    control step 4 i (i / 15 s after the plan) returns chunk[i] in all 7 dimensions, also for a
    curved path with rotations about changing axes."""
    agent = CountingPlanner()
    run(agent, 61)
    assert agent.plan_steps == list(range(0, 61, 4))
    rng = np.random.default_rng(0)
    chunk = rng.uniform(-0.8, 0.8, (6, 7))
    chunk[:, 3:6] *= 0.6

    class Fixed(ChunkedAgent):
        def plan(self, window):
            return chunk

    fixed = Fixed(replan_every=24)
    actions = run(fixed, 24)
    assert fixed.plans == 1
    np.testing.assert_allclose(actions[::4], chunk, atol=1e-6)


def test_reset_restarts_the_schedule():
    agent = CountingPlanner()
    run(agent, 6)
    run(agent, 5)
    assert agent.plan_steps == [0, 4]


def test_output_is_clipped_and_bad_chunks_raise():
    class Big(ChunkedAgent):
        def plan(self, window):
            return np.full((6, 7), 5.0)

    agent = Big()
    agent.reset(make_spec(), 0)
    assert np.all(agent.act(fake_obs(0)) == 1.0)

    class Bad(ChunkedAgent):
        def plan(self, window):
            return np.zeros((6, 6))

    agent = Bad()
    agent.reset(make_spec(), 0)
    with pytest.raises(ValueError, match="shape"):
        agent.act(fake_obs(0))


def test_observation_window_is_the_papers():
    agent = CountingPlanner()
    run(agent, 12)
    first, third = agent.windows[0], agent.windows[2]  # planned at steps 0 and 8
    assert first["rgb_wrist"].shape == (2, 4, 4, 3)
    assert first["tactile_left"].shape == (8, 3, 2, 3)
    assert first["proprio"].shape == (2, 10)
    # step 0: everything is the padded reset observation
    assert first["tactile_left"][:, 0, 0, 0].tolist() == [0.0] * 8
    # step 8: 2 visual frames one camera period apart, the 8 tactile frames of that window,
    # 2 proprio samples at the visual frames
    assert third["rgb_wrist"][:, 0, 0, 0].tolist() == [4, 8]
    assert third["tactile_left"][:, 0, 0, 0].tolist() == [1, 2, 3, 4, 5, 6, 7, 8]
    assert third["proprio"][:, 0].tolist() == [4, 8]


def test_history_padding_and_strides():
    h = ObservationHistory(
        visual_frames=3, tactile_frames=4, proprio_samples=2, visual_stride=4, proprio_stride=1
    )
    assert h.length == 9
    for t in range(6):
        h.push(fake_obs(t))
    w = h.window()
    assert h.steps("visual") == [-3, 1, 5]
    assert w["rgb_wrist"][:, 0, 0, 0].tolist() == [0, 0, 4]
    assert w["tactile_left"][:, 0, 0, 0].tolist() == [2, 3, 4, 5]
    assert w["proprio"][:, 0].tolist() == [4, 5]
    for t in range(6, 40):
        h.push(fake_obs(t))
    assert h.window()["tactile_left"][:, 0, 0, 0].tolist() == [36, 37, 38, 39]


def test_interpolate_chunk_and_slerp():
    chunk = np.zeros((2, 7))
    chunk[1, :3] = [0.4, -0.4, 0.8]
    chunk[1, 3:6] = [0.0, 0.2, 0.0]
    chunk[1, 6] = 1.0
    out = interpolate_chunk(chunk, 15.0, 60.0, 6)
    np.testing.assert_allclose(out[:, 0], [0, 0.1, 0.2, 0.3, 0.4, 0.4])
    np.testing.assert_allclose(out[:, 4], [0, 0.05, 0.1, 0.15, 0.2, 0.2], atol=1e-12)
    np.testing.assert_allclose(out[:, 6], [0, 0.25, 0.5, 0.75, 1.0, 1.0])
    # slerp of 90 deg about x and 90 deg about y: the geodesic midpoint, 2 acos(sqrt(2/3)) rad
    # about (1, 1, 0) / sqrt(2)
    mid = slerp_rotvec(np.array([np.pi / 2, 0, 0]), np.array([0, np.pi / 2, 0]), 0.5)
    assert np.linalg.norm(mid) == pytest.approx(2 * np.arccos(np.sqrt(2 / 3)))
    assert mid[0] == pytest.approx(mid[1])
    assert mid[2] == pytest.approx(0.0)
    with pytest.raises(ValueError):
        interpolate_chunk(np.zeros((0, 7)), 15, 60, 4)
    with pytest.raises(ValueError):
        interpolate_chunk(np.full((2, 7), np.nan), 15, 60, 4)
