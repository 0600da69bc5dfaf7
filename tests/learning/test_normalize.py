"""Min-max normalisation: round trips, constant dimensions, values at and beyond the bounds."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vtbench.learning.normalize import MinMaxNormalizer


def expert_like_actions(n: int = 200, seed: int = 0) -> np.ndarray:
    """Translation varies, roll and pitch are always 0, yaw varies, gripper at one width."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n, 7), np.float32)
    a[:, :3] = rng.uniform(-0.3, 0.2, (n, 3))
    a[:, 5] = rng.uniform(-0.05, 0.05, n)
    a[:, 6] = 0.25
    return a


def test_round_trip_with_constant_dimensions():
    a = expert_like_actions()
    norm = MinMaxNormalizer.fit(a)
    assert norm.constant.tolist() == [False, False, False, True, True, False, True]
    y = norm.normalize(a)
    assert y.dtype == np.float32 and np.abs(y).max() <= 1.0
    assert np.all(y[:, norm.constant] == 0.0)
    np.testing.assert_allclose(norm.unnormalize(y), a, atol=1e-6)
    # A network's output on a constant dimension is ignored: the constant comes back.
    noisy = y.copy()
    noisy[:, 3:5] = np.random.default_rng(1).uniform(-1, 1, (len(a), 2))
    back = norm.unnormalize(noisy)
    assert np.all(back[:, 3:5] == 0.0) and np.all(back[:, 6] == np.float32(0.25))


def test_bounds_map_exactly_and_overshoot_is_clipped():
    a = expert_like_actions()
    norm = MinMaxNormalizer.fit(a)
    lo, hi = a.min(0), a.max(0)
    varying = ~norm.constant
    assert np.all(norm.normalize(lo)[varying] == -1.0)
    assert np.all(norm.normalize(hi)[varying] == 1.0)
    assert np.all(norm.unnormalize(np.full(7, -1.0, np.float32)) == lo)
    assert np.all(norm.unnormalize(np.full(7, 1.0, np.float32)) == hi)
    # A sampler overshooting [-1, 1] never yields an action outside the demonstrations' range.
    assert np.all(norm.unnormalize(np.full(7, 1.7, np.float32)) == hi)
    # Inputs beyond the training range stay beyond it unless clipping is asked for.
    assert np.all(norm.normalize(hi + 1.0, clip=True)[varying] == 1.0)


def test_observations_outside_the_training_range_are_not_clipped():
    """A G-protocol state beyond the training range (a raised stand) must reach the policy as
    such: the map is linear on both sides of the range, so two out-of-range inputs stay apart."""
    train = np.array([[-0.188], [-0.094]])  # stand height below the TCP in Adjust's training set
    norm = MinMaxNormalizer.fit(train)
    raised = norm.normalize(np.array([[-0.075], [-0.055]]))
    np.testing.assert_allclose(raised[:, 0], [1.0 + 2 * 0.019 / 0.094, 1.0 + 2 * 0.039 / 0.094])
    assert raised[1, 0] > raised[0, 0] > 1.0
    np.testing.assert_allclose(norm.select([0]).normalize(train), [[-1.0], [1.0]])


def test_torch_tensors_and_stats_round_trip():
    a = expert_like_actions()
    norm = MinMaxNormalizer.fit(a)
    again = MinMaxNormalizer.from_stats(norm.stats())
    t = torch.from_numpy(a)
    y = again.normalize(t)
    assert isinstance(y, torch.Tensor) and y.dtype == torch.float32
    np.testing.assert_array_equal(y.numpy(), norm.normalize(a))
    torch.testing.assert_close(again.unnormalize(y), t, atol=1e-6, rtol=0)


def test_bad_statistics_are_clear_errors():
    with pytest.raises(ValueError, match="max < min in dimensions \\[1\\]"):
        MinMaxNormalizer([0, 1], [1, 0])
    with pytest.raises(ValueError, match="'min' and 'max'"):
        MinMaxNormalizer.from_stats({"mean": [0.0]})
    with pytest.raises(ValueError, match="expected last dimension 7"):
        MinMaxNormalizer.fit(expert_like_actions()).normalize(np.zeros(6))
