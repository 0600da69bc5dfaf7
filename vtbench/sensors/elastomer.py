"""Elastomer model of an optical tactile sensor's gel (GelSight / Xense style), in pure numpy.

The physics engine tells us, per taxel, how deep the touching object penetrates the pad and how fast
it moves over it, plus the net normal and tangential force on the pad. A real visuo-tactile sensor
does not report any of that directly: a camera tracks markers printed inside a soft silicone layer
and reports their 3-D displacement. This module turns the engine's contact quantities into that
marker field.

Pipeline of one :meth:`ElastomerModel.update`:

1. **Pressure.** The normal load per taxel is proportional to the penetration depth and scaled so
   the loads add up to the measured normal force (taxels carry the force of their lattice cell).
2. **Stick-slip memory.** Each loaded taxel holds a shear traction that grows with the object's
   relative motion (elastic sticking) and is capped by the friction cone (slip). The memory carries
   the spatial pattern of the shear, e.g. the curl under a twist whose net force is zero; a
   correction then makes the net shear equal to the tangential force the engine measured.
3. **Markers.** Linear elasticity: the displacement of every marker is the superposition of the
   Boussinesq (normal load) and Cerruti (tangential load) half-space responses of all loaded taxels,
   evaluated at the marker depth and attenuated for the thin, bonded gel layer. On the fixed lattice
   that superposition is a 2-D convolution, done with precomputed kernel spectra and real FFTs.
4. **Viscoelastic lag** (first-order low-pass), then **tracking noise** and **dropout**.

Conventions: pad frame x along the finger (marker rows), y across it (marker columns), z into the
gel. Forces in newtons, lengths in metres, except the returned field, which is in millimetres like
the real sensors' output. Taxels and markers share one lattice; element ``[i, j]`` sits at
``((i - (rows - 1) / 2) * pitch, (j - (cols - 1) / 2) * pitch)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:  # scipy's pocketfft binding has less per-call overhead than numpy's on these small grids
    from scipy import fft as _fft
except ImportError:  # pragma: no cover - numpy's transforms give the same result
    from numpy import fft as _fft

__all__ = ["ElastomerModel", "GelParams"]

_M_TO_MM = 1.0e3
_TINY = 1.0e-30


@dataclass(frozen=True)
class GelParams:
    """Geometry, mechanics and read-out imperfections of one sensor gel.

    ``pitch_jitter`` and ``rotation_jitter_deg`` bound the per-episode randomisation drawn by
    :meth:`ElastomerModel.reset` (uniform in ``[-bound, bound]``): the marker lattice of a real unit
    is never exactly the nominal one, and a policy should not rely on it being so.
    """

    rows: int  # marker rows (along the finger, pad x axis)
    cols: int  # marker columns (across the finger, pad y axis)
    pitch_m: float  # marker / taxel spacing in metres (taxels sit on the marker lattice)
    youngs_modulus_pa: float = 3.0e5
    poisson: float = 0.45
    thickness_m: float = 0.003  # gel layer bonded to a rigid backing
    marker_depth_m: float = 0.0005  # markers sit this far below the surface
    lag_s: float = 0.02  # first-order viscoelastic lag time constant
    friction: float = 1.0  # gel-object friction coefficient mu used for the slip cap
    shear_stiffness_scale: float = 1.0  # calibration factor on the G*A/T tangential stiffness
    noise_mm: float = 0.005  # per-marker tracking noise std
    dropout: float = 0.0  # probability that a marker reads 0 (lost tracking) per update
    shear_limit_mm: float = 1.0  # |u_xy| giving normalised tangential deformation 1.0
    normal_limit_mm: float = 1.5  # u_z giving normalised normal deformation 1.0
    pitch_jitter: float = 0.01  # per-episode relative marker pitch error bound
    rotation_jitter_deg: float = 0.5  # per-episode marker lattice rotation bound

    def __post_init__(self) -> None:
        checks = {
            "rows >= 1": self.rows >= 1,
            "cols >= 1": self.cols >= 1,
            "pitch_m > 0": self.pitch_m > 0,
            "youngs_modulus_pa > 0": self.youngs_modulus_pa > 0,
            "0 <= poisson < 0.5": 0.0 <= self.poisson < 0.5,
            "0 < marker_depth_m < thickness_m": 0.0 < self.marker_depth_m < self.thickness_m,
            "lag_s >= 0": self.lag_s >= 0,
            "friction >= 0": self.friction >= 0,
            "shear_stiffness_scale >= 0": self.shear_stiffness_scale >= 0,
            "noise_mm >= 0": self.noise_mm >= 0,
            "0 <= dropout <= 1": 0.0 <= self.dropout <= 1.0,
            "shear_limit_mm > 0": self.shear_limit_mm > 0,
            "normal_limit_mm > 0": self.normal_limit_mm > 0,
            "0 <= pitch_jitter < 0.5": 0.0 <= self.pitch_jitter < 0.5,
            "rotation_jitter_deg >= 0": self.rotation_jitter_deg >= 0,
        }
        failed = [name for name, ok in checks.items() if not ok]
        if failed:
            raise ValueError(f"invalid GelParams: {', '.join(failed)} violated")

    @property
    def shear_modulus_pa(self) -> float:
        """G = E / (2 (1 + nu))."""
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson))

    @property
    def taxel_area_m2(self) -> float:
        """Area A = pitch^2 of the lattice cell one taxel stands for."""
        return self.pitch_m * self.pitch_m

    @property
    def tangential_stiffness(self) -> float:
        """Sticking stiffness k_t (N/m) of one taxel's gel column: scale * G * A / T.

        A column of cross-section A and height T sheared by a surface offset delta carries the force
        G * A * delta / T (simple shear), so a sticking object that moved delta over the pad has
        loaded the taxel with k_t * delta.
        """
        return (
            self.shear_stiffness_scale
            * self.shear_modulus_pa
            * self.taxel_area_m2
            / self.thickness_m
        )


# --------------------------------------------------------------------------------------------------
# Half-space kernels and the thin-layer attenuation


def _half_space_response(x: np.ndarray, y: np.ndarray, z: float, nu: float, g: float) -> np.ndarray:
    """Displacement (m) at (x, y, z) of a half-space under unit surface point loads at the origin.

    Returns an array ``K[disp, load, ...]`` with disp in (u_x, u_y, u_z) and load in (Q_x, Q_y, P):
    Cerruti's solution for the tangential loads Q_x, Q_y and Boussinesq's for the normal load P
    (z into the solid, as in the gel). The marker depth z > 0 keeps every term finite at r = 0.
    """
    c = 1.0 / (4.0 * math.pi * g)
    a = 1.0 - 2.0 * nu
    rho = np.sqrt(x * x + y * y + z * z)
    rz = rho + z
    inv_rho = 1.0 / rho
    inv_r3 = inv_rho**3
    inv_rrz = 1.0 / (rho * rz)  # 1 / (rho (rho + z))
    inv_rrz2 = inv_rrz / rz  # 1 / (rho (rho + z)^2)
    k = np.empty((3, 3, *np.shape(x)))
    # Normal load P (Boussinesq).
    k[0, 2] = c * x * (z * inv_r3 - a * inv_rrz)
    k[1, 2] = c * y * (z * inv_r3 - a * inv_rrz)
    k[2, 2] = c * (z * z * inv_r3 + 2.0 * (1.0 - nu) * inv_rho)
    # Tangential load Q_x (Cerruti) and, by the x <-> y symmetry, Q_y.
    k[0, 0] = c * (inv_rho + x * x * inv_r3 + a * (1.0 / rz - x * x * inv_rrz2))
    k[1, 1] = c * (inv_rho + y * y * inv_r3 + a * (1.0 / rz - y * y * inv_rrz2))
    k[0, 1] = k[1, 0] = c * x * y * (inv_r3 - a * inv_rrz2)
    k[2, 0] = c * x * (z * inv_r3 + a * inv_rrz)
    k[2, 1] = c * y * (z * inv_r3 + a * inv_rrz)
    return k


def _radial_profiles(r: np.ndarray, z: float, nu: float, g: float) -> tuple[np.ndarray, np.ndarray]:
    """Azimuthal means of the kernels a uniform load excites: Cerruti u_x(Q_x), Boussinesq u_z(P).

    Under a laterally uniform load only the even components survive the superposition; averaging
    x^2 over the azimuth gives r^2 / 2.
    """
    c = 1.0 / (4.0 * math.pi * g)
    a = 1.0 - 2.0 * nu
    rho = np.sqrt(r * r + z * z)
    rz = rho + z
    half_r2 = 0.5 * r * r
    g_xx = c * (1.0 / rho + half_r2 / rho**3 + a * (1.0 / rz - half_r2 / (rho * rz * rz)))
    g_zz = c * (z * z / rho**3 + 2.0 * (1.0 - nu) / rho)
    return g_xx, g_zz


def _attenuation(r: np.ndarray, thickness: float, beta: float) -> np.ndarray:
    """Thin-layer factor f(r) = (1 - beta r / T) exp(-r / T) multiplying the half-space kernel.

    Why: the gel is a layer of thickness T bonded to a rigid backing, not a half-space. Close to a
    load (r << T) the backing is far away and the half-space solution holds, so f(0) = 1 keeps the
    near field. Farther than about T the backing carries the load and the half-space's slow 1/r tail
    is wrong, so f decays on the scale of T. The linear term sets the far-field integral: beta is
    solved per load type (see :func:`_attenuation_betas`) so that a laterally uniform load
    reproduces the exact thin-layer limit. For a nearly incompressible gel under pressure this gives
    beta ~ 0.8, i.e. a shallow negative lobe around r ~ 2 T: the material squeezed out from under a
    local press bulges up around it, as in real gels, while uniform pressure barely compresses the
    confined layer.
    """
    u = r / thickness
    return (1.0 - beta * u) * np.exp(-u)


def _attenuation_betas(p: GelParams) -> tuple[float, float]:
    """beta of the tangential and of the normal load kernels, from the thin-layer limits.

    Targets at the marker depth h of a layer of thickness T bonded to a rigid backing, loaded by a
    laterally uniform traction (infinite extent, so every section deforms alike):

    * uniform shear tau: simple shear, u_x(h) = tau (T - h) / G;
    * uniform pressure p: confined (uniaxial-strain) compression,
      u_z(h) = p (T - h) (1 + nu)(1 - 2 nu) / (E (1 - nu)).

    The surface (h = 0) reads p T (1 + nu)(1 - 2 nu) / (E (1 - nu)); markers sit at depth h, where
    the strain has acted over T - h only. The superposition of a uniform load is the integral over
    the plane of the attenuated kernel, I(beta) = I0 - beta I1 with I_k = int 2 pi r g(r) (r/T)^k
    exp(-r/T) dr, which is linear in beta. The integrals are done by Gauss-Legendre quadrature on
    geometric panels (the integrand varies on the scale h near r = 0 and on the scale T far away).
    The cell-averaged lattice kernels built from the same f reproduce this continuum integral to a
    fraction of a percent.
    """
    e, nu, t, h = p.youngs_modulus_pa, p.poisson, p.thickness_m, p.marker_depth_m
    g = p.shear_modulus_pa
    nodes, weights = np.polynomial.legendre.leggauss(16)
    edges = np.concatenate([[0.0], np.geomspace(h / 16.0, 60.0 * t, 64)])
    lo, hi = edges[:-1, None], edges[1:, None]
    r = (0.5 * (hi - lo) * nodes + 0.5 * (hi + lo)).ravel()
    w = (0.5 * (hi - lo) * weights).ravel() * 2.0 * math.pi * r * np.exp(-r / t)
    g_xx, g_zz = _radial_profiles(r, h, nu, g)
    target_t = (t - h) / g
    target_n = (t - h) * (1.0 + nu) * (1.0 - 2.0 * nu) / (e * (1.0 - nu))
    betas = []
    for prof, target in ((g_xx, target_t), (g_zz, target_n)):
        i0 = float(np.sum(w * prof))
        i1 = float(np.sum(w * prof * r / t))
        betas.append((i0 - target) / i1)
    return betas[0], betas[1]


def _lattice_kernels(
    p: GelParams, pitch: float, beta_t: float, beta_n: float, n_sub: int
) -> np.ndarray:
    """Marker response (mm per N) to a unit load on one taxel, for every marker-taxel offset.

    Returns ``K[disp, load, a, b]`` of shape (3, 3, 2 rows - 1, 2 cols - 1), index (a, b) holding
    the offset (a - rows + 1, b - cols + 1) pitches from the loaded taxel to the marker.

    A taxel's load is spread uniformly over its lattice cell, not applied at a point: the kernel is
    the attenuated point response averaged over an n_sub x n_sub grid of points in the cell. With a
    coarse lattice (pitch >> marker depth, e.g. a 2 mm GelSight Mini pitch over markers 0.5 mm deep)
    a point load would make the marker under a loaded taxel read several times its neighbours; the
    cell average is the response to the traction the taxel actually stands for.
    """
    ia = np.arange(-(p.rows - 1), p.rows) * pitch
    ib = np.arange(-(p.cols - 1), p.cols) * pitch
    dx, dy = np.meshgrid(ia, ib, indexing="ij")
    sub = ((np.arange(n_sub) + 0.5) / n_sub - 0.5) * pitch
    sx, sy = np.meshgrid(sub, sub, indexing="ij")
    x = dx[..., None] - sx.ravel()
    y = dy[..., None] - sy.ravel()
    k = _half_space_response(x, y, p.marker_depth_m, p.poisson, p.shear_modulus_pa)
    r = np.sqrt(x * x + y * y)
    k[:, :2] *= _attenuation(r, p.thickness_m, beta_t)
    k[:, 2] *= _attenuation(r, p.thickness_m, beta_n)
    return k.mean(axis=-1) * _M_TO_MM


def _fast_len(n: int, even: bool) -> int:
    """Smallest m >= n with no prime factor above 5 (and even if asked): quick FFT lengths."""
    m = max(n, 1)
    while True:
        if not (even and m % 2):
            q = m
            for f in (2, 3, 5):
                while q % f == 0:
                    q //= f
            if q == 1:
                return m
        m += 1


# --------------------------------------------------------------------------------------------------
# The model

# Grids up to this many taxels superpose with one dense (3n x 3n) matrix-vector product, larger ones
# with FFTs: on one core the dense product of a 9 x 7 GelSight Mini grid costs a few microseconds,
# while two batched 2-D FFTs cost tens whatever the size; around 16 x 16 taxels the two cross over.
_DENSE_MAX_TAXELS = 256
# Net-force correction (see _share_net_force): Newton iterations and tolerance (fraction of mu N).
_NEWTON_ITERATIONS = 8
_NET_FORCE_TOL = 1e-6
# The superposition runs in single precision: the kernels are smooth and the result is published as
# float32, so doubling the precision would only double the cost.
_CONV_DTYPE = np.float32


class GelBank:
    """The gels of ``count`` identical pads, simulated together: contact quantities in, marker
    displacement fields (mm) out.

    Every array carries a leading pad axis; each pad has its own lattice jitter, stick-slip memory
    and lag state. Both fingertips of a gripper are one bank, so each numpy operation and each FFT
    call of a control step serves both pads at once (the per-call overhead, not the arithmetic,
    dominates on 35 x 20 grids). :class:`ElastomerModel` is the single-pad interface.

    Construct once (the kernels and their spectra are computed here), call :meth:`reset` at the
    start of every episode and :meth:`update` once per control step.

    ``method`` picks how the superposition is evaluated: ``"fft"`` (convolution through precomputed
    kernel spectra), ``"dense"`` (one matrix product with the same kernels laid out per marker-taxel
    pair) or ``"auto"`` (dense for grids up to 256 taxels). Both give the same field to float32
    round-off.
    """

    def __init__(self, params: GelParams, count: int, *, method: str = "auto"):
        p = params
        if method not in ("auto", "fft", "dense"):
            raise ValueError(f"method must be 'auto', 'fft' or 'dense', got {method!r}")
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count}")
        if method == "auto":
            method = "dense" if p.rows * p.cols <= _DENSE_MAX_TAXELS else "fft"
        self.params = p
        self.method = method
        self.count = int(count)
        self._shape = (p.rows, p.cols)
        self._area = p.taxel_area_m2
        self._k_t = p.tangential_stiffness
        self._mu = p.friction
        self._fallback_stiffness = p.youngs_modulus_pa * self._area / p.thickness_m
        # Circular convolution on an FFT grid of at least (2 rows - 1, 2 cols - 1) keeps every
        # marker-taxel offset distinct, so the wrap-around never aliases.
        self._fft_shape = (_fast_len(2 * p.rows - 1, False), _fast_len(2 * p.cols - 1, True))
        self._beta_t, self._beta_n = _attenuation_betas(p)
        # Sub-cell quadrature points at most h / 2 apart (see _lattice_kernels).
        self._n_sub = int(min(16, max(1, math.ceil(2.0 * p.pitch_m / p.marker_depth_m))))
        self._loads = np.zeros((count, 3, p.rows, p.cols), _CONV_DTYPE)  # (Q_x, Q_y, P) planes
        rows, cols = self._shape
        m, n = self._fft_shape
        if method == "dense":
            self._dense = np.zeros((count, 3 * rows * cols, 3 * rows * cols), _CONV_DTYPE)
        else:
            self._spectra = np.zeros((count, 3, 3, m, n // 2 + 1), np.complex64)
        self._pitch_scale = np.ones(count)
        self._rotation = np.zeros(count)
        for pad in range(count):
            self._build_kernels(pad, 1.0, 0.0)
        self._clear_state()

    # ---------------------------------------------------------------------------------------------
    # setup

    def _build_kernels(self, pad: int, pitch_scale: float, rotation: float) -> None:
        """Kernels of ``pad`` for a marker lattice of pitch ``pitch * pitch_scale`` rotated by
        ``rotation``.

        The rotation is folded into the kernels: the camera reports displacement in the axes of its
        (rotated) marker lattice, i.e. the pad-frame xy vector turned by -rotation. That is linear
        in the loads, so it costs nothing per update.
        """
        p = self.params
        k = _lattice_kernels(p, p.pitch_m * pitch_scale, self._beta_t, self._beta_n, self._n_sub)
        if rotation != 0.0:
            cos, sin = math.cos(rotation), math.sin(rotation)
            kx, ky = k[0].copy(), k[1].copy()
            k[0] = cos * kx + sin * ky
            k[1] = -sin * kx + cos * ky
        rows, cols = self._shape
        if self.method == "dense":
            # D[(d, i, j), (l, a, b)] = K[d, l, i - a + rows - 1, j - b + cols - 1]
            ia = np.arange(rows)[:, None, None, None] - np.arange(rows)[None, None, :, None]
            jb = np.arange(cols)[None, :, None, None] - np.arange(cols)[None, None, None, :]
            dense = k[:, :, ia + rows - 1, jb + cols - 1]  # (3, 3, rows, cols, rows, cols)
            n = rows * cols
            self._dense[pad] = dense.reshape(3, 3, n, n).transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)
        else:
            m, n = self._fft_shape
            wrapped = np.zeros((3, 3, m, n))
            # Offset (da, db) goes to index (da mod m, db mod n).
            ra = np.arange(-(rows - 1), rows) % m
            rb = np.arange(-(cols - 1), cols) % n
            wrapped[:, :, ra[:, None], rb[None, :]] = k
            self._spectra[pad] = np.fft.rfft2(wrapped)
        self._pitch_scale[pad] = pitch_scale
        self._rotation[pad] = rotation

    def _clear_state(self) -> None:
        shape = (self.count, *self._shape)
        # Stick-slip memory (N per taxel) as complex Q_x + i Q_y: magnitudes, caps and net sums are
        # then one array operation each.
        self._shear = np.zeros(shape, np.complex128)
        self._pressure = np.zeros(shape)
        self._u = np.zeros((self.count, 3, *self._shape))  # lagged noiseless field (mm), planar
        self._deformation = np.zeros(self.count)
        self._tangential_deformation = np.zeros(self.count)
        self._contact_fraction = np.zeros(self.count)

    def reset(self, rng: np.random.Generator | None) -> None:
        """Starts an episode: clears the stick-slip memory and the lag, redraws the lattice jitter.

        With a generator, each pad's marker pitch is scaled by 1 + U(-pitch_jitter, pitch_jitter)
        and its lattice rotated by U(-rotation_jitter_deg, rotation_jitter_deg) about the pad normal
        (two draws per pad, pad by pad, so an episode is reproducible from the generator's state).
        ``None`` restores the nominal lattice. The pitch scale stretches the kernel lattice about
        its centre (taxel cells included; loads stay mapped index to index), so the kernels are
        rebuilt here, once per episode: a few milliseconds per pad for a 35 x 20 grid.
        """
        p = self.params
        for pad in range(self.count):
            if rng is None:
                scale, rotation = 1.0, 0.0
            else:
                scale = 1.0 + p.pitch_jitter * float(rng.uniform(-1.0, 1.0))
                rotation = math.radians(p.rotation_jitter_deg) * float(rng.uniform(-1.0, 1.0))
            if scale != self._pitch_scale[pad] or rotation != self._rotation[pad]:
                self._build_kernels(pad, scale, rotation)
        self._clear_state()

    # ---------------------------------------------------------------------------------------------
    # per step

    def update(
        self,
        depth: np.ndarray,
        normal_force: np.ndarray,
        tangential_force: np.ndarray,
        rel_velocity: np.ndarray,
        dt: float,
        rng: np.random.Generator | None,
    ) -> np.ndarray:
        """Advances the gels by ``dt``; returns the marker fields, float32 (count, rows, cols, 3) mm.

        Args:
            depth: (count, rows, cols) penetration depth (m, >= 0; negative values are read as 0).
            normal_force: (count,) total normal force on each pad (N, >= 0) from the engine.
            tangential_force: (count, 2) net tangential force on each gel surface, pad (x, y) (N).
            rel_velocity: (count, rows, cols, 2) velocity of the object relative to the pad (m/s).
            dt: seconds since the previous update.
            rng: noise source; None gives the noiseless fields.

        Components: x, y shear and z normal displacement, z positive into the gel.
        """
        shape = (self.count, *self._shape)
        depth = np.asarray(depth, dtype=np.float64)
        rel_velocity = np.asarray(rel_velocity, dtype=np.float64)
        normal_force = np.asarray(normal_force, dtype=np.float64).reshape(-1)
        tangential_force = np.asarray(tangential_force, dtype=np.float64)
        if (
            depth.shape != shape
            or rel_velocity.shape != (*shape, 2)
            or normal_force.shape != (self.count,)
            or tangential_force.shape != (self.count, 2)
        ):
            raise ValueError(
                f"expected depth {shape}, normal_force ({self.count},), tangential_force "
                f"({self.count}, 2) and rel_velocity {(*shape, 2)}, got {depth.shape}, "
                f"{normal_force.shape}, {tangential_force.shape} and {rel_velocity.shape}"
            )
        if not dt >= 0.0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        depth = np.maximum(depth, 0.0)
        n_contact = np.count_nonzero(depth, axis=(1, 2))
        self._contact_fraction = n_contact / (shape[1] * shape[2])
        loaded = n_contact > 0
        u = self._u

        if not loaded.any():
            # Nothing touches: no load, the gels spring back (through the lag).
            self._shear[:] = 0.0
            self._pressure.fill(0.0)
            if u.any():
                u *= self._decay(dt)
        else:
            # An unloaded pad in the batch has zero pressure, hence zero shear and a zero target,
            # and its field decays through the same lag.
            pressure = self._pressure_field(depth, normal_force)
            self._stick_slip(pressure, tangential_force, rel_velocity, dt, loaded)
            self._pressure = pressure
            target = self._superpose(self._shear, pressure)
            # Viscoelastic lag: first-order low-pass toward the instantaneous elastic field.
            target -= u
            target *= 1.0 - self._decay(dt)
            u += target

        u_xy2 = u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1]
        self._tangential_deformation = np.sqrt(u_xy2.max(axis=(1, 2))) / self.params.shear_limit_mm
        self._deformation = np.maximum(
            self._tangential_deformation, u[:, 2].max(axis=(1, 2)) / self.params.normal_limit_mm
        )

        # Read-out imperfections; the physics state above stays noiseless.
        out = np.empty((*shape, 3), np.float32)
        if rng is not None and self.params.noise_mm > 0.0:
            noise = rng.standard_normal(out.shape, dtype=np.float32)
            noise *= np.float32(self.params.noise_mm)
            np.add(u.transpose(0, 2, 3, 1), noise, out=out, casting="same_kind")
        else:
            out[...] = u.transpose(0, 2, 3, 1)
        if rng is not None and self.params.dropout > 0.0:
            out[rng.random(shape) < self.params.dropout] = 0.0
        return out

    def _pressure_field(self, depth: np.ndarray, normal_force: np.ndarray) -> np.ndarray:
        """Normal load per taxel (N): proportional to depth, summing to the measured normal force.

        Linear in depth, as for a Winkler bed of gel columns, which is what a thin bonded layer
        under a blunt indenter approaches; the engine's force sets the scale so the tactile field
        and the dynamics agree. A contact the engine has not loaded yet (normal_force == 0 with
        depth > 0, which happens for a frame) falls back to the gel's own column stiffness p_i = E
        d_i A / T, so the field stays physical rather than vanishing.
        """
        total_depth = depth.sum(axis=(1, 2))
        scale = np.where(
            normal_force > 0.0,
            normal_force / np.maximum(total_depth, _TINY),
            self._fallback_stiffness,
        )
        return depth * scale[:, None, None]

    def _stick_slip(
        self,
        pressure: np.ndarray,
        tangential_force: np.ndarray,
        rel_velocity: np.ndarray,
        dt: float,
        loaded: np.ndarray,
    ) -> None:
        """Advances the per-taxel shear memory (complex (count, rows, cols), N) in place.

        * Stick: a taxel in contact is dragged along by the object, so its shear grows elastically
          with the relative displacement, s += k_t v dt (k_t = G A / T times the calibration scale).
        * Slip: the traction cannot leave the friction cone; where |s| > mu p the taxel slips and s
          is projected back onto |s| = mu p. The cap grows and shrinks with the local pressure.
        * Release: taxels out of contact carry no traction (p = 0 there, so the cap zeroes them).
        * Consistency: the memory keeps the spatial pattern, the engine measures the total. The
          missing net force T_meas - sum(s) is shared among the loaded taxels in proportion to their
          pressure, then the cone is enforced again (:func:`_share_net_force`; where that re-capping
          clips taxels, the shared amount is refined so the capped net still matches).
        """
        s = self._shear
        kdt = self._k_t * dt
        s.real += kdt * rel_velocity[..., 0]
        s.imag += kdt * rel_velocity[..., 1]
        limit = self._mu * pressure
        _cap(s, limit)
        t_meas = tangential_force[:, 0] + 1j * tangential_force[:, 1]
        _share_net_force(s, pressure, limit, t_meas, loaded)

    def _superpose(self, shear: np.ndarray, pressure: np.ndarray) -> np.ndarray:
        """Instantaneous marker fields (count, 3, rows, cols), mm: every loaded taxel's response.

        The kernels are translation-invariant on the fixed lattice, so the superposition is a 2-D
        convolution. FFT path: the transforms are split per axis so that only the nonzero rows of
        the zero-padded loads are transformed on the way in and only the marker rows on the way out.
        Dense path (small grids): one (3n x 3n) matrix-vector product per pad with the same kernels.
        """
        rows, cols = self._shape
        loads = self._loads
        loads[:, 0] = shear.real
        loads[:, 1] = shear.imag
        loads[:, 2] = pressure
        if self.method == "dense":
            flat = loads.reshape(self.count, -1, 1)
            field = np.matmul(self._dense, flat).reshape(self.count, 3, rows, cols)
        else:
            m, n = self._fft_shape
            lhat = _fft.fft(_fft.rfft(loads, n=n, axis=-1), n=m, axis=-2)  # (count, 3, m, n')
            k = self._spectra  # (count, disp, load, m, n')
            uhat = k[:, :, 0] * lhat[:, None, 0]
            uhat += k[:, :, 1] * lhat[:, None, 1]
            uhat += k[:, :, 2] * lhat[:, None, 2]
            field = _fft.irfft(_fft.ifft(uhat, axis=-2)[..., :rows, :], n=n, axis=-1)[..., :cols]
        return field

    def _decay(self, dt: float) -> float:
        """exp(-dt / lag_s): the part of the previous field a first-order lag keeps after dt."""
        lag = self.params.lag_s
        return math.exp(-dt / lag) if lag > 0.0 else 0.0

    # ---------------------------------------------------------------------------------------------
    # read-outs of the last update, one entry per pad

    @property
    def deformation(self) -> np.ndarray:
        """max(max |u_xy| / shear_limit_mm, max u_z / normal_limit_mm) of the noiseless field."""
        return self._deformation.copy()

    @property
    def tangential_deformation(self) -> np.ndarray:
        """max |u_xy| / shear_limit_mm of the noiseless lagged field."""
        return self._tangential_deformation.copy()

    @property
    def contact_area_fraction(self) -> np.ndarray:
        """Fraction of taxels with depth > 0 at the last update."""
        return np.array(self._contact_fraction, dtype=float)

    @property
    def pressure(self) -> np.ndarray:
        """(count, rows, cols) normal load per taxel (N) of the last update."""
        return self._pressure.copy()

    @property
    def shear(self) -> np.ndarray:
        """(count, rows, cols, 2) shear traction load per taxel (N) of the last update."""
        return np.stack([self._shear.real, self._shear.imag], axis=-1)

    @property
    def pitch_scale(self) -> np.ndarray:
        """Marker pitch factor drawn by the last reset (1.0 = nominal)."""
        return self._pitch_scale.copy()

    @property
    def rotation_rad(self) -> np.ndarray:
        """Marker lattice rotation drawn by the last reset (rad).

        The returned xy displacements are the pad-frame vectors turned by -rotation_rad (the camera
        measures in the axes of its rotated lattice).
        """
        return self._rotation.copy()


class ElastomerModel:
    """Gel of one tactile pad: contact quantities in, marker displacement field (mm) out.

    A :class:`GelBank` of one pad without the pad axis; see there for ``method``. Construct once per
    pad, call :meth:`reset` at the start of every episode and :meth:`update` once per control step.
    """

    def __init__(self, params: GelParams, *, method: str = "auto"):
        self._bank = GelBank(params, 1, method=method)
        self.params = params
        self.method = self._bank.method

    def reset(self, rng: np.random.Generator | None) -> None:
        """Clears the memory and the lag and redraws the lattice jitter (see GelBank.reset)."""
        self._bank.reset(rng)

    def update(
        self,
        depth: np.ndarray,
        normal_force: float,
        tangential_force: np.ndarray,
        rel_velocity: np.ndarray,
        dt: float,
        rng: np.random.Generator | None,
    ) -> np.ndarray:
        """Advances the gel by ``dt`` and returns the marker field, float32 (rows, cols, 3) in mm.

        Args:
            depth: (rows, cols) penetration depth (m, >= 0; negative values are read as 0).
            normal_force: total normal force on the pad (N, >= 0) as measured by the engine.
            tangential_force: (2,) net tangential force on the gel surface, pad (x, y) axes (N).
            rel_velocity: (rows, cols, 2) velocity of the object relative to the pad (m/s).
            dt: seconds since the previous update.
            rng: noise source; None gives the noiseless field.
        """
        shape = (self.params.rows, self.params.cols)
        depth = np.asarray(depth, dtype=np.float64)
        rel_velocity = np.asarray(rel_velocity, dtype=np.float64)
        if depth.shape != shape or rel_velocity.shape != (*shape, 2):
            raise ValueError(
                f"expected depth {shape} and rel_velocity {(*shape, 2)}, got "
                f"{depth.shape} and {rel_velocity.shape}"
            )
        force = np.asarray(tangential_force, dtype=np.float64).reshape(1, 2)
        return self._bank.update(depth[None], [normal_force], force, rel_velocity[None], dt, rng)[0]

    @property
    def deformation(self) -> float:
        """max(max |u_xy| / shear_limit_mm, max u_z / normal_limit_mm) of the noiseless field."""
        return float(self._bank.deformation[0])

    @property
    def tangential_deformation(self) -> float:
        """max |u_xy| / shear_limit_mm of the noiseless lagged field."""
        return float(self._bank.tangential_deformation[0])

    @property
    def contact_area_fraction(self) -> float:
        """Fraction of taxels with depth > 0 at the last update."""
        return float(self._bank.contact_area_fraction[0])

    @property
    def pressure(self) -> np.ndarray:
        """(rows, cols) normal load per taxel (N) of the last update."""
        return self._bank.pressure[0]

    @property
    def shear(self) -> np.ndarray:
        """(rows, cols, 2) shear traction load per taxel (N) of the last update."""
        return self._bank.shear[0]

    @property
    def pitch_scale(self) -> float:
        """Marker pitch factor drawn by the last reset (1.0 = nominal)."""
        return float(self._bank.pitch_scale[0])

    @property
    def rotation_rad(self) -> float:
        """Marker lattice rotation drawn by the last reset (rad); see GelBank.rotation_rad."""
        return float(self._bank.rotation_rad[0])


def _cap(shear: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Projects each taxel's shear (complex) onto the cone |s| <= mu p, in place.

    Returns the per-taxel scale applied: 1 where the taxel sticks, below 1 where it slipped, 0 where
    it carries no load (limit 0).
    """
    scale = np.abs(shear)
    np.maximum(scale, limit, out=scale)
    np.maximum(scale, _TINY, out=scale)
    np.divide(limit, scale, out=scale)
    shear *= scale
    return scale


def _share_net_force(
    shear: np.ndarray,
    pressure: np.ndarray,
    limit: np.ndarray,
    t_meas: np.ndarray,
    loaded: np.ndarray,
) -> None:
    """Makes each pad's net shear equal its measured force by a pressure-weighted correction.

    ``shear`` (complex, Q_x + i Q_y), ``pressure`` and ``limit`` (= mu p) are (count, rows, cols),
    ``t_meas`` the measured net tangential forces as complex numbers (count,), ``loaded`` which pads
    touch anything. Works in place on ``shear``.

    Every loaded taxel receives p_i * lam of correction, lam a 2-vector (complex here), and is then
    capped to its friction cone: s_i = cap_i(s0_i + p_i lam). The first guess lam = (T_meas -
    sum s0) / N is the plain "share the missing force in proportion to pressure" rule, and it is
    exact when the cap clips nothing. When it does clip (taxels already slipping the other way cannot
    take their share), lam is refined by Newton's method (:func:`_refine_net_force`). If |T_meas| >=
    mu N no sticking taxel can remain: friction wins and the whole contact slips along the measured
    force, s_i = mu p_i T_meas / |T_meas| (the limit of the same correction as |lam| grows without
    bound).
    """
    axes = (1, 2)
    total = pressure.sum(axis=axes)
    mu_total = limit.sum(axis=axes)
    t_norm = np.abs(t_meas)
    gross = loaded & (t_norm >= mu_total)
    for pad in np.flatnonzero(gross):
        # Beyond the friction limit: the lam -> infinity end of the family, gross slip with every
        # taxel on its cone along the measured force (the memory's pattern is wiped out).
        if t_norm[pad] > 0.0:
            np.multiply(limit[pad], t_meas[pad] / t_norm[pad], out=shear[pad])
        else:
            shear[pad] = 0.0
    share = loaded & ~gross
    if not share.any():
        return
    s0 = shear.copy()
    lam = np.zeros(len(t_meas), np.complex128)
    lam[share] = (t_meas[share] - s0[share].sum(axis=axes)) / total[share]
    shear += pressure * lam[:, None, None]
    scale = _cap(shear, limit)
    slipping = (scale < 1.0) & (limit > 0.0)
    for pad in np.flatnonzero(share & slipping.any(axis=axes)):
        _refine_net_force(
            shear[pad],
            s0[pad],
            pressure[pad],
            limit[pad],
            complex(t_meas[pad]),
            complex(lam[pad]),
            scale[pad],
            slipping[pad],
        )


def _refine_net_force(
    shear: np.ndarray,
    s0: np.ndarray,
    pressure: np.ndarray,
    limit: np.ndarray,
    t_meas: complex,
    lam: complex,
    scale: np.ndarray,
    slipping: np.ndarray,
) -> None:
    """Newton refinement of one pad's correction lam so that sum_i cap_i(s0_i + p_i lam) = T_meas.

    That map is monotone (the gradient of a convex function of lam), its Jacobian is sum_i p_i (I if
    taxel i sticks, else (mu p_i / |v_i|) (I - n_i n_i^T) with n_i its slip direction), and a few
    steps with backtracking bring the net within _NET_FORCE_TOL * mu N of the measurement. Works
    in place on ``shear`` (= cap(s0 + p lam) with its ``scale`` and ``slipping`` taxels on entry).
    """
    total = float(pressure.sum())
    mu_total = float(limit.sum())
    tol = _NET_FORCE_TOL * mu_total
    resid = t_meas - complex(shear.sum())
    err = abs(resid)
    inv_limit2 = 1.0 / np.maximum(limit * limit, _TINY)
    max_step = 4.0 * mu_total / total
    for _ in range(_NEWTON_ITERATIONS):
        if err <= tol:
            return
        # Jacobian d(sum s) / d(lam): sticking taxels (scale 1) pass the correction on in full,
        # slipping ones (|s| = mu p) only across their slip direction n = s / (mu p), scaled:
        # J = sum w I - sum q s s^T, whose s s^T sums follow from sum q s^2 and sum q |s|^2.
        w = scale * pressure
        q = np.where(slipping, w * inv_limit2, 0.0)
        q_s2 = complex(np.dot(q.ravel(), (shear * shear).ravel()))
        q_abs2 = float(np.dot(q.ravel(), (shear.real**2 + shear.imag**2).ravel()))
        w_sum = float(w.sum()) * (1.0 + 1e-12)
        jxx = w_sum - 0.5 * (q_abs2 + q_s2.real)
        jyy = w_sum - 0.5 * (q_abs2 - q_s2.real)
        jxy = -0.5 * q_s2.imag
        det = jxx * jyy - jxy * jxy
        step = (
            complex(jyy * resid.real - jxy * resid.imag, jxx * resid.imag - jxy * resid.real) / det
        )
        # A shift of lam by 2 mu carries any taxel across its whole cone: longer steps are moot
        # (and a nearly singular Jacobian, all taxels slipping one way, would ask for them).
        step_norm = abs(step)
        if not step_norm <= max_step:
            step *= max_step / step_norm if math.isfinite(step_norm) else 0.0
        for _ in range(8):  # backtrack until the residual shrinks
            trial = lam + step
            np.multiply(pressure, trial, out=shear)
            shear += s0
            scale = _cap(shear, limit)
            resid_t = t_meas - complex(shear.sum())
            err_t = abs(resid_t)
            if err_t < err:
                break
            step *= 0.5
        else:  # no progress: keep the best iterate
            np.multiply(pressure, lam, out=shear)
            shear += s0
            _cap(shear, limit)
            return
        lam, resid, err = trial, resid_t, err_t
        slipping = (scale < 1.0) & (limit > 0.0)
