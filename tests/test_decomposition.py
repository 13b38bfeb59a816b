"""The same job on 1, 2 and 3 ranks: same particles by id; ids conserved; abort on error."""
import json
import time

import numpy as np
import pytest

from mpirun import mpiexec, run_parallel, run_python

LJ = {"system": {"lattice": "fcc", "density": 0.8442, "cells": [8, 5, 5], "temperature": 1.44,
                 "seed": 9},
      "lj": {"pairs": [{"types": [0, 0], "cutoff": 2.5}]},
      "neighbor": {"skin": 0.3}, "integrator": {"dt": 0.005}}

HOT_GAS = {"system": {"lattice": "bcc", "density": 0.2, "cells": [6, 3, 3], "temperature": 8.0,
                      "seed": 5},
           "lj": {"pairs": [{"types": [0, 0], "cutoff": 2.5}]},
           "neighbor": {"skin": 0.3}, "integrator": {"dt": 0.004}}


def run(tmp_path, cfg, nranks, steps, extra=()):
    job = tmp_path / "job.json"
    job.write_text(json.dumps(cfg))
    out = tmp_path / f"out{nranks}.npz"
    r = run_parallel("run_and_dump.py", [job, out, steps, *extra], nranks)
    assert r.returncode == 0, r.stderr[-3000:]
    return dict(np.load(out))


def min_image(d, edges):
    return d - np.round(d / edges) * edges


@pytest.fixture(scope="module")
def lj_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lj")
    return {n: run(tmp, LJ, n, 100) for n in (1, 2, 3)}


@pytest.mark.parametrize("nranks", [2, 3])
def test_forces_at_a_rebuild_do_not_depend_on_rank_count(lj_runs, nranks):
    ref, got = lj_runs[1], lj_runs[nranks]
    assert np.array_equal(ref["id"], got["id"])
    err = np.linalg.norm(got["f0"] - ref["f0"], axis=1)
    assert np.all(err <= 1e-12 * np.linalg.norm(ref["f0"], axis=1) + 1e-14)


@pytest.mark.parametrize("nranks", [2, 3])
def test_positions_after_100_steps_do_not_depend_on_rank_count(lj_runs, nranks):
    ref, got = lj_runs[1], lj_runs[nranks]
    assert ref["builds"] > 2  # the run went through several rebuilds and migrations
    assert np.abs(min_image(got["x"] - ref["x"], ref["edges"])).max() < 1e-9
    assert np.abs(got["v"] - ref["v"]).max() < 1e-9
    assert np.allclose(got["epair"], ref["epair"], rtol=1e-10, atol=0)


@pytest.mark.parametrize("nranks", [2, 3])
def test_hot_gas_conserves_the_id_set_across_many_crossings(tmp_path, nranks):
    got = run(tmp_path, HOT_GAS, nranks, 1000)  # the script checks the id set at each rebuild
    assert got["builds"] > 50
    assert got["sent"] > 100, got["sent"]  # many slab crossings happened
    assert np.array_equal(np.sort(got["id"]), np.arange(got["natoms"]))


def test_an_exception_on_one_rank_ends_the_whole_job(tmp_path):
    job = tmp_path / "job.json"
    job.write_text(json.dumps(LJ))
    t0 = time.monotonic()
    r = run_parallel("run_and_dump.py", [job, tmp_path / "x.npz", 100, "raise-on-rank", 1], 2,
                     timeout=60)
    assert time.monotonic() - t0 < 30
    assert r.returncode != 0
    assert "[rank 1]" in r.stderr and "deliberate failure on rank 1" in r.stderr


def test_a_rank_count_without_a_fitting_grid_stops_with_the_counts_that_fit(tmp_path):
    """13.44 x 8.40 x 8.40 (sigma) with a ghost width of 2.8: 5 ranks have no grid (5 slabs
    of 2.69), 4 and 6 have ([2, 2, 1], [3, 2, 1]); 4 x 2 x 2 bricks at most (8.40 / 3 < 2.8)."""
    (tmp_path / "job.toml").write_text("""
[system]
cells = [8, 5, 5]
[lj]
pairs = [{types = [0, 0], cutoff = 2.5}]
[run]
steps = 10
""")
    r = run_python(["-m", "dd_sph", "run", tmp_path / "job.toml"], 5, timeout=120)
    assert r.returncode == 2, r.stderr[-3000:]
    assert ("bricks must be at least the ghost width 2.8 (cutoff + skin) wide: no grid of 5 "
            "ranks fits this box; 4 or 6 ranks do, at most 16 (slabs along x: at most 4)"
            in r.stderr), r.stderr
    assert r.stderr.count("ERROR") == 1


@pytest.mark.parametrize("nranks", [1, 2])
def test_a_particle_jumping_a_slab_stops_the_run_on_every_rank(tmp_path, nranks):
    (tmp_path / "job.toml").write_text("""
[system]
lattice = "none"
positions = [[1.0, 3.0, 3.0], [7.0, 3.0, 3.0], [10.0, 3.0, 3.0]]
velocities = [[4000.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
[box]
edges = [13.0, 6.0, 6.0]
[run]
steps = 5
""")
    r = run_python(["-m", "dd_sph", "run", tmp_path / "job.toml"], nranks, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "particle 0 moved farther than one slab" in r.stderr
    assert "at step 1" in r.stderr
    assert r.stderr.count("ERROR") == 1  # rank 0 speaks for all


LIBRARY = """
import runpy, sys
import numpy as np
ns = runpy.run_path(sys.argv[1], run_name="__main__")
sim, t = ns["sim"], ns["last"]
if ns["particles"] is not None:
    p = ns["particles"]
    np.savez(sys.argv[2], id=p["id"], x=p["x"], v=p["v"], f=p["f"], edges=sim.box.edges,
             thermo=[t.temp, t.epair, t.press])
"""


def lj_forces_by_brute_force(x, edges, cutoff, rows=256):
    """F_i = sum_j 24 (2 r^-14 - r^-8) d_ij over all minimum images within the cutoff
    (epsilon = sigma = 1), and E_pair / N = sum_{i<j} 4 (r^-12 - r^-6) / N, with numpy."""
    f, e = np.zeros_like(x), 0.0
    for lo in range(0, len(x), rows):
        d = min_image(x[lo:lo + rows, None, :] - x[None, :, :], edges)
        r2 = (d ** 2).sum(-1)
        inside = (r2 < cutoff ** 2) & (r2 > 0)
        ir2 = np.where(inside, 1.0 / np.where(inside, r2, 1.0), 0.0)
        ir6 = ir2 ** 3
        f[lo:lo + rows] = ((24.0 * (2.0 * ir6 * ir6 - ir6) * ir2)[..., None] * d).sum(1)
        e += 0.5 * (4.0 * (ir6 * ir6 - ir6)).sum()
    return f, e / len(x)


def test_library_script_runs_the_same_on_one_and_two_ranks(tmp_path):
    from pathlib import Path
    script = Path(__file__).resolve().parents[1] / "examples" / "lj_script.py"
    got = {}
    for n in (1, 2):
        r = run_python(["-c", LIBRARY, script, tmp_path / f"lib{n}.npz"], n)
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.count("Step") == 1  # thermo printed by rank 0 only
        assert r.stdout.count("first particle:") == 1
        got[n] = dict(np.load(tmp_path / f"lib{n}.npz"))
    one, two = got[1], got[2]
    assert np.array_equal(one["id"], np.arange(2048)) and np.array_equal(two["id"], one["id"])
    # 200 steps of a Bussi-thermostatted liquid: the order of the force sums differs
    # between the rank counts, and the rounding differences grow; measured max |dx|
    # 1.8e-13, |dv| 2.1e-12, |dF| 7.6e-11 (|F| up to 140), T, E_pair, P 1.8e-14 relative:
    # bounds about 10x that (a lost or doubled pair would be off by ~1e-3 or more)
    assert np.abs(min_image(two["x"] - one["x"], one["edges"])).max() < 2e-12
    assert np.abs(two["v"] - one["v"]).max() < 2e-11
    assert np.abs(two["f"] - one["f"]).max() < 1e-9
    assert np.allclose(two["thermo"], one["thermo"], rtol=2e-13, atol=0)
    # the final state's forces and E_pair / N against a numpy sum over minimum images
    # (LJ truncated at 2.5, unshifted, no tail: the example's settings); measured
    # 6.5e-15 of max |F| and 6.8e-15 relative for E_pair / N, rounding: bounds 15x that
    f, epair = lj_forces_by_brute_force(one["x"], one["edges"], 2.5)
    assert np.abs(one["f"] - f).max() < 1e-13 * np.abs(f).max()
    assert one["thermo"][1] == pytest.approx(epair, rel=1e-13)
    assert np.abs(f).max() > 10.0  # a dense liquid: large forces


THREADS = """
import numba
from dd_sph import config
from dd_sph.simulation import Simulation
cfg = config.from_dict({"system": {"cells": [8, 4, 4]}, "run": {"threads": %d}})
sim = Simulation(cfg, threads=%s, out=None)
counts = sim.comm.gather(numba.get_num_threads())
if sim.comm.rank == 0:
    print("threads", *counts)
"""


@pytest.mark.parametrize("nranks, job, cli, expect", [
    (1, 0, None, 2), (2, 0, None, 1),  # default: the node's cores divided by its ranks
    (2, 2, None, 2), (1, 2, 1, 1),     # the job file, and the command line over it
])
def test_threads_per_rank(nranks, job, cli, expect):
    import os
    if (os.cpu_count() or 1) < 2:
        pytest.skip("needs 2 cores")
    r = run_python(["-c", THREADS % (job, cli)], nranks, NUMBA_NUM_THREADS="2",
                   mpiexec_args=["--bind-to", "none"] if "openmpi" in mpiexec() else [])
    assert r.returncode == 0, r.stderr[-2000:]
    got = [line for line in r.stdout.splitlines() if line.startswith("threads")]
    assert got == ["threads" + f" {expect}" * nranks]


@pytest.mark.parametrize("nranks", [2, 3])
def test_leaving_through_a_wall_stops_every_rank_with_one_message(tmp_path, nranks):
    (tmp_path / "job.toml").write_text("""
[system]
lattice = "none"
positions = [[1.0, 3.0, 3.0], [5.0, 3.0, 3.0], [9.0, 3.0, 3.0]]
velocities = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [60.0, 0.0, 0.0]]
[box]
edges = [10.0, 6.0, 6.0]
periodic = [false, true, true]
[lj]
[[lj.pairs]]
types = [0, 0]
cutoff = 1.2
[neighbor]
skin = 0.3
[run]
steps = 20
thermo_every = 1
""")
    r = run_python(["-m", "dd_sph", "run", tmp_path / "job.toml"], nranks, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "particle 2 left the non-periodic box through x+ at step" in r.stderr
    assert r.stderr.count("ERROR") == 1
    assert r.stdout.count("Step") == 1  # thermo header from rank 0 only


def test_a_particle_jumping_a_brick_along_y_stops_the_run_with_its_id(tmp_path):
    """On the grid [1, 2, 1] the jump check watches y, the dimension that is cut."""
    (tmp_path / "job.toml").write_text("""
[system]
lattice = "none"
positions = [[3.0, 1.0, 3.0], [3.0, 7.0, 3.0], [3.0, 10.0, 3.0]]
velocities = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 4000.0, 0.0]]
[box]
edges = [6.0, 13.0, 6.0]
[decomposition]
grid = [1, 2, 1]
[run]
steps = 5
""")
    r = run_python(["-m", "dd_sph", "run", tmp_path / "job.toml"], 2, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "particle 2 moved farther than one brick (6.5) along y" in r.stderr, r.stderr
    assert r.stderr.count("ERROR") == 1
