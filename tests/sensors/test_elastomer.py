"""Physics signatures of the elastomer model, driven by synthetic contact inputs (no MuJoCo)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vtbench.sensors.elastomer import ElastomerModel, GelBank, GelParams, _half_space_response

DT = 1.0 / 60.0


def make(method: str = "auto", **overrides) -> ElastomerModel:
    kw = {"rows": 21, "cols": 15, "pitch_m": 0.001, "lag_s": 0.0}
    kw.update(overrides)
    return ElastomerModel(GelParams(**kw), method=method)


def coords(p: GelParams) -> tuple[np.ndarray, np.ndarray]:
    """Taxel / marker positions (m) in the pad frame, origin at the pad centre."""
    x = (np.arange(p.rows) - (p.rows - 1) / 2) * p.pitch_m
    y = (np.arange(p.cols) - (p.cols - 1) / 2) * p.pitch_m
    return np.meshgrid(x, y, indexing="ij")


def sphere_cap(p: GelParams, radius: float, delta: float) -> np.ndarray:
    """Penetration depth of a sphere of ``radius`` pressed ``delta`` into the pad at its centre."""
    x, y = coords(p)
    r2 = x * x + y * y
    inside = r2 < radius * radius
    d = np.sqrt(np.where(inside, radius * radius - r2, 0.0)) - (radius - delta)
    return np.where(inside, np.maximum(d, 0.0), 0.0)


def patch(p: GelParams, half: int, depth: float = 5e-4) -> np.ndarray:
    """Uniform depth on a centred square of (2 half + 1)^2 taxels."""
    d = np.zeros((p.rows, p.cols))
    ci, cj = p.rows // 2, p.cols // 2
    d[ci - half : ci + half + 1, cj - half : cj + half + 1] = depth
    return d


def still(p: GelParams) -> np.ndarray:
    return np.zeros((p.rows, p.cols, 2))


def tangential_stiffness(p: GelParams) -> float:
    g = p.youngs_modulus_pa / (2.0 * (1.0 + p.poisson))
    return p.shear_stiffness_scale * g * p.pitch_m**2 / p.thickness_m


def curl(p: GelParams, u: np.ndarray) -> float:
    """sum over markers of (r x u)_z, positions in mm."""
    x, y = coords(p)
    return float(np.sum(x * u[..., 1] - y * u[..., 0]) * 1e3)


# --------------------------------------------------------------------------------------------------


def test_half_space_kernel_matches_the_classic_point_load_results():
    e, nu = 3.0e5, 0.45
    g = e / (2.0 * (1.0 + nu))
    r = 0.002
    # Surface (z -> 0) at (r, 0) and (0, r): Boussinesq and Cerruti in textbook form.
    k = _half_space_response(np.array([r, 0.0]), np.array([0.0, r]), 1e-12, nu, g)
    uz_p = (1 - nu**2) / (np.pi * e * r)
    ur_p = -(1 - 2 * nu) * (1 + nu) / (2 * np.pi * e * r)  # surface pulled in towards the load
    np.testing.assert_allclose(k[2, 2], [uz_p, uz_p], rtol=1e-6)
    np.testing.assert_allclose(k[0, 2], [ur_p, 0.0], rtol=1e-6, atol=1e-18)
    np.testing.assert_allclose(k[1, 2], [0.0, ur_p], rtol=1e-6, atol=1e-18)
    along = (1 + nu) / (np.pi * e * r)  # u_x under Q_x, ahead of the load
    across = (1 + nu) * (1 - nu) / (np.pi * e * r)  # u_x under Q_x, beside it
    np.testing.assert_allclose(k[0, 0], [along, across], rtol=1e-6)
    np.testing.assert_allclose(k[1, 1], [across, along], rtol=1e-6)
    uz_q = (1 + nu) * (1 - 2 * nu) / (2 * np.pi * e * r)  # pressed down ahead of Q_x
    np.testing.assert_allclose(k[2, 0], [uz_q, 0.0], rtol=1e-6, atol=1e-18)
    np.testing.assert_allclose(k[2, 1], [0.0, uz_q], rtol=1e-6, atol=1e-18)
    np.testing.assert_allclose(k[0, 1], 0.0, atol=1e-18)
    # Straight below the load at depth z.
    z = 0.0005
    k = _half_space_response(np.array(0.0), np.array(0.0), z, nu, g)
    np.testing.assert_allclose(k[2, 2], (1 + nu) * (3 - 2 * nu) / (2 * np.pi * e * z), rtol=1e-12)
    np.testing.assert_allclose(k[0, 0], (1 + nu) * (3 - 2 * nu) / (4 * np.pi * e * z), rtol=1e-12)
    # Off-axis at depth: lateral motion under a press, Cerruti coupling and x <-> y symmetry.
    x, y = np.array(0.0012), np.array(-0.0007)
    rho = np.sqrt(x * x + y * y + z * z)
    k = _half_space_response(x, y, z, nu, g)
    kt = _half_space_response(y, x, z, nu, g)
    c = (1 + nu) / (2 * np.pi * e)
    np.testing.assert_allclose(
        k[0, 2], c * x * (z / rho**3 - (1 - 2 * nu) / (rho * (rho + z))), rtol=1e-12
    )
    np.testing.assert_allclose(k[1, 1], kt[0, 0], rtol=1e-12)
    np.testing.assert_allclose(k[2, 1], kt[2, 0], rtol=1e-12)


@pytest.mark.parametrize("method", ["fft", "dense"])
def test_no_load_gives_an_exactly_zero_field(method):
    m = make(method)
    p = m.params
    vel = np.ones((p.rows, p.cols, 2))  # motion without contact must not load the gel
    for _ in range(5):
        u = m.update(np.zeros((p.rows, p.cols)), 0.0, np.zeros(2), vel, DT, None)
        assert u.dtype == np.float32 and u.shape == (p.rows, p.cols, 3)
        assert not u.any()
    assert m.deformation == 0.0 and m.tangential_deformation == 0.0
    assert m.contact_area_fraction == 0.0
    assert not m.pressure.any() and not m.shear.any()


@pytest.mark.parametrize("method", ["fft", "dense"])
def test_press_is_monotonic_centred_and_symmetric(method):
    m = make(method)
    p = m.params
    centre = (p.rows // 2, p.cols // 2)
    peaks = []
    for force in (0.5, 1.0, 2.0, 4.0):
        m.reset(None)
        delta = 4e-4 * force ** (2.0 / 3.0)  # deeper with more force, as for a Hertzian sphere
        u = m.update(sphere_cap(p, 0.006, delta), force, np.zeros(2), still(p), DT, None)
        ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
        peak = float(uz.max())
        assert np.unravel_index(np.argmax(uz), uz.shape) == centre
        tol = 1e-5 * peak
        np.testing.assert_allclose(uz, uz[::-1, :], atol=tol)
        np.testing.assert_allclose(uz, uz[:, ::-1], atol=tol)
        np.testing.assert_allclose(ux, -ux[::-1, :], atol=tol)  # antisymmetric along x
        np.testing.assert_allclose(ux, ux[:, ::-1], atol=tol)
        np.testing.assert_allclose(uy, -uy[:, ::-1], atol=tol)  # antisymmetric along y
        assert np.abs(ux).max() > 100 * tol  # the coupling term is there, not trivially zero
        peaks.append(peak)
    assert np.all(np.diff(peaks) > 0)


def test_pressure_follows_depth_and_sums_to_the_measured_force():
    m = make()
    p = m.params
    depth = sphere_cap(p, 0.006, 8e-4)
    m.update(depth, 3.0, np.zeros(2), still(p), DT, None)
    np.testing.assert_allclose(m.pressure.sum(), 3.0, rtol=1e-12)
    np.testing.assert_allclose(m.pressure, depth * (3.0 / depth.sum()), rtol=1e-12)
    assert m.contact_area_fraction == pytest.approx(np.count_nonzero(depth) / depth.size)
    # No force measured yet for a fresh footprint: the gel's own stiffness E d A / T.
    m.reset(None)
    u = m.update(depth, 0.0, np.zeros(2), still(p), DT, None)
    expected = p.youngs_modulus_pa * depth * p.pitch_m**2 / p.thickness_m
    np.testing.assert_allclose(m.pressure, expected, rtol=1e-12)
    assert u[..., 2].max() > 0.0


@pytest.mark.parametrize("t_meas", [(0.3, -0.2), (-1.0, 1.2), (1.59, 0.0), (2.5, 0.5)])
def test_net_shear_equals_the_measured_force_and_respects_the_cone(t_meas):
    m = make(friction=0.8)
    p = m.params
    force = 2.0
    depth = sphere_cap(p, 0.006, 8e-4)
    rng = np.random.default_rng(0)
    t_meas = np.array(t_meas)
    feasible = np.hypot(*t_meas) < p.friction * force
    for _ in range(10):
        vel = rng.normal(0.0, 0.02, (p.rows, p.cols, 2))  # a scrambled memory, much of it slipping
        m.update(depth, force, t_meas, vel, DT, None)
        s = m.shear
        magnitude = np.hypot(s[..., 0], s[..., 1])
        assert np.all(magnitude <= p.friction * m.pressure * (1 + 1e-12))
        assert not s[depth == 0].any()
        if feasible:
            np.testing.assert_allclose(s.sum(axis=(0, 1)), t_meas, atol=1e-6 * p.friction * force)
        else:  # more than friction can carry: the whole contact slips
            np.testing.assert_allclose(magnitude, p.friction * m.pressure, rtol=1e-9)


@pytest.mark.parametrize("t_meas", [(-1.5, 0.0), (0.0, 1.5), (1.5, 0.3)])
def test_net_force_is_met_when_the_memory_slips_the_other_way(t_meas):
    m = make(friction=0.8)
    p = m.params
    depth = sphere_cap(p, 0.006, 8e-4)
    vel = still(p)
    vel[..., 0] = 0.05
    for _ in range(20):  # gross slip along +x: the memory sits on the cones, pointing +x
        m.update(depth, 2.0, np.array([1.6, 0.0]), vel, DT, None)
    m.update(depth, 2.0, np.array(t_meas), still(p), DT, None)
    np.testing.assert_allclose(m.shear.sum(axis=(0, 1)), t_meas, atol=1e-6 * 1.6)


def test_slide_field_follows_the_slide_grows_then_saturates_at_slip():
    m = make(lag_s=0.02)
    p = m.params
    depth = patch(p, 2)
    contact = depth > 0
    n_contact = int(contact.sum())
    force, speed = 2.0, 0.005
    vel = still(p)
    vel[..., 0] = speed  # the object moves +x over the pad
    k_t = tangential_stiffness(p)
    ux_mean, uy_mean = [], []
    for step in range(1, 91):
        # A friction-limited engine: the net tangential force is the sticking gel's elastic force
        # until it reaches mu N, then the object slides.
        t_meas = np.array([min(n_contact * k_t * speed * step * DT, p.friction * force), 0.0])
        u = m.update(depth, force, t_meas, vel, DT, None)
        ux_mean.append(float(u[..., 0].mean()))
        uy_mean.append(float(u[..., 1].mean()))
        if step == 5:  # still sticking: each taxel carries k_t times the distance slid
            np.testing.assert_allclose(m.shear[contact][:, 0], k_t * speed * step * DT, rtol=1e-9)
    ux_mean, uy_mean = np.array(ux_mean), np.array(uy_mean)
    assert np.all(ux_mean > 0)
    assert np.all(np.abs(uy_mean) < 1e-3 * ux_mean)
    assert np.all(np.diff(ux_mean[:20]) > 0)  # grows while sticking
    tail = ux_mean[60:]
    assert np.ptp(tail) < 1e-4 * tail.mean()  # saturated once slipping
    assert tail.mean() > 2.0 * ux_mean[2]
    # Slipping everywhere: every contact taxel sits on its friction cone, along +x.
    s = m.shear
    np.testing.assert_allclose(s[contact][:, 0], p.friction * m.pressure[contact], rtol=1e-9)
    np.testing.assert_allclose(s[contact][:, 1], 0.0, atol=1e-12)
    # The footprint shrinks: released taxels spring back to zero shear, the rest keep theirs.
    small = patch(p, 1)
    m.update(small, force, np.zeros(2), still(p), DT, None)
    released = contact & (small == 0)
    assert not m.shear[released].any()
    kept = m.shear[small > 0][:, 0]
    # ... and when it grows back, the re-touched taxels start from zero while the others remember.
    m.update(depth, force, np.zeros(2), still(p), DT, None)
    regrown = m.shear[released][:, 0]
    assert np.all(regrown < 0.5 * kept.min())


@pytest.mark.parametrize("method", ["fft", "dense"])
def test_twist_gives_a_curl_whose_sign_follows_omega(method):
    p = GelParams(rows=15, cols=15, pitch_m=0.001, lag_s=0.0)
    x, y = coords(p)
    depth = np.where(x * x + y * y <= 0.004**2, 5e-4, 0.0)
    curls = {}
    for omega in (3.0, -3.0):
        m = ElastomerModel(p, method=method)
        vel = np.stack([-omega * y, omega * x], axis=-1)  # omega z x r
        for _ in range(4):
            u = m.update(depth, 2.0, np.zeros(2), vel, DT, None)
        np.testing.assert_allclose(m.shear.sum(axis=(0, 1)), 0.0, atol=1e-12)
        curls[omega] = curl(p, u)
        # The field is rotational: the curl dwarfs the divergence-like radial sum.
        radial = float(np.sum(x * u[..., 0] + y * u[..., 1]) * 1e3)
        assert abs(curls[omega]) > 10.0 * abs(radial)
    assert curls[3.0] > 0.0 > curls[-3.0]
    assert curls[3.0] == pytest.approx(-curls[-3.0], rel=1e-5)


def test_lag_reaches_63_percent_after_one_time_constant():
    lag, dt = 0.05, 0.005
    slow, fast = make(lag_s=lag), make(lag_s=0.0)
    p = slow.params
    depth = sphere_cap(p, 0.006, 8e-4)
    steady = fast.update(depth, 2.0, np.zeros(2), still(p), dt, None)[..., 2].max()
    for _ in range(round(lag / dt)):
        u = slow.update(depth, 2.0, np.zeros(2), still(p), dt, None)
    assert u[..., 2].max() / steady == pytest.approx(1.0 - math.exp(-1.0), abs=1e-5)
    # ... and decays with the same time constant once the contact is gone.
    for _ in range(round(lag / dt)):
        u = slow.update(np.zeros_like(depth), 0.0, np.zeros(2), still(p), dt, None)
    assert slow.shear.max() == 0.0
    ratio = u[..., 2].max() / steady
    assert ratio == pytest.approx((1.0 - math.exp(-1.0)) * math.exp(-1.0), abs=1e-5)


def test_deformation_scalar_scales_with_load():
    m = make()
    p = m.params
    depth = sphere_cap(p, 0.006, 8e-4)
    m.update(np.zeros_like(depth), 0.0, np.zeros(2), still(p), DT, None)
    assert m.deformation == 0.0
    values = []
    for force in (1.0, 2.0, 4.0):
        m.reset(None)
        u = m.update(depth, force, np.zeros(2), still(p), DT, None).astype(np.float64)
        expected = max(
            np.hypot(u[..., 0], u[..., 1]).max() / p.shear_limit_mm,
            u[..., 2].max() / p.normal_limit_mm,
        )
        assert m.deformation == pytest.approx(expected, rel=1e-5)
        values.append(m.deformation)
    assert values[1] == pytest.approx(2.0 * values[0], rel=1e-9)  # linear elasticity
    assert values[2] == pytest.approx(4.0 * values[0], rel=1e-9)
    tangential = []
    for shear_force in (0.0, 0.5, 1.0):
        m.reset(None)
        m.update(depth, 2.0, np.array([shear_force, 0.0]), still(p), DT, None)
        tangential.append(m.tangential_deformation)
    assert np.all(np.diff(tangential) > 0)


def test_uniform_loads_reproduce_the_thin_layer_limits():
    t, h = 0.001, 0.00025
    p = GelParams(rows=61, cols=61, pitch_m=0.00025, thickness_m=t, marker_depth_m=h, lag_s=0.0)
    m = ElastomerModel(p)
    e, nu = p.youngs_modulus_pa, p.poisson
    g = e / (2.0 * (1.0 + nu))
    area = (p.rows * p.pitch_m) * (p.cols * p.pitch_m)
    depth = np.full((p.rows, p.cols), 1e-4)
    force, shear = 2.0, 0.5
    u = m.update(depth, force, np.array([shear, 0.0]), still(p), DT, None).astype(np.float64)
    c = (p.rows // 2, p.cols // 2)
    confined = (force / area) * (t - h) * (1 + nu) * (1 - 2 * nu) / (e * (1 - nu))
    simple_shear = (shear / area) * (t - h) / g
    assert u[c][2] * 1e-3 == pytest.approx(confined, rel=0.02)
    assert u[c][0] * 1e-3 == pytest.approx(simple_shear, rel=0.02)


def test_fft_and_dense_superposition_agree():
    fields = []
    for method in ("fft", "dense"):
        m = make(method, rows=12, cols=9)
        p = m.params
        rng = np.random.default_rng(1)
        depth = np.where(rng.random((p.rows, p.cols)) < 0.4, rng.uniform(0, 1e-3, (12, 9)), 0.0)
        for _ in range(3):
            vel = rng.normal(0, 0.01, (p.rows, p.cols, 2))
            u = m.update(depth, 1.5, np.array([0.2, 0.1]), vel, DT, None)
        fields.append(u)
    scale = np.abs(fields[1]).max()
    np.testing.assert_allclose(fields[0], fields[1], atol=1e-5 * scale)


def test_noise_and_dropout_are_deterministic_and_leave_the_physics_alone():
    kw = {"noise_mm": 0.01, "dropout": 0.1, "lag_s": 0.02}

    def run(reset_seed: int, noise_seed: int | None):
        m = make(**kw)
        p = m.params
        depth = sphere_cap(p, 0.006, 8e-4)
        m.reset(np.random.default_rng(reset_seed))
        rng = None if noise_seed is None else np.random.default_rng(noise_seed)
        outs = [m.update(depth, 2.0, np.array([0.3, 0.0]), still(p), DT, rng) for _ in range(4)]
        return np.stack(outs), m.deformation

    a, def_a = run(3, 5)
    b, def_b = run(3, 5)
    c, _ = run(3, 6)
    clean, def_clean = run(3, None)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert def_a == def_b == def_clean  # damage is judged on the noiseless field
    lost = np.all(a == 0.0, axis=-1)
    assert 0.05 < lost.mean() < 0.15
    residual = (a - clean)[~lost]
    assert residual.std() == pytest.approx(kw["noise_mm"], rel=0.1)


def test_reset_jitter_is_small_reproducible_and_clears_the_state():
    m = make()
    p = m.params
    depth = sphere_cap(p, 0.006, 8e-4)
    args = (depth, 2.0, np.array([0.5, 0.2]), still(p), DT, None)
    nominal = m.update(*args)
    m.reset(np.random.default_rng(5))
    scale, rotation = m.pitch_scale, m.rotation_rad
    assert scale != 1.0 and abs(scale - 1.0) <= p.pitch_jitter
    assert 0.2 < abs(rotation) / math.radians(p.rotation_jitter_deg) <= 1.0
    jittered = m.update(*args)
    assert not np.array_equal(jittered, nominal)
    # The camera reads displacement in its own rotated axes: vectors turn by -rotation.
    c = (p.rows // 2, p.cols // 2)
    angle = math.atan2(jittered[c][1], jittered[c][0]) - math.atan2(nominal[c][1], nominal[c][0])
    assert angle == pytest.approx(-rotation, abs=1e-4)
    np.testing.assert_allclose(jittered, nominal, atol=0.03 * np.abs(nominal).max())
    m.reset(np.random.default_rng(5))
    assert (m.pitch_scale, m.rotation_rad) == (scale, rotation)
    np.testing.assert_array_equal(m.update(*args), jittered)
    # A reset forgets the memory and the lag: an unloaded update right after it reads zero.
    m.reset(None)
    assert not m.update(np.zeros_like(depth), 0.0, np.zeros(2), still(p), DT, None).any()
    np.testing.assert_array_equal(m.update(*args), nominal)


def test_invalid_inputs_are_rejected():
    with pytest.raises(ValueError):
        GelParams(rows=4, cols=4, pitch_m=0.001, poisson=0.5)
    with pytest.raises(ValueError):
        GelParams(rows=4, cols=4, pitch_m=0.001, marker_depth_m=0.004)
    m = make()
    p = m.params
    with pytest.raises(ValueError):
        m.update(np.zeros((p.cols, p.rows)), 0.0, np.zeros(2), still(p), DT, None)


@pytest.mark.parametrize("method", ["fft", "dense"])
def test_a_bank_of_pads_equals_the_pads_alone(method):
    """Pads updated together in a GelBank give each pad's own single-pad result, also when one pad
    is unloaded and when the other slips (the net-force refinement runs per pad)."""
    m0, m1 = make(method), make(method)
    p = m0.params
    bank = GelBank(p, 2, method=method)
    for m in (m0, m1):
        m.reset(None)
    bank.reset(None)
    k = tangential_stiffness(p)
    depth = sphere_cap(p, 0.006, 8e-4)
    slide = still(p)
    slide[..., 0] = 0.3 / (k * DT)  # far past the friction cone: the pad slips
    for step in range(6):
        loaded = step % 3 != 2
        d1 = depth if loaded else np.zeros_like(depth)
        forces = (2.0, 1.5 if loaded else 0.0)
        t0, t1 = np.array([0.4, -0.1]), np.array([1.0, 0.0]) if loaded else np.zeros(2)
        want = [
            m0.update(depth, forces[0], t0, still(p), DT, None),
            m1.update(d1, forces[1], t1, slide, DT, None),
        ]
        got = bank.update(
            np.stack([depth, d1]), forces, np.stack([t0, t1]), np.stack([still(p), slide]), DT, None
        )
        for i in range(2):
            np.testing.assert_allclose(got[i], want[i], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(bank.deformation, [m0.deformation, m1.deformation], rtol=1e-5)
