"""A model registered at run time from outside the package (tests/plugins/yukawa.py) runs
end to end: its own table is checked, its forces match a brute-force sum, and on 1 and
2 ranks it writes thermo rows, an H5MD trajectory and checkpoints that restart bit for
bit."""
import csv
import math
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mpirun import run_python

PLUGINS = Path(__file__).parent / "plugins"
sys.path.insert(0, str(PLUGINS))
CLI = PLUGINS / "dd_sph_with_yukawa.py"

JOB = """\
[yukawa]
A = 50.0
kappa = 2.0
cutoff = 2.5

[system]
lattice = "fcc"
density = 0.8442
cells = [4, 4, 4]
temperature = 1.0

[integrator]
dt = 0.002

[run]
steps = 200
thermo_every = 50
threads = 1

[output]
every = 50

[checkpoint]
every = 100
"""


@pytest.fixture
def yukawa_model():
    """The model registered in this process for the test, and unregistered after it."""
    from dd_sph.models import REGISTRY
    import yukawa
    REGISTRY[yukawa.Yukawa.name] = yukawa.Yukawa
    yield yukawa
    REGISTRY.pop(yukawa.Yukawa.name)


def _cli(args, nranks):
    return run_python([CLI, *args], nranks, timeout=300, PYTHONPATH=str(PLUGINS))


def test_its_own_table_is_validated(tmp_path):
    job = tmp_path / "job.toml"
    job.write_text(JOB)
    for override, message in (("yukawa.kappa=-1.0", "yukawa.kappa = -1.0: must be > 0"),
                              ("yukawa.kapa=1.0", "unknown key 'yukawa.kapa' (did you mean "
                                                  "'kappa'?)"),
                              ("lj.shift=true", "both [lj] and [yukawa] are given")):
        r = _cli(["run", job, "--set", override, "--set", f"output.dir=\"{tmp_path / 'o'}\""], 1)
        assert r.returncode == 2, r.stderr
        assert message in r.stderr, r.stderr


def test_forces_and_energy_match_the_brute_force_sum(yukawa_model):
    from dd_sph import config
    from dd_sph.simulation import Simulation
    cfg = config.from_dict({"yukawa": {"A": 50.0, "kappa": 2.0, "cutoff": 2.5},
                            "system": {"lattice": "fcc", "density": 0.8442, "cells": [4, 4, 4],
                                       "temperature": 1.0}, "run": {"threads": 1}})
    sim = Simulation(cfg, out=None)
    sim.run(20)  # off the lattice
    g = sim.gather()
    ref_f, ref_u = yukawa_model.brute_force(g["x"], sim.box.edges, 50.0, 2.0, 2.5)
    assert np.abs(g["f"] - ref_f).max() < 1e-10 * np.abs(ref_f).max()
    t = sim.history[-1]
    assert t.epair == pytest.approx(ref_u / sim.natoms, rel=1e-12)
    assert [c.header for c in t.columns][:4] == ["Step", "Time", "Temp", "E_pair"]


def _thermo(folder):
    with open(folder / "thermo.csv") as f:
        return list(csv.DictReader(f))


def _positions(folder):
    """The last frame's positions by id, from every segment of the trajectory."""
    last = sorted(folder.glob("trajectory.*.h5"))[-1]
    with h5py.File(last, "r") as f:
        part = f["particles/all"]
        ids = part["id"][:]
        x = part["position/value"][-1]
        obs = sorted(f["observables"])
    return x[np.argsort(ids)], obs


@pytest.mark.parametrize("nranks", [1, 2])
def test_runs_end_to_end_and_restarts_bit_for_bit(tmp_path, nranks):
    job = tmp_path / "job.toml"
    job.write_text(JOB)
    whole, part = tmp_path / "whole", tmp_path / "part"
    r = _cli(["run", job, "--quiet", "--set", f"output.dir=\"{whole}\""], nranks)
    assert r.returncode == 0, r.stderr
    r = _cli(["run", job, "--quiet", "--set", f"output.dir=\"{part}\"", "--set", "run.steps=100"],
             nranks)
    assert r.returncode == 0, r.stderr
    r = _cli(["run", job, "--quiet", "--set", f"output.dir=\"{part}\"", "--restart",
              part / "checkpoint.h5"], nranks)
    assert r.returncode == 0, r.stderr
    rows = _thermo(whole)
    assert list(rows[0]) == ["step", "time", "temp", "epair", "ke", "etotal", "press", "natoms",
                             "imbalance"]
    assert [int(row["step"]) for row in rows] == [0, 50, 100, 150, 200]
    assert rows == _thermo(part)  # the restarted run is the uninterrupted one
    x_whole, observables = _positions(whole)
    x_part, _ = _positions(part)
    assert np.array_equal(x_whole, x_part)
    assert observables == ["kinetic_energy", "potential_energy", "pressure", "temperature",
                           "total_energy"]
    energy = np.array([float(row["etotal"]) for row in rows])
    # NVE: conserved (measured drift 1.5e-4, a tenth of this, against a kinetic energy of 1.5)
    assert np.abs(energy - energy[0]).max() < 1e-3 * float(rows[0]["ke"])
    assert math.isfinite(float(rows[-1]["press"]))


def test_one_and_two_ranks_agree_by_id(tmp_path):
    job = tmp_path / "job.toml"
    job.write_text(JOB)
    runs = []
    for nranks in (1, 2):
        out = tmp_path / f"n{nranks}"
        r = _cli(["run", job, "--quiet", "--set", f"output.dir=\"{out}\""], nranks)
        assert r.returncode == 0, r.stderr
        runs.append(_positions(out)[0])
    assert np.abs(runs[0] - runs[1]).max() < 1e-9
