"""Physics signatures of the simulated tactile sensor on the probe bench (MuJoCo in the loop)."""

from __future__ import annotations

import numpy as np
import pytest

from vtbench.sensors.probe import BenchConfig, ProbeBench, squeeze_box
from vtbench.sensors.specs import SENSORS
from vtbench.sim.gripper import LINK_HALF_THICKNESS_M


def curl(field: np.ndarray) -> float:
    """Sum over markers of (r x u)_z about the pressure centroid: the field's rotation."""
    w = np.clip(field[..., 2], 0, None)
    rows, cols = np.mgrid[: field.shape[0], : field.shape[1]]
    cr, cc = (rows * w).sum() / w.sum(), (cols * w).sum() / w.sum()
    return float(((rows - cr) * field[..., 1] - (cols - cc) * field[..., 0]).sum())


@pytest.fixture(scope="module")
def bench():
    return ProbeBench(BenchConfig(indenter="sphere"))


def test_no_contact_gives_zero_field(bench):
    bench.reset(0)
    field = bench.settle(10)
    assert np.all(field == 0.0)
    assert bench.sensor.deformation == 0.0


def test_press_grows_monotonically_centred_and_symmetric(bench):
    bench.reset(0)
    peaks = []
    for force in (0.5, 1.0, 2.0, 3.0):
        field = bench.press(force)
        uz = field[..., 2]
        peaks.append(uz.max())
        r, c = np.unravel_index(uz.argmax(), uz.shape)
        assert abs(r - (uz.shape[0] - 1) / 2) <= 1 and abs(c - (uz.shape[1] - 1) / 2) <= 1
        # mirror symmetry of the normal field about the pad centre (rows and columns)
        assert np.abs(uz - uz[::-1, :]).max() < 0.15 * uz.max()
        assert np.abs(uz - uz[:, ::-1]).max() < 0.15 * uz.max()
    assert np.all(np.diff(peaks) > 0), peaks


@pytest.mark.parametrize("axis", [0, 1])
def test_slide_shear_aligned_grows_then_saturates(bench, axis):
    bench.reset(0)
    fields = bench.slide(2.0, 0.004, steps=60, axis=axis)
    mean = np.array([f[..., :2].reshape(-1, 2).mean(0) for f in fields])
    along, across = mean[:, axis], mean[:, 1 - axis]
    assert along[-1] > 0.02
    assert np.all(np.abs(across) < 0.2 * np.abs(along).max())
    assert along[10] > along[1]  # grows while sticking
    late = along[30:]
    assert np.ptp(late) < 0.25 * along.max()  # saturated: slip, no further growth


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_twist_gives_curl_following_direction(bench, sign):
    bench.reset(0)
    fields = bench.twist(2.0, sign * 0.3, steps=40)
    assert np.sign(curl(fields[-1])) == sign
    assert abs(curl(fields[-1])) > 0.5


def test_squeezed_box_gives_mirrored_fields():
    left, right = squeeze_box()
    assert left[..., 2].max() > 0.005
    np.testing.assert_allclose(left[..., 2], right[..., 2], atol=0.1 * left[..., 2].max())


@pytest.mark.parametrize("name", sorted(SENSORS))
def test_every_sensor_spec_runs_on_the_bench(name):
    b = ProbeBench(BenchConfig(sensor=name))
    b.reset(0)
    field = b.press(1.0)
    spec = SENSORS[name]
    assert field.shape == (spec.rows, spec.cols, 3) and field.dtype == np.float32
    assert field[..., 2].max() > 0


# -- no tunnelling ---------------------------------------------------------------------------


def _press_trace(bench: ProbeBench, force_n: float, speed_m_s: float, steps: int = 90):
    """Steps ``force_n`` onto the pad from 2 mm above, the indenter already moving at
    ``speed_m_s`` toward it; returns (deepest tip position below the pad surface over the
    press (m), the last 30 fields)."""
    m, d = bench.model, bench.data
    z = m.joint("bench/z").id
    bench.reset()
    d.qvel[m.jnt_dofadr[z]] = -speed_m_s
    d.ctrl[bench.acts["z"]] = -force_n
    deepest, fields = 0.0, []
    for _ in range(steps):
        fields.append(bench._step())
        tip = d.qpos[m.jnt_qposadr[z]] - bench.tip_half_height
        deepest = max(deepest, bench.pad_pos[2] - tip)
    return deepest, fields[-30:]


@pytest.mark.parametrize("indenter", ["sphere", "flat", "cylinder"])
@pytest.mark.parametrize("speed_m_s", [0.0, 1.0])
def test_nothing_passes_through_a_pad(indenter, speed_m_s):
    """Presses and strikes up to 30 N (several times the damage load; 1 m/s is beyond the arm's
    0.6 m/s) stop in the gel or on the rigid backing behind it, short of the backing's mid-plane
    (past which a box contact pushes an object out through the back), and the pad reads them.
    Without the backing a 6 N step of the sphere (4 N of the flat punch) went through the 3 mm
    gel box and fell away, and the field read zero."""
    bench = ProbeBench(BenchConfig(indenter=indenter))
    stop = bench.spec_t.thickness_m + LINK_HALF_THICKNESS_M
    for force in (5.0, 10.0, 20.0, 30.0):
        deepest, fields = _press_trace(bench, force, speed_m_s)
        assert deepest < stop, (force, deepest)
        assert max(np.abs(f[..., 2]).max() for f in fields) > 0.1, force


@pytest.mark.parametrize("name", sorted(SENSORS))
def test_no_sensor_lets_a_30_n_strike_through(name):
    bench = ProbeBench(BenchConfig(sensor=name))
    deepest, fields = _press_trace(bench, 30.0, 1.0)
    assert deepest < bench.spec_t.thickness_m + LINK_HALF_THICKNESS_M, deepest
    assert np.abs(fields[-1][..., 2]).max() > 0.1
