"""Tabulated pair potentials (LAMMPS' ``pair_style table``): a Lennard-Jones table written
from the analytic formula gives the forces, energy and pressure of ``[lj]`` to within the
interpolation error, linear by at most D^2/8 max|Y''| and the spline far better."""
import numpy as np
import pytest

from conftest import make_config
from dd_sph.simulation import Simulation
from dd_sph.models.table import Table

RLO, RC = 0.8, 2.5


def lj_e(r2):
    inv6 = r2 ** -3
    return 4.0 * (inv6 * inv6 - inv6)


def lj_g(r2):
    """F(r) / r of Lennard-Jones, epsilon = sigma = 1."""
    inv6 = r2 ** -3
    return 24.0 * inv6 * (2.0 * inv6 - 1.0) / r2


def lj_e2(s):
    """d^2 E / ds^2 in s = r^2."""
    return 4.0 * (42.0 * s ** -8 - 12.0 * s ** -5)


def lj_g2(s):
    """d^2 G / ds^2 in s = r^2, G = 24 (2 s^-7 - s^-4)."""
    return 24.0 * (112.0 * s ** -9 - 20.0 * s ** -6)


def write_lj_table(path, n=2000, keyword="LJ", spacing="R"):
    """A LAMMPS table file of Lennard-Jones from RLO to RC, n points evenly spaced in r."""
    r = np.linspace(RLO, RC, n)
    lines = ["# Lennard-Jones, epsilon = sigma = 1, from the formula", "", keyword,
             f"N {n} {spacing} {RLO} {RC}" if spacing else f"N {n}", ""]
    lines += [f"{k + 1} {r[k]:.17g} {lj_e(r[k] ** 2):.17g} {lj_g(r[k] ** 2) * r[k]:.17g}"
              for k in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def table_config(path, style="linear", n=1000, **system):
    return make_config(system={"lattice": "fcc", "cells": [4, 4, 4], **system},
                       table={"style": style, "n": n,
                              "pairs": [{"types": [0, 0], "file": path, "keyword": "LJ"}]},
                       run={"threads": 1})


def linear_bound(s, second, n):
    """D^2/8 max|Y''| over the interval of the lookup table that holds each s."""
    d = (RC * RC - RLO * RLO) / (n - 1)
    i = np.floor((s - RLO * RLO) / d)
    inside = RLO * RLO + d * (i[:, None] + np.linspace(0.0, 1.0, 9)[None, :])
    return d * d / 8.0 * np.abs(second(inside)).max(axis=1) * 1.05


@pytest.mark.parametrize("n", [500, 2000])
def test_the_lookup_errs_within_the_interpolation_bound(tmp_path, n):
    path = write_lj_table(tmp_path / "lj.table")
    s = np.linspace(RLO ** 2, RC ** 2, 20001)[1:-1]
    linear = Table(table_config(path, "linear", n)).pair(s)
    splined = Table(table_config(path, "spline", n)).pair(s)
    for k, (exact, second) in enumerate(((lj_e, lj_e2), (lj_g, lj_g2))):
        bound = linear_bound(s, second, n)
        err = np.abs(linear[k] - exact(s))
        assert np.all(err <= bound + 1e-9)
        assert err.max() > 0.3 * bound.max()  # the bound is close: the lookup is linear
        # the spline: O(D^4), measured 1e-4 to 1e-5 of the linear error at N = 500 and 2000
        assert np.abs(splined[k] - exact(s)).max() < 1e-3 * err.max()


def test_rsq_spacing_and_the_file_column_give_the_same_points(tmp_path):
    r_spaced = Table(table_config(write_lj_table(tmp_path / "a.table"))).lookup
    plain = Table(table_config(write_lj_table(tmp_path / "b.table", spacing=None))).lookup
    assert np.allclose(r_spaced.g, plain.g, rtol=1e-12, atol=0)
    s = np.linspace(RLO ** 2, 2.0, 50)
    rsq = Table(table_config(write_lj_table(tmp_path / "c.table", spacing="RSQ"))).pair(s)[1]
    assert not np.allclose(rsq, lj_g(s), rtol=1e-3)  # RSQ moves the points the file lists


def test_below_the_first_r_the_force_is_nan(tmp_path):
    e, g = Table(table_config(write_lj_table(tmp_path / "lj.table"))).pair([0.5, RLO ** 2])
    assert np.isnan(e[0]) and np.isnan(g[0]) and np.isfinite(g[1])


def perturbed_fcc(seed=7):
    """An fcc liquid-like configuration: 256 particles off their sites by up to 0.08."""
    a = (4 / 0.8442) ** (1 / 3)
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.array([[i, j, k] for i in range(4) for j in range(4) for k in range(4)])
    x = ((cells[:, None, :] + base[None]) * a).reshape(-1, 3)
    x += np.random.default_rng(seed).uniform(-0.08, 0.08, x.shape)
    return x % (4 * a), 4 * a


def pair_sums(x, edge, weight):
    """sum_j weight(r2_ij, d_ij) over the pairs within RC (minimum image), per particle."""
    d = x[:, None, :] - x[None, :, :]
    d -= np.round(d / edge) * edge
    r2 = (d ** 2).sum(-1)
    np.fill_diagonal(r2, np.inf)
    near = r2 < RC * RC
    return np.where(near, weight(np.where(near, r2, 1.0)), 0.0).sum(1)


def run_both(tmp_path, style):
    x, edge = perturbed_fcc()
    system = {"lattice": "none", "positions": x.tolist(), "velocities": np.zeros_like(x).tolist()}
    tables = dict(system=system, box={"edges": [edge] * 3}, run={"threads": 1})
    lj = Simulation(make_config(**tables, lj={"pairs": [{"types": [0, 0], "cutoff": RC}]}),
                    out=None)
    path = write_lj_table(tmp_path / "lj.table")
    tab = Simulation(make_config(**tables, table={"style": style, "pairs": [
        {"types": [0, 0], "file": path, "keyword": "LJ"}]}), out=None)
    got = []
    for sim in (lj, tab):
        sim.setup()
        got.append((sim.gather()["f"], sim.observe()))
    return x, edge, got


def test_an_lj_table_gives_the_lj_forces_energy_and_pressure(tmp_path):
    x, edge, ((f_lj, t_lj), (f_tab, t_tab)) = run_both(tmp_path, "linear")
    n = 1000  # table.n's default
    # |dF_i| <= sum_j r_ij |dG_ij|; |dE| <= sum_pairs |dE_ij|; |dW| <= sum_pairs r_ij^2 |dG_ij|
    bound_f = pair_sums(x, edge, lambda r2: np.sqrt(r2) * linear_bound(r2.ravel(), lj_g2, n)
                        .reshape(r2.shape))
    err = np.linalg.norm(f_tab - f_lj, axis=1)
    assert np.all(err <= bound_f + 1e-9)
    assert err.max() > 1e-6  # a linear table is not exact
    bound_e = 0.5 * pair_sums(x, edge, lambda r2: linear_bound(r2.ravel(), lj_e2, n)
                              .reshape(r2.shape)).sum()
    bound_w = 0.5 * pair_sums(x, edge, lambda r2: r2 * linear_bound(r2.ravel(), lj_g2, n)
                              .reshape(r2.shape)).sum()
    assert abs(t_tab.epair - t_lj.epair) * len(x) <= bound_e
    assert abs(t_tab.press - t_lj.press) <= bound_w / (3 * edge ** 3)


def test_a_splined_lj_table_is_far_closer(tmp_path):
    x, edge, ((f_lj, t_lj), (f_tab, t_tab)) = run_both(tmp_path, "spline")
    assert np.abs(f_tab - f_lj).max() < 1e-5 * np.abs(f_lj).max()
    assert t_tab.epair == pytest.approx(t_lj.epair, rel=1e-7)
    assert t_tab.press == pytest.approx(t_lj.press, rel=1e-6)


def test_a_run_with_a_splined_table_follows_the_lj_run(tmp_path):
    path = write_lj_table(tmp_path / "lj.table")
    system = {"lattice": "fcc", "cells": [4, 4, 4], "temperature": 1.0}
    runs = [Simulation(table_config(path, "spline", **system), out=None),
            Simulation(make_config(system=system, lj={"pairs": [{"types": [0, 0], "cutoff": RC}]},
                                   run={"threads": 1}), out=None)]
    for sim in runs:
        sim.run(100)
    tab, lj = ([(t.etotal, t.press) for t in sim.history] for sim in runs)
    assert np.allclose(tab, lj, rtol=1e-6, atol=0)
