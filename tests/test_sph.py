"""SPH as a fluid solver: gradient correction, hydrostatic tank, dam break, ranks, walls."""
import csv
import itertools
import json
from pathlib import Path

import numba
import numpy as np
import pytest

from dd_sph import config
from dd_sph.dam_break import experiment
from dd_sph.kernels.smoothing import spiky_gradient_factor
from dd_sph.simulation import Simulation
from conftest import NO_FILES
from mpirun import run_parallel, run_python
from test_neighbour_lists import build
from test_sph_kernels import (brute_force_correction, brute_force_forces, correction, density,
                              matrices, volumes)

JOBS = Path(__file__).resolve().parents[1] / "jobs"
COARSE_DAM = ["fluid.dx=0.0028575", "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
              "box.edges=[0.28575, 0.142875, 0.0142875]", "run.thermo_every=50"]


def test_corrected_gradient_of_a_linear_field_is_exact_on_disordered_particles():
    rng = np.random.default_rng(3)
    x = rng.random((2000, 3))
    mass = np.full(len(x), 1.0 / len(x))
    h = 0.2
    nbr, nn, *_ = build(x, len(x), h, "sorted", np.zeros(3), np.ones(3), maxn=400)
    rho, pairs = density(x, mass, nbr, nn, h)
    vol, *_ = volumes(mass, rho, rho)
    L = correction(x, vol, np.zeros(len(x), np.int8), pairs)
    grad = np.array([0.3, -1.7, 2.2])
    fval = x @ grad
    d = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(d, axis=-1)
    for i in np.flatnonzero(np.all((x > h) & (x < 1 - h), axis=1))[:50]:
        js = np.flatnonzero((r[i] < h) & (r[i] > 0))
        gW = np.array([spiky_gradient_factor(r[i, j], h) * d[i, j] for j in js])
        plain = ((mass[js] / rho[js] * (fval[js] - fval[i]))[:, None] * gW).sum(0)
        corrected = matrices(L)[i] @ plain
        assert np.allclose(corrected, grad, rtol=1e-10)
        assert not np.allclose(plain, grad, rtol=0.02)  # uncorrected it is off by several %


def test_hydrostatic_tank_pressure_and_density():
    cfg = config.load(JOBS / "hydrostatic_tank.toml", NO_FILES)
    sim = Simulation(cfg, out=None)
    sim.run(None, until=1.0)  # gravity is on fully from 0.5 s
    dx, h, rho0, g = cfg.fluid.dx, sim.model.h, cfg.sph.rho0, 9.81
    ratios, rms, worst = [], [], []
    for _ in range(20):  # average the acoustic ringing over 0.5 s
        sim.run(None, until=sim.time + 0.025)
        p = sim.gather()
        fl = p["fixed"] == 0
        y, pres, rho = p["x"][fl, 1], p["p"][fl], p["rho"][fl]
        top = np.sort(y)[-len(y) // 20:].mean() + dx / 2  # the free surface: top layer
        bottom = y < dx
        ratios.append(pres[bottom].mean() / (rho0 * g * (top - y[bottom])).mean())
        deep = y < top - h  # below the surface layer the summation has full support
        # the density of p = k (rho - rho0) = rho0 g depth
        dev = (rho[deep] - rho0 * (1.0 + g * (top - y[deep]) / cfg.sph.k)) / rho0
        rms.append(np.sqrt((dev ** 2).mean()))
        worst.append(np.abs(dev).max())
    # measured: mean ratio 1.0034, the 20 samples spread by 0.042 (the ringing), so the
    # mean's standard error is about 0.01: 3 of them. The density's deviation from the
    # hydrostatic one, measured on 1 and 2 threads (which round differently, so the
    # ringing differs): rms 0.0019 and 0.0020, the largest of about 1780 particles 0.022
    # and 0.023 (the hydrostatic rise over the depth is g H / k = 0.005).
    assert abs(np.mean(ratios) - 1.0) < 0.03, np.mean(ratios)
    assert np.mean(rms) < 0.004, np.mean(rms)
    assert np.mean(worst) < 0.03, np.mean(worst)


def test_walls_and_fluid_keep_the_brute_force_density_correction_and_forces_after_rebuilds():
    """The pairs of two fixed particles are summed once per list build, and each pair
    with a periodic image is in the list once (the pair loops add the image's share to its
    particle, ``HaloPlan.owner``); after a run with rebuilds, every local's density still
    equals sum_j m_j W(r_ij) over every particle and every periodic image of it (made here
    from the box, each with its particle's fields), walls under the fluid too, and its L
    and F the equations summed over all of them."""
    sim = Simulation(config.load(JOBS / "dam_break.toml", [*COARSE_DAM, *NO_FILES]),
                     out=None).run(300)
    assert sim.neighbors.builds > 1
    sim._rebuild()
    sim.model.compute(sim.p, sim.neighbors.nbr, sim.neighbors.first, sim.ghosts, sim.time, sim.dt)
    p, law = sim.p, sim.model
    n, nt = p.n_local, p.n_total
    assert np.count_nonzero(sim.neighbors.nbr[:sim.neighbors.first[n]] >= n) > n  # pairs with ghosts are in it
    owner = sim.ghosts.owner[:nt]  # one rank: every ghost is a periodic image of a local
    assert np.array_equal(p.id[owner], p.id[:nt]) and (owner[n:] < n).all()
    box = sim.decomposition.box  # every image within one box edge, the locals first
    shifts = sorted(itertools.product(*[(-1, 0, 1) if per else (0,) for per in box.periodic]),
                    key=lambda k: k != (0, 0, 0))
    x = np.concatenate([p.x[:n] + np.array(k) * box.edges for k in shifts])
    owner = np.tile(np.arange(n), len(shifts))
    mass, fixed, rho = p.mass[owner], p.fixed[owner], p.rho[owner]
    L = matrices(p.L[owner])
    wet = np.zeros(n, bool)
    for rows in np.array_split(np.arange(0, n, 7), 16):  # every 7th local (walls among them)
        r2 = ((x[rows, None, :] - x[None, :, :]) ** 2).sum(-1)
        w = np.where(r2 < law.h ** 2, 315.0 / (64.0 * np.pi * law.h ** 9) * (law.h ** 2 - r2) ** 3, 0.0)
        assert np.allclose(rho[rows], w @ mass, rtol=1e-12)  # poly6 summed
        wet[rows] = (r2[:, fixed == 0] < law.h ** 2).any(1)
        assert np.allclose(L[rows], brute_force_correction(x, mass / rho, fixed, law.h, rows),
                           rtol=1e-9, atol=1e-9)
        f = brute_force_forces(x, p.v[owner], mass, rho, p.p[owner], fixed, law.h, law.mu_pairs,
                               law.gravity_at(sim.time), law.alpha, law.c, False, rows, L,
                               morris=law.morris)
        assert np.allclose(p.f[rows], f, rtol=1e-9, atol=1e-9 * np.abs(f).max())
    wall = p.fixed[:n] == 1
    assert 0 < (wall & wet).sum() < wall[::7].sum()  # walls with fluid near and without


@pytest.mark.parametrize("sets", [[], ['walls.model="adami"', 'walls.free_slip=["y-"]'],
                                  ['sph.density="continuity"', "sph.kernel=\"wendland_c2\""]])
def test_an_image_row_is_read_for_its_image_fields_alone(sets):
    """A periodic image of the rank's own particle gets ``SPH.image_fields`` at a build
    (x, and what is read at its own row); every other field is read at its owner: with
    those fields of every image row made NaN (or -1), a force computation gives the
    same bits for every local."""
    sim = Simulation(config.load(JOBS / "dam_break.toml", [*COARSE_DAM, *NO_FILES, *sets]),
                     out=None).run(60)
    sim._rebuild()
    p, n, nt = sim.p, sim.p.n_local, sim.p.n_total
    images = n + np.flatnonzero(sim.ghosts.owner[n:nt] < n)  # (one rank: every ghost)
    assert len(images) == nt - n > 0.25 * n  # (the upward images of 5 periodic layers)
    fields = ("rho", "p", "f", "L", "ddelta", "grad_rho", "drho")

    def computed():
        sim.model.compute(p, sim.neighbors.nbr, sim.neighbors.first, sim.ghosts, sim.time,
                          sim.dt)
        return {k: getattr(p, k)[:n].copy() for k in fields}

    state = {k: getattr(p, k)[:nt].copy() for k in p.fields}
    clean = computed()
    for k, a in state.items():
        getattr(p, k)[:nt] = a
    others = [k for k in p.ghosted if k not in sim.model.image_fields]
    assert {"v", "rho", "p", "L", "slip", "vw"} <= set(others)
    for k in others:
        a = getattr(p, k)
        a[images] = np.nan if a.dtype.kind == "f" else -1
    poisoned = computed()
    for k in fields:
        assert np.array_equal(clean[k], poisoned[k]), k


def test_dam_break_front_follows_martin_and_moyce(tmp_path):
    out = tmp_path / "dam"
    sets = [a for s in COARSE_DAM + [f"output.dir=\"{out}\""] for a in ("--set", s)]
    r = run_python(["-m", "dd_sph", "run", JOBS / "dam_break.toml", *sets], 2, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = list(csv.DictReader(open(out / "front.csv")))
    T = np.array([float(row["T"]) for row in rows])
    Z = np.array([float(row["Z"]) for row in rows])
    assert T.max() > 3.9 and abs(Z[0] - 1.0) < 1e-9
    Te, Ze = experiment("a_2.25in")
    window = (Te >= 1.0) & (Te <= 3.0)
    err = np.interp(Te[window], T, Z) / Ze[window] - 1.0
    # measured at this resolution (dx = a / 20, 2 ranks): +2.7 %, -1.6 %, -2.5 % at
    # T = 1.22, 2.00, 2.55; 6 % is about twice the largest. (The front is insensitive to a
    # scaled pressure force, which only acts as a stiffer equation of state: with 4x the
    # pressure force it moves by under 1 %; the hydrostatic tank and the brute-force force
    # sums are what catch that.)
    assert window.sum() == 3 and np.all(np.abs(err) < 0.06), err
    assert (out / "front.png").stat().st_size > 10000
    assert "Surge front against Martin & Moyce" in r.stdout


def same_run_on_1_2_and_3_ranks(tmp_path, raw, steps):
    """The job ``raw`` run ``steps`` steps on 1, 2 and 3 ranks: the same ids, and x and v
    within 1e-9 by id; returns the 1-rank run's arrays."""
    job = tmp_path / "job.json"
    job.write_text(json.dumps(raw))
    got = {}
    for n in (1, 2, 3):
        out = tmp_path / f"out{n}.npz"
        r = run_parallel("run_and_dump.py", [job, out, steps], n)
        assert r.returncode == 0, r.stderr[-3000:]
        got[n] = dict(np.load(out))
    for n in (2, 3):
        assert np.array_equal(got[1]["id"], got[n]["id"])
        assert np.abs(got[1]["x"] - got[n]["x"]).max() < 1e-9
        assert np.abs(got[1]["v"] - got[n]["v"]).max() < 1e-9
    return got[1]


def test_sph_run_does_not_depend_on_rank_count(tmp_path):
    raw = {"sph": {"k": 400.0, "mu": 0.001},
           "fluid": {"dx": 0.0028575, "blocks": [{"lo": [0, 0, 0], "hi": [0.05715, 0.1143, 0.0142875]}]},
           "box": {"edges": [0.28575, 0.142875, 0.0142875], "periodic": [False, False, True]}}
    moved = np.abs(same_run_on_1_2_and_3_ranks(tmp_path, raw, 50)["v"]).max()
    assert moved > 1e-3  # the column has started to fall


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two Numba threads")
@pytest.mark.parametrize("sets", [[], ['walls.model="adami"', 'sph.density="continuity"',
                                       "sph.delta=0.1", 'sph.kernel="wendland_c2"']])
def test_two_threads_repeat_their_bits_and_agree_with_one_to_rounding(sets):
    """The SPH passes on two threads (two row chunks, their buffers summed in chunk order):
    the same bits in every run, whatever the scheduling, and one thread's run to
    rounding (the chunks' sums are added in another order)."""
    cfg = config.load(JOBS / "dam_break.toml", NO_FILES + COARSE_DAM + ["run.time=0.0"] + sets)

    def run(threads):
        sim = Simulation(cfg, out=None, threads=threads).run(30)
        p = sim.gather()
        return p["x"], p["v"], p["rho"], p["p"]

    one, two, again = run(1), run(2), run(2)
    for a, b, c in zip(one, two, again):
        assert np.array_equal(b, c)
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(a).max())
    assert np.abs(one[1]).max() > 1e-3  # the column has started to fall
    assert not np.array_equal(one[2], two[2])  # two chunks did sum in another order


def test_a_fluid_particle_through_a_wall_stops_the_run_with_its_id(tmp_path, capsys):
    from dd_sph.cli import main
    job = JOBS / "hydrostatic_tank.toml"
    argv = ["run", str(job), "--set", "output.dir=\"\"", "--set", "output.every=0", "--set", "sph.k=0.01",
            "--set", "sph.gravity=[-2000.0, 0.0, 0.0]", "--set", "sph.gravity_ramp=0.0",
            "--set", "run.time=0.5"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "crossed the wall at x-" in err and "particle " in err and "at step" in err


def test_fluid_placed_outside_the_tank_is_refused(capsys):
    from dd_sph.cli import main
    argv = ["run", str(JOBS / "hydrostatic_tank.toml"), "--set",
            "fluid.blocks=[{lo=[0.0, 0.0, 0.0], hi=[0.3, 0.2, 0.05]}]"]
    assert main(argv) == 2
    assert "outside the box" in capsys.readouterr().err


def test_an_obstacle_is_filled_with_wall_particles_and_fluid_may_not_enter_it(capsys):
    from dd_sph.cli import main
    base = config.load(JOBS / "hydrostatic_tank.toml", NO_FILES)
    n0 = Simulation(base, out=None).gather()["fixed"].sum()
    block = ["walls.obstacles=[{lo=[0.1, 0.25, 0.0], hi=[0.15, 0.28, 0.05]}]"]
    sim = Simulation(config.load(JOBS / "hydrostatic_tank.toml", [*NO_FILES, *block]), out=None)
    assert sim.gather()["fixed"].sum() - n0 == 5 * 3 * 5
    argv = ["run", str(JOBS / "hydrostatic_tank.toml"), "--set",
            "walls.obstacles=[{lo=[0.1, 0.1, 0.0], hi=[0.15, 0.15, 0.05]}]"]
    assert main(argv) == 2
    assert "inside obstacle 0" in capsys.readouterr().err


def test_a_wall_crossing_is_caught_at_the_step_it_happens_not_at_the_next_rebuild():
    from dd_sph.errors import UserError
    sim = Simulation(config.load(JOBS / "hydrostatic_tank.toml", NO_FILES), out=None)
    sim.run(3)
    p = sim.p
    i = int(np.flatnonzero((p.fixed[:p.n_local] == 0) & (p.x[:p.n_local, 0] < 0.006))[0])
    p.x[i, 0] = -0.0005
    sim.neighbors.x_built[i] = p.x[i]  # as if it had moved there since the last build: no rebuild is due
    with pytest.raises(UserError, match=f"particle {p.id[i]} crossed the wall at x- at step 4"):
        sim.run(1)
