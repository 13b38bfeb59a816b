"""A pair law written in Python and compiled by Numba (``[pair]``): Lennard-Jones as such a
function gives the forces, energy and pressure of ``[lj]``, from a file and registered from
a script, and the same forces on 1, 2 and 3 ranks by particle id."""
import json

import numpy as np
import pytest

from conftest import make_config
from mpirun import run_parallel
from dd_sph.models import pair_law
from dd_sph.simulation import Simulation

LAWS = '''
import math


def lj(r2, p):
    """Lennard-Jones, p = [epsilon, sigma]."""
    s6 = (p[1] * p[1] / r2) ** 3
    return 4.0 * p[0] * s6 * (s6 - 1.0), 24.0 * p[0] * s6 * (2.0 * s6 - 1.0) / r2


def yukawa(r2, p):
    """A exp(-kappa r) / r, p = [A, kappa]."""
    r = math.sqrt(r2)
    u = p[0] * math.exp(-p[1] * r) / r
    return u, u * (1.0 + p[1] * r) / r2
'''


def write_laws(folder):
    path = folder / "laws.py"
    path.write_text(LAWS)
    return str(path)


def lj(r2, p):
    s6 = (p[1] * p[1] / r2) ** 3
    return 4.0 * p[0] * s6 * (s6 - 1.0), 24.0 * p[0] * s6 * (2.0 * s6 - 1.0) / r2


def perturbed_fcc(seed=11):
    """256 particles off the sites of an fcc lattice (rho = 0.8442) by up to 0.08."""
    a = (4 / 0.8442) ** (1 / 3)
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.array([[i, j, k] for i in range(4) for j in range(4) for k in range(4)])
    x = ((cells[:, None, :] + base[None]) * a).reshape(-1, 3)
    x += np.random.default_rng(seed).uniform(-0.08, 0.08, x.shape)
    return x % (4 * a), 4 * a


def forces(law_tables, shift=False):
    x, edge = perturbed_fcc()
    system = {"lattice": "none", "positions": x.tolist(), "velocities": np.zeros_like(x).tolist()}
    sim = Simulation(make_config(system=system, box={"edges": [edge] * 3}, run={"threads": 1},
                                 **law_tables), out=None)
    sim.setup()
    return sim.gather()["f"], sim.observe()


@pytest.mark.parametrize("shift", [False, True])
def test_lj_as_a_python_function_gives_the_lj_forces(tmp_path, shift):
    f_lj, t_lj = forces({"lj": {"pairs": [{"types": [0, 0], "epsilon": 1.3, "sigma": 0.9,
                                           "cutoff": 2.5}], "shift": shift}})
    pairs = [{"types": [0, 0], "params": [1.3, 0.9], "cutoff": 2.5}]
    name = pair_law.register(lj, "lj_script")
    for function in (write_laws(tmp_path) + ":lj", name):
        f, t = forces({"pair": {"function": function, "pairs": pairs, "shift": shift}})
        assert np.abs(f - f_lj).max() <= 1e-12 * np.abs(f_lj).max()
        assert t.epair == pytest.approx(t_lj.epair, rel=1e-13)
        assert t.press == pytest.approx(t_lj.press, rel=1e-12)


def test_two_types_take_their_own_params(tmp_path):
    x, edge = perturbed_fcc()
    types = (np.arange(len(x)) % 2).tolist()
    system = {"lattice": "none", "positions": x.tolist(), "velocities": np.zeros_like(x).tolist(),
              "types": types}
    eps = {(0, 0): 1.0, (0, 1): 0.7, (1, 1): 0.5}
    lj_pairs = [{"types": list(t), "epsilon": e, "sigma": 1.0, "cutoff": 2.5} for t, e in eps.items()]
    law_pairs = [{"types": list(t), "params": [e, 1.0], "cutoff": 2.5} for t, e in eps.items()]
    got = []
    for tables in ({"lj": {"pairs": lj_pairs}},
                   {"pair": {"function": write_laws(tmp_path) + ":lj", "pairs": law_pairs}}):
        sim = Simulation(make_config(system=system, box={"edges": [edge] * 3},
                                     run={"threads": 1}, **tables), out=None)
        sim.setup()
        got.append(sim.gather()["f"])
    assert np.abs(got[1] - got[0]).max() <= 1e-12 * np.abs(got[0]).max()


def test_one_compiled_kernel_serves_every_law(tmp_path):
    laws = write_laws(tmp_path)
    for function, params in ((":lj", [1.0, 1.0]), (":yukawa", [50.0, 2.0])):
        forces({"pair": {"function": laws + function,
                         "pairs": [{"types": [0, 0], "params": params, "cutoff": 2.5}]}})
    assert len(pair_law.law_kernel().signatures) == 1


JOB = {"system": {"lattice": "fcc", "density": 0.8442, "cells": [8, 5, 5], "temperature": 1.44,
                  "seed": 9},
       "neighbor": {"skin": 0.3}, "integrator": {"dt": 0.005}}


def run(tmp_path, tables, nranks, steps=20):
    job = tmp_path / f"job{nranks}.json"
    job.write_text(json.dumps({**JOB, **tables}))
    out = tmp_path / f"out{nranks}.npz"
    r = run_parallel("run_and_dump.py", [job, out, steps], nranks)
    assert r.returncode == 0, r.stderr[-3000:]
    return dict(np.load(out))


def test_a_law_gives_the_same_forces_on_1_2_and_3_ranks(tmp_path):
    law = {"pair": {"function": write_laws(tmp_path) + ":lj",
                    "pairs": [{"types": [0, 0], "params": [1.0, 1.0], "cutoff": 2.5}]}}
    ref = run(tmp_path, {"lj": {"pairs": [{"types": [0, 0], "cutoff": 2.5}]}}, 1)
    runs = {n: run(tmp_path, law, n) for n in (1, 2, 3)}
    for n, got in runs.items():
        assert np.array_equal(got["id"], ref["id"])
        err = np.linalg.norm(got["f0"] - ref["f0"], axis=1)
        assert np.all(err <= 1e-12 * np.linalg.norm(ref["f0"], axis=1) + 1e-12), n
        assert np.abs(got["v"] - runs[1]["v"]).max() < 1e-9, n
