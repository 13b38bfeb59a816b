"""Lennard-Jones forces, lattice energies against LAMMPS, energy conservation, thermostat."""
import math

import numpy as np
import pytest

from dd_sph.simulation import Simulation
from conftest import make_config

LJ_MELT = dict(system={"lattice": "fcc", "density": 0.8442, "temperature": 1.44, "seed": 87287},
               lj={"pairs": [{"types": [0, 0], "epsilon": 1.0, "sigma": 1.0, "cutoff": 2.5}]},
               neighbor={"skin": 0.3}, integrator={"dt": 0.005})


def melt(cells, **over):
    tables = {k: dict(v) for k, v in LJ_MELT.items()}
    tables["system"]["cells"] = list(cells)
    for sec, kv in over.items():
        tables.setdefault(sec, {}).update(kv)
    return Simulation(make_config(**tables), out=None)


@pytest.mark.parametrize("cells, press", [((20, 20, 20), -5.0197073), ((10, 10, 10), -5.0199732)])
def test_fcc_lattice_matches_lammps_bench_in_lj(cells, press):
    sim = melt(cells)
    sim.setup()
    t = sim.observe()
    assert t.natoms == 4 * np.prod(cells)
    assert t.epair == pytest.approx(-6.7733681, rel=1e-6)
    assert t.press == pytest.approx(press, rel=1e-6)


def normal_cdf(z):
    return 0.5 * (1.0 + np.vectorize(math.erf)(z / math.sqrt(2.0)))


def ks_distance(sample, cdf):
    """Kolmogorov-Smirnov distance between a sample's empirical CDF and ``cdf``."""
    f = cdf(np.sort(sample))
    k = np.arange(1, len(f) + 1) / len(f)
    return max(np.abs(k - f).max(), np.abs(k - 1.0 / len(f) - f).max())


def test_created_velocities_are_maxwell_boltzmann_with_zero_momentum():
    # the set-up scales the hashed Box-Muller Gaussians to T exactly, so the temperature
    # says nothing; their distribution does: per component N(0, T/m) (m = 1), independent
    # components, and no net momentum (which the 3N - 3 degrees of freedom assume)
    sim = melt((10, 10, 10))
    sim.setup()
    v = sim.gather()["v"]
    n = len(v)
    assert np.abs(v.sum(axis=0)).max() < 1e-12 * np.abs(v).sum()
    z = v / math.sqrt(1.44)
    # 12000 components: the 1 % Kolmogorov bound is 1.63 / sqrt(12000) = 0.0149 (measured
    # 0.0082); uniform numbers of the same variance lie at 0.059
    assert ks_distance(z.ravel(), normal_cdf) < 1.63 / math.sqrt(z.size)
    for d in range(3):  # variance 1 +- sqrt(2/N) = 0.022, fourth moment 3 +- sqrt(96/N) = 0.15
        assert (z[:, d] ** 2).mean() == pytest.approx(1.0, abs=4 * math.sqrt(2 / n))
        assert (z[:, d] ** 4).mean() == pytest.approx(3.0, abs=4 * math.sqrt(96 / n))
    c = np.corrcoef(z.T)[np.triu_indices(3, 1)]  # independent streams: +- 1/sqrt(N) = 0.016
    assert np.abs(c).max() < 4 / math.sqrt(n), c


def energy_of(positions, edges, types=None, pairs=None, shift=False):
    cfg = make_config(system={"lattice": "none", "positions": positions.tolist(), "temperature": 0.0,
                              **({"types": types} if types else {})},
                      box={"edges": list(edges)},
                      lj={"pairs": pairs or [{"types": [0, 0], "cutoff": 2.5}], "shift": shift},
                      neighbor={"skin": 0.3})
    sim = Simulation(cfg, out=None)
    sim.setup()
    t = sim.observe()
    return t.epair * t.natoms, sim


def test_force_is_minus_gradient_of_energy_and_sums_to_zero():
    edges = (7.0, 7.5, 8.0)
    rng = np.random.default_rng(4)
    # a jittered simple-cubic lattice keeps pairs out of the steep core
    g = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5 + 0.15 * rng.standard_normal(g.shape)) * np.array(edges) / 6
    types = rng.integers(0, 2, len(x)).tolist()
    pairs = [{"types": [0, 0], "epsilon": 1.0, "sigma": 1.0, "cutoff": 2.5},
             {"types": [1, 1], "epsilon": 0.5, "sigma": 0.9, "cutoff": 2.2},
             {"types": [0, 1], "epsilon": 0.8, "sigma": 1.1, "cutoff": 2.4}]
    e0, sim = energy_of(x, edges, types, pairs, shift=True)
    got = sim.gather()
    assert np.abs(got["f"].sum(axis=0)).max() < 1e-10 * np.abs(got["f"]).max()
    h = 1e-6
    for i in (0, 17, 100, 200):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, d] += h
            xm[i, d] -= h
            fd = -(energy_of(xp, edges, types, pairs, True)[0]
                   - energy_of(xm, edges, types, pairs, True)[0]) / (2 * h)
            assert got["f"][i, d] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_pair_force_formula():
    r = 1.13
    e, sim = energy_of(np.array([[1.0, 1.0, 1.0], [1.0 + r, 1.0, 1.0]]), (8.0, 8.0, 8.0))
    f = sim.gather()["f"]
    expect = 24.0 * r ** -6 * (2.0 * r ** -6 - 1.0) / r
    assert f[1, 0] == pytest.approx(expect, rel=1e-13)
    assert f[0, 0] == pytest.approx(-expect, rel=1e-13)
    assert e == pytest.approx(4.0 * (r ** -12 - r ** -6), rel=1e-13)


def lj_brute_force(x, edges, types, eps, sig, rc, shift):
    """Energy and forces by an O(N^2) sum over the minimum-image pairs within r_c, with
    U(r) = 4 eps ((s/r)^12 - (s/r)^6) - U(r_c) when shifted; eps, sig, rc per type pair."""
    edges = np.asarray(edges)
    d = x[:, None, :] - x[None, :, :]
    d -= edges * np.round(d / edges)
    r2 = (d ** 2).sum(-1)
    t = np.asarray(types)
    e, s, c = (a[t[:, None], t[None, :]] for a in (eps, sig, rc))
    inside = (r2 < c * c) & ~np.eye(len(x), dtype=bool)
    r2 = np.where(inside, r2, 1.0)
    sr6 = (s * s / r2) ** 3
    src6 = (s / c) ** 6
    u = np.where(inside, 4 * e * (sr6 * sr6 - sr6 - (src6 * src6 - src6 if shift else 0.0)), 0.0)
    fr = np.where(inside, 24 * e * sr6 * (2 * sr6 - 1) / r2, 0.0)  # -dU/dr / r
    return 0.5 * u.sum(), (fr[:, :, None] * d).sum(axis=1)


def test_shifted_pair_energy_vanishes_at_the_cutoff():
    # pair_modify shift yes: U(r) = 4 (r^-12 - r^-6) - U(r_c), U(2.5) = -0.016316891136;
    # the force is the unshifted one, and beyond r_c both vanish
    rc = 2.5
    urc = 4.0 * (rc ** -12 - rc ** -6)
    for r in (1.0, 1.13, 2.0, 2.49):
        e, sim = energy_of(np.array([[1.0, 1.0, 1.0], [1.0 + r, 1.0, 1.0]]), (8.0, 8.0, 8.0),
                           shift=True)
        assert e == pytest.approx(4.0 * (r ** -12 - r ** -6) - urc, rel=1e-12, abs=1e-15)
        assert sim.gather()["f"][1, 0] == pytest.approx(24.0 * r ** -7 * (2.0 * r ** -6 - 1.0),
                                                         rel=1e-12)
    # continuous at r_c: U(r_c - h) = -U'(r_c) h + O(h^2), U'(2.5) = 0.039 (the unshifted
    # potential jumps by U(r_c) there)
    for r in (rc - 1e-9, rc + 1e-9):
        e, sim = energy_of(np.array([[1.0, 1.0, 1.0], [1.0, 1.0 + r, 1.0]]), (8.0, 8.0, 8.0),
                           shift=True)
        assert abs(e) < 1e-10, (r, e)
        assert (e == 0.0) == (r > rc)


@pytest.mark.parametrize("mixed", [False, True])
def test_shifted_energy_and_forces_match_a_brute_force_pair_sum(mixed):
    # two types in a periodic box; the 0-1 pair given, or mixed geometrically from the like
    # pairs (eps, sigma and r_c each the geometric mean, as LAMMPS' lj/cut default)
    edges = (7.0, 7.5, 8.0)
    rng = np.random.default_rng(12)
    g = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5 + 0.15 * rng.standard_normal(g.shape)) * np.array(edges) / 6
    types = rng.integers(0, 2, len(x))
    like = [(1.0, 1.0, 2.5), (0.5, 0.9, 2.2)]
    cross = (0.8, 1.1, 2.4) if not mixed else tuple(np.sqrt(np.multiply(*like)))
    pairs = [{"types": [a, a], "epsilon": e, "sigma": s, "cutoff": c}
             for a, (e, s, c) in enumerate(like)]
    if not mixed:
        pairs.append({"types": [0, 1], "epsilon": cross[0], "sigma": cross[1],
                      "cutoff": cross[2]})
    eps, sig, rc = (np.array([[like[0][k], cross[k]], [cross[k], like[1][k]]]) for k in range(3))
    e_ref, f_ref = lj_brute_force(x, edges, types, eps, sig, rc, shift=True)
    e_raw, _ = lj_brute_force(x, edges, types, eps, sig, rc, shift=False)
    assert abs(e_ref - e_raw) > 1.0  # the shifts add up to a visible amount here
    e, sim = energy_of(x, edges, types.tolist(), pairs, shift=True)
    assert e == pytest.approx(e_ref, rel=1e-11)
    f = sim.gather()["f"]
    assert np.abs(f - f_ref).max() < 1e-11 * np.abs(f_ref).max()


def test_bussi_thermostat_samples_the_canonical_kinetic_energy():
    # canonical sampling (Bussi, Donadio & Parrinello 2007): K = N_f T / 2 is gamma
    # distributed with shape N_f / 2, so T has mean T0 and std T0 sqrt(2 / N_f) = 0.0736 for
    # 256 atoms (N_f = 765) at T0 = 1.44. A deterministic rescaling toward T0 (the noise
    # dropped) leaves T a std of 0.032 (measured), 0.44 of that.
    t0, tau = 1.44, 0.05
    sim = melt((4, 4, 4), thermostat={"kind": "bussi", "temperature": t0, "tau": tau, "seed": 3},
               run={"thermo_every": 1})
    sim.run(6000)
    nf = sim.model.ndof
    assert nf == 3 * 256 - 3
    temps = np.array([t.temp for t in sim.history if t.step >= 1000])  # 5 time units melted
    # T decorrelates in ~10 steps (integrated autocorrelation time, measured 7..14 over
    # seeds): about 250 independent samples in these 5000. Over eight seeds the mean lay
    # within 0.0095 of T0 (the standard error sigma / sqrt(250) = 0.0047), the std within
    # 0.030 of canonical (std ratio 0.978..1.030, seed spread 0.016), the Kolmogorov-Smirnov
    # distance from the gamma law 0.011..0.054 (this seed: 1.009 and 0.020 on one thread,
    # 1.008 and 0.014 on two); the rescaling without noise gives std ratio 0.44, distance 0.20
    sigma = t0 * math.sqrt(2.0 / nf)
    assert temps.mean() == pytest.approx(t0, abs=4 * sigma / math.sqrt(250))
    assert temps.std() / sigma == pytest.approx(1.0, abs=0.1)
    ref = np.sort(np.random.default_rng(0).gamma(nf / 2, 2 * t0 / nf, 400_000))
    d = ks_distance(temps, lambda t: np.searchsorted(ref, t) / len(ref))
    assert d < 0.1, d


@pytest.mark.slow
def test_nve_energy_drift_with_shifted_potential():
    sim = melt((6, 6, 6), lj={"shift": True}, run={"thermo_every": 10})
    sim.run(2000)
    e = np.array([t.etotal for t in sim.history])
    steps = np.array([t.step for t in sim.history])
    # drift: the linear trend over the run; the fluctuation about it is bounded separately
    slope = np.polyfit(steps, e, 1)[0]
    drift = abs(slope * 2000) / abs(e[0])
    assert drift < 1e-4, drift
    assert np.abs(e - e[0]).max() / abs(e[0]) < 5e-4


@pytest.mark.slow
def test_bussi_thermostat_holds_the_temperature():
    sim = melt((5, 5, 5), thermostat={"kind": "bussi", "temperature": 1.2, "tau": 0.5, "seed": 3},
               system={"temperature": 1.2}, run={"thermo_every": 1})
    sim.run(5000)
    # after the melting transient (which alone widens T to twice the canonical spread)
    temps = np.array([t.temp for t in sim.history if t.step >= 1000])
    # over six seeds the mean lay within 1.0 % of 1.2 (seed spread 0.7 %)
    assert abs(temps.mean() / 1.2 - 1.0) < 0.02, temps.mean()
    # and it is a canonical thermostat, not a velocity clamp: std(T) = T0 sqrt(2 / N_f).
    # Measured over six seeds 0.93..1.09 of that (spread 0.055, this seed 1.000); the same
    # rescaling without its noise gives 0.60
    assert temps.std() / (1.2 * np.sqrt(2.0 / sim.model.ndof)) == pytest.approx(1.0, abs=0.2)


def test_tail_corrections_match_nist_reference_configurations():
    # NIST's Lennard-Jones reference configurations (800 atoms in a 10 sigma cube) list the
    # tail energy -1.9849E+02 at r_c = 3 sigma and -8.3769E+01 at r_c = 4 sigma
    from dd_sph.models.lj import LJ

    for rc, expect in ((3.0, -198.49), (4.0, -83.769)):
        law = LJ(make_config(lj={"pairs": [{"types": [0, 0], "cutoff": rc}], "tail": True}))
        etail, wtail = law.tail([800], 1000.0)
        assert etail == pytest.approx(expect, abs=0.01)
        s3 = rc ** -3  # P_tail = (16/3) pi rho^2 (2/3 s^9 - s^3)
        assert wtail / 3000.0 == pytest.approx(16 / 3 * np.pi * 0.64 * (2 / 3 * s3 ** 3 - s3),
                                               rel=1e-12)
    # two types with the same coefficients are one type: the sum runs over ordered pairs
    pairs = [{"types": [0, 0], "cutoff": 3.0}, {"types": [1, 1], "cutoff": 3.0}]
    one = LJ(make_config(lj={"pairs": pairs[:1], "tail": True}))
    two = LJ(make_config(lj={"pairs": pairs, "tail": True}))
    assert np.allclose(two.tail([300, 500], 1000.0), one.tail([800], 1000.0), rtol=1e-12)
    off = LJ(make_config(lj={"pairs": [{"types": [0, 0], "cutoff": 3.0}]}))
    assert off.tail([800], 1000.0) == (0.0, 0.0)


def pair_sums(x, edge, rc):
    """Brute force over all minimum-image pairs: (sum U, sum r . F) with r < rc."""
    d = x[:, None, :] - x[None, :, :]
    d -= edge * np.round(d / edge)
    r2 = (d ** 2).sum(-1)[np.triu_indices(len(x), 1)]
    r2 = r2[r2 < rc * rc]
    r6 = r2 ** -3
    return (4 * (r6 * r6 - r6)).sum(), (24 * r6 * (2 * r6 - 1)).sum()


@pytest.mark.slow
def test_tail_correction_stands_in_for_the_pairs_beyond_the_cutoff():
    # a liquid at NIST's state point (T* = 0.85, rho* = 0.776), r_c = 3: the corrected energy
    # and virial agree with those summed out to 4.3 sigma (corrected there), since g(r) ~ 1
    pairs = [{"types": [0, 0], "cutoff": 3.0}]
    sim = Simulation(make_config(
        system={"lattice": "fcc", "density": 0.776, "cells": [5, 5, 5], "temperature": 0.85,
                "seed": 11},
        lj={"pairs": pairs, "tail": True}, thermostat={"kind": "bussi", "temperature": 0.85,
                                                       "tau": 0.5, "seed": 5},
        integrator={"dt": 0.005}), out=None)
    sim.run(3000)
    t = sim.observe()
    x, edge, n = sim.gather()["x"], sim.box.edges[0], sim.natoms
    far = make_config(lj={"pairs": [{"types": [0, 0], "cutoff": 4.3}], "tail": True})
    from dd_sph.models.lj import LJ

    e_far, w_far = pair_sums(x, edge, 4.3)
    et_far, wt_far = LJ(far).tail([n], edge ** 3)
    e_near, w_near = pair_sums(x, edge, 3.0)
    et_near, wt_near = sim.model.tail([n], edge ** 3)
    # the run's own figures carry the correction
    assert t.epair == pytest.approx((e_near + et_near) / n, rel=1e-9)
    assert t.press == pytest.approx((sim.model.ndof * t.temp + w_near + wt_near) / (3 * edge ** 3),
                                    rel=1e-9)
    # the shell 3..4.3 sigma holds ~58 % of the r_c = 3 correction; agree to 5 % of it
    assert (e_far + et_far) / n == pytest.approx(t.epair, abs=0.05 * abs(et_near) / n)
    assert (w_far + wt_far) == pytest.approx(w_near + wt_near, abs=0.05 * abs(wt_near))


@pytest.mark.slow
def test_liquid_at_nist_state_point_matches_their_monte_carlo():
    # NIST's Monte Carlo for 500 atoms at T* = 0.85, rho* = 0.776, r_c = 3 with tail
    # corrections: U/N = -5.5121, P* = 6.7714e-3; here the same system by MD under Bussi
    sim = Simulation(make_config(
        system={"lattice": "fcc", "density": 0.776, "cells": [5, 5, 5], "temperature": 0.85,
                "seed": 2027},
        lj={"pairs": [{"types": [0, 0], "cutoff": 3.0}], "tail": True},
        thermostat={"kind": "bussi", "temperature": 0.85, "tau": 0.5, "seed": 7},
        integrator={"dt": 0.005}, run={"thermo_every": 20}), out=None)
    sim.run(20000)
    rows = [t for t in sim.history if t.step >= 2000]
    # the statistical error of these means, from 10..30 block averages of one run, is 0.003
    # (U/N) and 0.016 (P) (measured on six seeds: 0.0024..0.0047 and 0.013..0.024); the six
    # means lay within 0.0023 and 0.017 of NIST's (their spread 0.0017 and 0.008). Allowed:
    # about 3 of those errors; the tail terms alone are 25 and 7 times that
    assert np.mean([t.epair for t in rows]) == pytest.approx(-5.5121, abs=0.01)  # tail: -0.241
    assert np.mean([t.press for t in rows]) == pytest.approx(6.7714e-3, abs=0.05)  # tail: -0.374
