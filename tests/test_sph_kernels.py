"""SPH smoothing functions and the antisymmetry of the pair forces."""
import numpy as np
import pytest

from dd_sph.kernels.smoothing import (poly6, spiky_gradient_factor, viscosity_laplacian,
                                      wendland_c2, wendland_gradient_factor)
from dd_sph.kernels.chunks import row_chunks, touched_blocks
from dd_sph.models.sph import (lattice_mass, sph_correction_inverse, sph_correction_sums,
                               sph_density, sph_fixed_pairs, sph_forces, sph_speeds,
                               sph_volumes)
from test_neighbour_lists import build

NO_DELTA = (0.0, np.zeros((1, 3)), np.zeros(1), False)  # sph_forces' last arguments


def radial_integral(fn, h):
    """int_0^h 4 pi r^2 fn(r) dr by 60-point Gauss-Legendre (exact for these polynomials)."""
    t, w = np.polynomial.legendre.leggauss(60)
    r = 0.5 * h * (t + 1)
    return 0.5 * h * sum(wk * 4 * np.pi * rk * rk * fn(rk) for rk, wk in zip(r, w))


@pytest.mark.parametrize("h", [0.3, 1.0, 2.5])
def test_poly6_integrates_to_one(h):
    val = radial_integral(lambda r: poly6(r * r, h), h)
    assert val == pytest.approx(1.0, rel=1e-10)
    assert poly6(h * h, h) == 0.0 and poly6(1.1 * h * h, h) == 0.0


@pytest.mark.parametrize("h", [0.3, 1.0, 2.5])
def test_wendland_c2_integrates_to_one_and_its_gradient_is_its_derivative(h):
    assert radial_integral(lambda r: wendland_c2(r * r, h), h) == pytest.approx(1.0, rel=1e-10)
    # the form of Dehnen & Aly (2012), table 1: 21 / (16 pi h_s^3) (1 - q/2)^4 (2 q + 1), q = r/h_s
    hs = h / 2
    for r in np.linspace(0.0, 1.2, 13) * h:
        q = r / hs
        expect = 21 / (16 * np.pi * hs ** 3) * max(1 - q / 2, 0.0) ** 4 * (2 * q + 1)
        assert wendland_c2(r * r, h) == pytest.approx(expect, rel=1e-12, abs=1e-300)
    e = 1e-6 * h
    for r in np.linspace(0.05, 0.95, 7) * h:
        dW = (wendland_c2((r + e) ** 2, h) - wendland_c2((r - e) ** 2, h)) / (2 * e)
        assert wendland_gradient_factor(r, h) * r == pytest.approx(dW, rel=1e-7)
    assert wendland_c2(h * h, h) == 0.0 and wendland_gradient_factor(1.01 * h, h) == 0.0


def spiky(r, h):
    return 15.0 / (np.pi * h ** 6) * (h - r) ** 3 if r < h else 0.0


def viscosity_kernel(r, h):
    return (15.0 / (2 * np.pi * h ** 3) * (-r ** 3 / (2 * h ** 3) + r * r / h ** 2 + h / (2 * r) - 1)
            if r < h else 0.0)


@pytest.mark.parametrize("h", [0.5, 1.0])
def test_spiky_gradient_and_viscosity_laplacian_by_numerical_differentiation(h):
    val = radial_integral(lambda r: spiky(r, h), h)
    assert val == pytest.approx(1.0, rel=1e-10)  # the kernel whose gradient we use is normalised
    e = 1e-5 * h
    for r in np.linspace(0.05, 0.95, 7) * h:
        dW = (spiky(r + e, h) - spiky(r - e, h)) / (2 * e)  # radial derivative
        assert spiky_gradient_factor(r, h) * r == pytest.approx(dW, rel=1e-7)
        W = viscosity_kernel
        lap = ((W(r + e, h) - 2 * W(r, h) + W(r - e, h)) / e ** 2
               + 2 / r * (W(r + e, h) - W(r - e, h)) / (2 * e))
        assert viscosity_laplacian(r, h) == pytest.approx(lap, rel=1e-5)
    assert spiky_gradient_factor(h, h) == 0.0 and viscosity_laplacian(1.01 * h, h) == 0.0


def random_fluid(n=500, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.random((n, 3)) * 2.0
    v = rng.normal(size=(n, 3))
    mass = rng.uniform(0.5, 1.5, n)
    return x, v, mass


class Pairs(tuple):
    """(near, near_owner, near_first, near_end, grad, lap) of :func:`density` (the pairs'
    owner rows: every row its own, as there are no ghosts), with the row chunks the pair
    loops run in, ``chunks`` = (bounds, blocks)."""


def row_chunks_of(nbr, first, n, chunks):
    """(bounds, blocks) of ``chunks`` row chunks of the list ``nbr``, ``first`` over ``n``
    rows, as the SPH stage makes them at a list build."""
    bounds = row_chunks(first, n, chunks)
    return bounds, touched_blocks(nbr, first, np.arange(n), bounds, n)


def chunked_output(chunks, shape):
    """The chunks' ``(bounds, blocks)`` and the buffers of a pass whose start values are
    zero, the output being the first (``ChunkBuffers.outputs``): all NaN, so that a row
    the pass reads or sums before it sets it shows in the result."""
    return (*chunks, np.full((len(chunks[0]) - 1,) + tuple(shape), np.nan))


def chunked(chunks, *outputs):
    """The chunks' ``(bounds, blocks)`` and the per-chunk buffers of each output of a
    threaded pair loop, each (chunks, *output.shape) (:mod:`dd_sph.kernels.chunks`; for one
    chunk the output itself, as the SPH stage passes them). The buffers start as NaN: a
    row a chunk leaves unzeroed and then reads or sums shows in the result."""
    nc = len(chunks[0]) - 1
    return (*chunks, *(np.full((nc,) + a.shape, np.nan) if nc > 1 else a.reshape((1,) + a.shape)
                       for a in outputs))


def density(x, mass, nbr, nn, h, fixed=None, wendland=False, mixed=False, v=None, chunks=1,
            laplacian=True):
    """The density, and the pairs within h with their kernel factors, as the SPH stage
    makes them, its pair loops in ``chunks`` chunks (``mixed``: also the pairs of a fixed
    and a mobile particle; ``v``: also the continuity equation's rate, returned last;
    without ``laplacian`` the Laplacians are left NaN, as Morris' viscosity reads none)."""
    n, m = len(x), int(nn[len(x)]) - int(nn[0]) + 1
    rho, near, near_first = np.empty(n), np.empty(m, nbr.dtype), np.empty(n + 1, np.int64)
    near_end = np.empty(n + 1, np.int64)
    grad, lap = np.empty(m), np.full(m, np.nan)
    fixed = np.zeros(n, np.int8) if fixed is None else fixed
    nbr_m, first_m, rho_start = np.empty(m, nbr.dtype), np.empty(n + 1, nn.dtype), np.empty(n)
    wf, wf_first = np.empty(m, nbr.dtype), np.empty(n + 1, np.int64)
    owner = np.arange(n)
    owner_m, near_owner = np.empty(m, nbr.dtype), np.empty(m, nbr.dtype)
    sph_fixed_pairs(x, mass, fixed, n, nbr, nn, owner, h, wendland, nbr_m, owner_m, first_m, mixed,
                    wf, wf_first, rho_start)
    drho = np.empty(n)
    chunks = row_chunks_of(nbr_m, first_m, n, chunks)
    sph_density(x, np.zeros_like(x) if v is None else v, mass, n, nbr_m, owner_m, first_m, h,
                wendland, rho_start, rho, near, near_owner, near_first, near_end, grad, lap,
                v is not None, drho,
                *chunked(chunks, rho, drho), laplacian=laplacian)
    pairs = Pairs((near, near_owner, near_first, near_end, grad, lap))
    pairs.chunks = chunks
    if v is not None:
        return rho, pairs, drho
    if mixed:
        return rho, pairs, (wf, wf_first)
    return rho, pairs


def near_pairs(pairs, n):
    """The (i, j) of the pairs :func:`density` kept, and their places in ``near``."""
    near, _, near_first, near_end = pairs[:4]
    k = np.concatenate([np.arange(near_first[i], near_end[i]) for i in range(n)])
    i = np.repeat(np.arange(n), near_end[:n] - near_first[:n])
    return i, near[k], k


def matrices(L):
    """The (n, 3, 3) matrices of the symmetric L the SPH stage keeps as six entries (xx, xy,
    xz, yy, yz, zz)."""
    return L[:, [[0, 1, 2], [1, 3, 4], [2, 4, 5]]]


def correction(x, vol, fixed, pairs):
    """The gradient correction L of every particle (no ghosts), as the SPH stage makes it."""
    *chunks, A_buf = chunked_output(pairs.chunks, (len(x), 6))
    A, L = A_buf[0], np.empty((len(x), 6))
    sph_correction_sums(x, vol, len(x), *pairs[:5], A, *chunks, A_buf)
    sph_correction_inverse(A, fixed, len(x), L)
    return L


def volumes(mass, rho, p, slip=None):
    """V = m / rho, p / rho^2 and the viscous volumes (0 where ``slip``)."""
    vol, q, vvol = np.empty(len(rho)), np.empty(len(rho)), np.empty(len(rho))
    slip = np.zeros(len(rho), np.int8) if slip is None else slip
    sph_volumes(mass, rho, p, slip, len(rho), vol, q, vvol)
    return vol, q, vvol


@pytest.mark.parametrize("chunks", [1, 3])
def test_density_equals_brute_force_sum(chunks):
    x, v, mass = random_fluid()
    h = 0.35
    nbr, nn, *_ = build(x, len(x), h, "sorted", np.zeros(3), np.full(3, 2.0))
    rho, pairs = density(x, mass, nbr, nn, h, chunks=chunks)
    assert len(pairs.chunks[0]) == chunks + 1
    r2 = ((x[:, None] - x[None]) ** 2).sum(-1)
    expect = (mass[None, :] * np.vectorize(poly6)(r2, h)).sum(1)
    assert np.allclose(rho, expect, rtol=1e-13)
    # the pairs kept for the later loops: each pair with 0 < r < h once, with its factors
    i, j, k = near_pairs(pairs, len(x))
    kept = {(min(a, b), max(a, b)) for a, b in zip(i, j)}
    a, b = np.nonzero(np.triu((r2 < h * h) & (r2 > 0), 1))
    assert kept == set(zip(a, b)) and len(kept) == len(j)
    r = np.sqrt(r2[i, j])
    assert np.allclose(pairs[4][k], [-spiky_gradient_factor(rk, h) for rk in r], rtol=1e-13)
    assert np.allclose(pairs[5][k], [viscosity_laplacian(rk, h) for rk in r], rtol=1e-13)
    # with a floor of fixed particles: the same density (their pairs summed once per build,
    # in another order), and the pairs of two fixed ones left out of the kept pairs
    fixed = (x[:, 1] < 0.5).astype(np.int8)
    rho_f, pairs = density(x, mass, nbr, nn, h, fixed, chunks=chunks)
    assert np.allclose(rho_f, expect, rtol=1e-13)
    i, j, _ = near_pairs(pairs, len(x))
    both = fixed[a].astype(bool) & fixed[b].astype(bool)
    assert 0 < both.sum() < len(a)
    assert {(min(p, q), max(p, q)) for p, q in zip(i, j)} == set(zip(a[~both], b[~both]))


@pytest.mark.parametrize("chunks", [1, 3])
def test_a_density_pass_without_laplacians_keeps_the_same_pairs_and_density(chunks):
    x = np.random.default_rng(6).uniform(0.0, 1.0, (600, 3))
    h = 0.12
    nbr, nn, *_ = build(x, len(x), h, "sorted", np.zeros(3), np.ones(3))
    mass = np.full(len(x), 1e-3)
    rho, pairs = density(x, mass, nbr, nn, h, chunks=chunks)
    rho_m, pairs_m = density(x, mass, nbr, nn, h, chunks=chunks, laplacian=False)
    assert np.array_equal(rho, rho_m)
    n = len(x)
    assert np.array_equal(pairs[2][:n], pairs_m[2][:n]) and np.array_equal(pairs[3][:n], pairs_m[3][:n])
    kept = np.concatenate([np.arange(pairs[2][i], pairs[3][i]) for i in range(n)])
    assert len(kept) > n
    for k in (0, 1, 4):  # the pairs, their owners and the gradient factors
        assert np.array_equal(pairs[k][kept], pairs_m[k][kept])
    assert np.isfinite(pairs[5][kept]).all() and np.isnan(pairs_m[5]).all()


def test_pair_forces_are_antisymmetric_momentum_conserved():
    x, v, mass = random_fluid()
    h = 0.35
    nbr, nn, *_ = build(x, len(x), h, "sorted", np.zeros(3), np.full(3, 2.0))
    rho, pairs = density(x, mass, nbr, nn, h)
    p = 30.0 * (rho - rho.mean()) + np.random.default_rng(2).normal(0, 5, len(x))
    f = np.empty_like(x)
    for muller in (True, False):
        sph_forces(x, v, v, mass, rho, p, *volumes(mass, rho, p), np.zeros(len(x), np.int8),
                   len(x), *pairs, h, 0.7, False, np.zeros(3), muller, 0.3, 10.0, False,
                   np.zeros((1, 9)), f, *NO_DELTA, *chunked(pairs.chunks, f, NO_DELTA[2]))
        assert np.abs(f).max() > 1.0
        assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).sum()
    # and the pressure part pushes a compressed pair apart, the viscous part drags them together
    x2 = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    f2 = np.empty_like(x2)
    one = np.ones(2)
    nbr2 = np.array([1], dtype=np.uint32)  # the pair (0, 1), once
    nn2 = np.array([0, 1, 1], dtype=np.uint32)
    _, pairs2 = density(x2, one, nbr2, nn2, 0.3)
    sph_forces(x2, np.zeros((2, 3)), np.zeros((2, 3)), one, one, one, *volumes(one, one, one),
               np.zeros(2, np.int8), 2, *pairs2, 0.3, 0.0, False, np.zeros(3), False, 0.0, 1.0,
               False, np.zeros((1, 9)), f2, *NO_DELTA, *chunked(pairs2.chunks, f2, NO_DELTA[2]))
    assert f2[0, 0] < 0 < f2[1, 0]
    v2 = np.array([[1.0, 0, 0], [0, 0, 0]])
    sph_forces(x2, v2, v2, one, one, 0 * one,
               *volumes(one, one, 0 * one), np.zeros(2, np.int8), 2, *pairs2, 0.3, 1.0, False,
               np.zeros(3), False, 0.0, 1.0, False, np.zeros((1, 9)), f2, *NO_DELTA,
               *chunked(pairs2.chunks, f2, NO_DELTA[2]))
    assert f2[0, 0] < 0 < f2[1, 0]


def test_lattice_mass_gives_rest_density_on_the_lattice():
    dx, h, rho0 = 0.01, 0.02, 1000.0
    m = lattice_mass(rho0, dx, h)
    g = np.arange(-3, 4) * dx
    r2 = (g[:, None, None] ** 2 + g[None, :, None] ** 2 + g[None, None, :] ** 2).ravel()
    assert m * sum(poly6(r, h) for r in r2) == pytest.approx(rho0, rel=1e-12)
    h = 0.026  # Wendland C2 at its usual support
    m = lattice_mass(rho0, dx, h, "wendland_c2")
    g = np.arange(-3, 4) * dx
    r2 = (g[:, None, None] ** 2 + g[None, :, None] ** 2 + g[None, None, :] ** 2).ravel()
    assert m * sum(wendland_c2(r, h) for r in r2) == pytest.approx(rho0, rel=1e-12)
    assert 79 <= np.count_nonzero(r2 < h * h) - 1 <= 81  # the neighbours the docs state


def test_time_step_is_the_smallest_of_the_three_limits():
    from dd_sph.models.sph import time_step
    h, c, mu, rho0 = 0.02, 20.0, 0.5, 1000.0
    cfl = 0.25 * h / (c + 1.0)
    visc = 0.125 * (h / 2) ** 2 * rho0 / mu  # Morris' limit with the smoothing length h / 2
    force = 0.25 * np.sqrt(h / 50.0)
    assert time_step(h, c, mu, rho0, 50.0, 1.0, 0.25, 0.125, 0.25) == pytest.approx(min(cfl, visc, force))
    assert time_step(h, c, 5000.0, rho0, 0.0, 1.0, 0.25, 0.125, 0.25) == pytest.approx(0.125 * (h / 2) ** 2 * rho0 / 5000.0)
    assert time_step(h, c, 0.0, rho0, 1e6, 0.0, 0.25, 0.125, 0.25) == pytest.approx(0.25 * np.sqrt(h / 1e6))


def test_speeds_are_the_largest_acceleration_and_speed_of_the_mobile_locals():
    rng = np.random.default_rng(4)
    f, v = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    mass, fixed = rng.uniform(0.5, 2.0, 50), rng.random(50) < 0.4
    f[fixed], v[fixed] = 1e9, 1e9  # walls: never the limit
    f[40:], v[40:] = 1e12, 1e12  # ghost rows: not counted
    a, s = sph_speeds(f, v, mass, fixed, 40)
    mobile = ~fixed[:40]
    assert a == pytest.approx(np.max(np.linalg.norm(f[:40][mobile], axis=1) / mass[:40][mobile]),
                            rel=1e-14)
    assert s == pytest.approx(np.max(np.linalg.norm(v[:40][mobile], axis=1)), rel=1e-14)
    assert sph_speeds(f, v, mass, np.ones(50, dtype=bool), 40) == (0.0, 0.0)


def test_fixed_time_step_is_kept_and_adaptive_one_follows_the_flow():
    from pathlib import Path
    from dd_sph import config
    from dd_sph.simulation import Simulation
    from conftest import NO_FILES
    job = Path(__file__).resolve().parents[1] / "jobs" / "hydrostatic_tank.toml"
    fixed = Simulation(config.load(job, ["integrator.dt=1e-4", *NO_FILES]), out=None).run(20)
    assert fixed.dt == 1e-4 and fixed.time == pytest.approx(20 * 1e-4)
    adaptive = Simulation(config.load(job, NO_FILES), out=None).run(20)
    # dt is set from the last force computation: with mu = 0.5 and |a| ~ g the viscous
    # (0.1 s) and force (~0.01 s) limits are far above the CFL one (~2.5e-4 s), so dt is
    # 0.25 h / (c + vmax) of that computation's vmax, the same formula: exact to rounding
    h, c, vmax = adaptive.model.h, adaptive.model.c, adaptive.result.maxima["vmax"]
    assert c == pytest.approx(20.0, rel=1e-12) and vmax > 0.0
    assert adaptive.dt == pytest.approx(0.25 * h / (c + vmax), rel=1e-14)


def brute_force_forces(x, v, mass, rho, p, fixed, h, mu, g, alpha, c, muller, rows=None, L=None,
                       wendland=False, morris=False, vw=None, slip=None):
    """The force equations of dd_sph/models/sph.py summed over all pairs with numpy:
    Bonet-Lok L_i (identity where fixed or det A_i < 0.1), then, over the pairs not both fixed,
    F_i = m_i g + sum_j [m_i m_j (P_ij + Pi_ij) s_ij (L_i + L_j)/2 d_ij + mu V~_i V~_j lap_ij (w_j - w_i)]
    with d = x_i - x_j, -grad W = s d, P_ij = p_i/rho_i^2 + p_j/rho_j^2 (Monaghan) or
    (p_i + p_j) / (2 rho_i rho_j) (Müller), Pi_ij = -alpha c mu_ij / rho_bar for approaching pairs,
    lap_ij Müller's viscosity Laplacian or Morris' -2 d . grad W / (r^2 + 0.01 (h/2)^2), the
    viscous velocities w = ``vw`` (default v) and V~ = V but 0 where ``slip``.
    ``rows``: only those F_i (against every j), with the given ``L`` (n, 3, 3) of every j."""
    rows = np.arange(len(x)) if rows is None else rows
    vw = v if vw is None else vw
    slip = np.zeros(len(x), bool) if slip is None else slip.astype(bool)
    d, r2, inside, s, lap = pair_terms(x, h, rows, wendland)
    if L is None:
        L = brute_force_correction(x, mass / rho, fixed, h, np.arange(len(x)), wendland)
    if morris:
        lap = 2 * s * r2 / (r2 + 0.01 * (h / 2) ** 2)
    moves = inside & ~(fixed[rows, None].astype(bool) & fixed[None, :].astype(bool))
    vol = mass / rho
    vvol = np.where(slip, 0.0, vol)
    mm = mass[rows, None] * mass[None, :]
    if muller:
        P = (p[rows, None] + p[None, :]) / (2 * rho[rows, None] * rho[None, :])
    else:
        P = (p / rho ** 2)[rows, None] + (p / rho ** 2)[None, :]
    dv = v[rows, None, :] - v[None, :, :]
    vr = (dv * d).sum(-1)
    hs = h / 2
    mu_ij = hs * vr / (r2 + 0.01 * hs * hs)
    Pi = np.where(vr < 0, -alpha * c * mu_ij / (0.5 * (rho[rows, None] + rho[None, :])), 0.0)
    e = 0.5 * np.einsum("ijab,ijb->ija", L[rows][:, None] + L[None, :], d)
    dw = vw[rows, None, :] - vw[None, :, :]
    f = (mm * (P + Pi) * s)[..., None] * e - (mu * vvol[rows, None] * vvol[None, :] * lap)[..., None] * dw
    f *= moves[..., None]  # two fixed particles: no force (a wall's F is the fluid's on it)
    return f.sum(1) + np.where(fixed[rows, None] == 1, 0.0, mass[rows, None] * g)


def pair_terms(x, h, rows, wendland=False):
    """d = x_i - x_j, r^2, 0 < r < h, the gradient factor s (-grad W = s d: spiky or
    Wendland C2) and Müller's lap W, rows i."""
    d = x[rows, None, :] - x[None, :, :]
    r2 = (d ** 2).sum(-1)
    inside = (r2 < h * h) & (r2 > 0)
    r = np.sqrt(np.where(inside, r2, 1.0))
    if wendland:
        return (d, r2, inside, np.where(inside, 210 / (np.pi * h ** 5) * (1 - r / h) ** 3, 0.0),
                np.zeros_like(r))
    cg = 45 / (np.pi * h ** 6)
    return (d, r2, inside, np.where(inside, cg * (h - r) ** 2 / r, 0.0),
            np.where(inside, cg * (h - r), 0.0))


def brute_force_correction(x, vol, fixed, h, rows, wendland=False):
    """Bonet-Lok L_i = A_i^-1, A_i = sum_j V_j s_ij d (x) d over the pairs not both fixed
    (identity where i is fixed or det A_i < 0.1), for ``rows``, as (len(rows), 3, 3)."""
    d, _, inside, s, _ = pair_terms(x, h, rows, wendland)
    moves = inside & ~(fixed[rows, None].astype(bool) & fixed[None, :].astype(bool))
    A = np.einsum("j,ij,ija,ijb->iab", vol, s * moves, d, d)
    return np.array([np.eye(3) if fixed[i] or np.linalg.det(a) < 0.1 else np.linalg.inv(a)
                     for i, a in zip(rows, A)])


@pytest.mark.parametrize("muller, wendland, morris, chunks",
                         [(False, False, False, 1), (True, False, False, 2),
                          (False, False, True, 1), (False, True, True, 3)])
def test_forces_equal_a_brute_force_sum_of_the_equations(muller, wendland, morris, chunks):
    x, v, mass = random_fluid(600, seed=5)
    h, mu, alpha, c, g = 0.45, 0.3, 0.4, 12.0, np.array([0.0, -9.81, 0.0])
    fixed = (x[:, 1] < 0.3).astype(np.int8)  # a floor of fixed particles
    slip = (fixed == 1) & (x[:, 0] < 0.5)  # part of it free-slip
    vw = v + np.where(fixed[:, None] == 1, 0.7, 0.0)  # walls show the viscous term their own
    nbr, nn, *_ = build(x, len(x), h, "sorted", np.zeros(3), np.full(3, 2.0))
    rho, pairs = density(x, mass, nbr, nn, h, fixed, wendland, chunks=chunks)
    p = 30.0 * (rho - rho.mean())
    vol, q, vvol = volumes(mass, rho, p, slip.astype(np.int8))
    L = correction(x, vol, fixed, pairs)
    assert (matrices(L)[fixed == 0] != np.eye(3)).any()  # the correction is at work
    f = np.empty_like(x)
    sph_forces(x, v, vw, mass, rho, p, vol, q, vvol, fixed, len(x), *pairs, h, mu, morris, g, muller,
               alpha, c, True, L, f, *NO_DELTA[:3], True, *chunked(pairs.chunks, f, NO_DELTA[2]))
    expect = brute_force_forces(x, v, mass, rho, p, fixed, h, mu, g, alpha, c, muller,
                                wendland=wendland, morris=morris, vw=vw, slip=slip)
    assert np.allclose(f, expect, rtol=1e-10, atol=1e-10 * np.abs(expect).max())


@pytest.mark.parametrize("wendland, chunks", [(False, 1), (True, 3)])
def test_continuity_and_delta_sph_equal_a_brute_force_sum(wendland, chunks):
    """d rho_i/dt = sum_j m_j v_ij . grad W_ij + delta h_s c sum_j psi_ij . grad W_ij V_j
    (mobile pairs), psi_ij = 2 (rho_j - rho_i) (x_j - x_i)/r^2 - (g_i + g_j), g = L G,
    G_i = sum_j V_j (rho_j - rho_i) grad W_ij (Antuono et al. 2010), with numpy; and the
    diffusion vanishes for a linear density."""
    from dd_sph.models.sph import sph_density_gradient_sums, sph_renormalized_gradient
    x, v, mass = random_fluid(600, seed=9)
    mass *= 1000.0 * 8.0 / 600.0  # V = m / rho about the volume per particle: L at work
    h, c, delta = 0.45, 12.0, 0.1
    fixed = (x[:, 1] < 0.3).astype(np.int8)
    nbr, nn, *_ = build(x, len(x), h, "sorted", np.zeros(3), np.full(3, 2.0))
    _, pairs, cont = density(x, mass, nbr, nn, h, fixed, wendland, v=v, chunks=chunks)
    for rho in (1000.0 + np.random.default_rng(1).normal(0, 5, len(x)),
                1000.0 + x @ np.array([3.0, -20.0, 7.0])):  # random, then linear
        p = 30.0 * (rho - 1000.0)
        vol, q, vvol = volumes(mass, rho, p)
        *chunks, A_buf = chunked_output(pairs.chunks, (len(x), 6))
        *_, G_buf = chunked_output(pairs.chunks, (len(x), 3))
        A, L, G, gr = A_buf[0], np.empty((len(x), 6)), G_buf[0], np.empty((len(x), 3))
        sph_correction_sums(x, vol, len(x), *pairs[:5], A, *chunks, A_buf)
        sph_correction_inverse(A, fixed, len(x), L)
        sph_density_gradient_sums(x, vol, rho, len(x), *pairs[:5], G, *chunks, G_buf)
        sph_renormalized_gradient(L, G, len(x), gr)
        f, diffusion = np.empty_like(x), np.empty(len(x))
        sph_forces(x, v, v, mass, rho, p, vol, q, vvol, fixed, len(x), *pairs, h, 0.0, False,
                   np.zeros(3), False, 0.0, c, False, L, f, delta, gr, diffusion, False,
                   *chunked(pairs.chunks, f, diffusion))
        drho = cont + diffusion
        d, r2, inside, s, _ = pair_terms(x, h, np.arange(len(x)), wendland)
        listed = inside & ~(fixed[:, None].astype(bool) & fixed[None, :].astype(bool))
        gradW = -(s * listed)[..., None] * d
        G_bf = np.einsum("j,ij,ija->ia", vol, rho[None, :] - rho[:, None], gradW)
        g = np.einsum("iab,ib->ia", matrices(L), G_bf)
        assert np.allclose(gr, g, rtol=1e-9, atol=1e-9 * np.abs(g).max())
        vij = v[:, None, :] - v[None, :, :]
        rate = np.einsum("j,ija,ija->i", mass, vij, gradW)
        psi = (2 * (rho[None, :] - rho[:, None])[..., None] * -d / np.where(inside, r2, 1.0)[..., None]
               - (g[:, None, :] + g[None, :, :]))
        mobile = (fixed[:, None] == 0) & (fixed[None, :] == 0)
        rate += delta * h / 2 * c * np.einsum("ij,ija,ija,j->i", mobile, psi, gradW, vol)
        m = fixed == 0
        assert np.allclose(drho[m], rate[m], rtol=1e-9, atol=1e-9 * np.abs(rate[m]).max())
        corrected = (matrices(L) != np.eye(3)).any(axis=(1, 2))
        assert corrected[m].mean() > 0.5
    # where i and its mobile neighbours have their gradient corrected (full enough support)
    interior = m & corrected & ~(inside & mobile & ~corrected[None, :]).any(axis=1)
    assert interior.sum() > 100
    # the linear density: the diffusion is exact zero up to the renormalization's rounding
    assert np.abs(diffusion[interior]).max() < 1e-8 * np.abs(cont[interior]).max()
