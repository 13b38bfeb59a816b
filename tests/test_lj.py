"""Lennard-Jones forces, lattice energies against LAMMPS, energy conservation, thermostat."""
import numpy as np
import pytest

from dd_sph.simulation import Simulation
from conftest import make_config, random_positions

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
    assert t.temp == pytest.approx(1.44, rel=1e-12)
    assert t.epair == pytest.approx(-6.7733681, rel=1e-6)
    assert t.press == pytest.approx(press, rel=1e-6)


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
    temps = np.array([t.temp for t in sim.history[1:]])
    assert abs(temps.mean() / 1.2 - 1.0) < 0.02, temps.mean()
    # and it is a canonical thermostat, not a velocity clamp: T fluctuates
    assert temps.std() > 0.01
