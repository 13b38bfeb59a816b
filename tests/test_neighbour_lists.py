"""Cell lists and Verlet lists against an O(N^2) brute force."""
import json
import sys

import numba
import numpy as np
import pytest

from dd_sph import checks
from dd_sph.kernels.cells import CELL_INT, cell_index, grid_shape, linked_cells, sorted_cells
from dd_sph.integrate import verlet_first_half
from dd_sph.kernels.verlet import BLOCK, first_moved_beyond, single_precision_slack, verlet_list
from dd_sph.comm import HaloPlan
from dd_sph.simulation import Simulation
from conftest import make_config, random_positions
from mpirun import SCRIPTS, run_parallel

sys.path.insert(0, str(SCRIPTS))
import nbr_lists_cover  # noqa: E402  (the brute-force check of whole runs, any ranks)


def brute_half_pairs(x, nlocal, rlist):
    """Pairs (i, j), i local, with |x_i - x_j| < rlist: local pairs once (i < j), ghosts always."""
    d2 = ((x[:nlocal, None, :] - x[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero(d2 < rlist ** 2)
    keep = (i != j) & ((j >= nlocal) | (j > i))
    return sorted(zip(i[keep].tolist(), j[keep].tolist()))


def list_pairs(nbr, first, nlocal):
    return sorted((i, int(nbr[k])) for i in range(nlocal) for k in range(first[i], first[i + 1]))


def build(x, nlocal, rlist, layout, lo, hi, maxn=200, reach=1):
    n = len(x)
    nc, width = grid_shape(lo, hi, rlist, reach)
    ncells = int(np.prod(nc))
    cell = np.empty(n, dtype=CELL_INT)
    cell_index(x, n, np.asarray(lo, float), width, nc, cell)
    head = np.empty(ncells, dtype=CELL_INT)
    nxt = np.empty(n, dtype=CELL_INT)
    start, gstart = np.empty(ncells + 1, dtype=CELL_INT), np.empty(ncells + 1, dtype=CELL_INT)
    order, gorder = np.empty(nlocal, dtype=CELL_INT), np.empty(n - nlocal, dtype=CELL_INT)
    if layout == "linked":
        linked_cells(cell, n, ncells, head, nxt)
    else:
        sorted_cells(cell, 0, nlocal, ncells, start, order)
        sorted_cells(cell, nlocal, n, ncells, gstart, gorder)
    nbr, first, width = verlet_list(x, nlocal, cell, nc, reach, layout == "linked", head, nxt,
                                    start, order, gstart, gorder, rlist ** 2, maxn)
    most = int(np.diff(first).max(initial=0))
    return nbr, first, most, cell, (head, nxt, start, order, ncells)


def in_cell_order(x, nlocal, lo, hi, rlist, reach):
    """The locals reordered by cell (stable), as the simulation keeps them."""
    nc, width = grid_shape(lo, hi, rlist, reach)
    cell = np.empty(nlocal, dtype=CELL_INT)
    cell_index(x, nlocal, np.asarray(lo, float), width, nc, cell)
    return np.concatenate([x[:nlocal][np.argsort(cell, kind="stable")], x[nlocal:]])


@pytest.mark.parametrize("reach", [1, 2, 3])
@pytest.mark.parametrize("layout", ["linked", "sorted", "sorted, locals by cell"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_verlet_kernel_equals_brute_force(layout, seed, reach):
    edges = np.array([7.3, 6.1, 9.0])
    rlist = 1.7
    x = random_positions(600, edges, seed)
    # particles exactly on cell faces and on the grid edges
    _, width = grid_shape(np.zeros(3), edges, rlist, reach)
    x[:20] = np.floor(x[:20] / width) * width
    x[20] = 0.0
    x[21] = edges * (1 - 1e-16)
    nlocal = 450  # the rest play ghosts: always paired, never paired among themselves
    if layout == "sorted, locals by cell":  # the build's j > i ranges (locals in index order)
        x, layout = in_cell_order(x, nlocal, np.zeros(3), edges, rlist, reach), "sorted"
    nbr, first, most, *_ = build(x, nlocal, rlist, layout, np.zeros(3), edges, reach=reach)
    assert first[nlocal] <= len(nbr)
    assert list_pairs(nbr, first, nlocal) == brute_half_pairs(x, nlocal, rlist)


@pytest.mark.parametrize("by_cell", [False, True])
def test_rows_longer_than_the_scratch_grow_it_and_lose_nothing(by_cell):
    x = random_positions(300, [4.0, 4.0, 4.0], 5)
    if by_cell:
        x = in_cell_order(x, 300, np.zeros(3), np.full(3, 4.0), 1.5, 1)
    nbr, first, most, *_ = build(x, 300, 1.5, "sorted", np.zeros(3), np.full(3, 4.0), maxn=3)
    full = brute_half_pairs(x, 300, 1.5)
    counts = np.bincount([i for i, _ in full], minlength=300)
    assert most == counts.max() > 3
    assert np.array_equal(np.diff(first), counts)
    assert list_pairs(nbr, first, 300) == full


def test_a_list_of_many_blocks_is_exact():
    """More rows than one build block, in a flat array that has to grow as it fills."""
    edges = np.full(3, 16.0)
    x = random_positions(3 * BLOCK + 123, edges, 8)
    nlocal = 2 * BLOCK + 77
    x = in_cell_order(x, nlocal, np.zeros(3), edges, 1.2, 2)
    nbr, first, *_ = build(x, nlocal, 1.2, "sorted", np.zeros(3), edges, maxn=4, reach=2)
    assert list_pairs(nbr, first, nlocal) == brute_half_pairs(x, nlocal, 1.2)


def test_parallel_linked_list_holds_each_particle_once_in_its_cell():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 Numba threads")
    numba.set_num_threads(2)
    try:
        x = random_positions(20000, [10.0, 10.0, 10.0], 7)
        nbr, nn, most, cell, (head, nxt, _, _, ncells) = build(
            x, 10, 1.0, "linked", np.zeros(3), np.full(3, 10.0))
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    seen = np.zeros(len(x), dtype=int)
    for c in range(ncells):
        j = head[c]
        while j >= 0:
            assert cell[j] == c
            seen[j] += 1
            j = nxt[j]
    assert np.all(seen == 1)


def test_sorted_cells_is_a_stable_counting_sort():
    cell = np.random.default_rng(3).integers(0, 50, 1000).astype(CELL_INT)
    start = np.empty(51, dtype=CELL_INT)
    order = np.empty(1000, dtype=CELL_INT)
    sorted_cells(cell, 0, 1000, 50, start, order)
    assert np.array_equal(order, np.argsort(cell, kind="stable"))
    assert np.array_equal(np.diff(start), np.bincount(cell, minlength=50))
    part = np.empty(600, dtype=CELL_INT)  # a range of the particles (the ghosts)
    sorted_cells(cell, 400, 1000, 50, start, part)
    assert np.array_equal(part, 400 + np.argsort(cell[400:], kind="stable"))
    assert np.array_equal(np.diff(start), np.bincount(cell[400:], minlength=50))


@pytest.mark.parametrize("cells", [None, 5, 2])
@pytest.mark.parametrize("id_offset, id_step", [(0, 1), (-50, 3), (-2 ** 61, 2 ** 51)])
def test_locals_are_put_in_cell_then_id_order(id_offset, id_step, cells):
    # the last ids are far apart (a key cell * span + id would not fit 63 bits); the list's
    # grid holds under one local a cell, 5 x 5 x 5 about 24 (put in id order by insertion,
    # from a random order at first), 2 x 2 x 2 about 375 (by a sort of their ids)
    from dd_sph.comm import Comm
    from dd_sph.config import NeighborConfig
    from dd_sph.domain import Box
    from dd_sph.neighbor import NeighborList
    from dd_sph.particles import Particles
    rng = np.random.default_rng(8)
    n, lo, hi = 3000, np.zeros(3), np.full(3, 10.0)
    ids = id_offset + id_step * rng.permutation(n).astype(np.int64)
    p = Particles.from_arrays(ids, np.zeros(n, np.int32), rng.uniform(0.0, 10.0, (n, 3)),
                              rng.normal(size=(n, 3)), np.ones(n))
    box = Box(lo, hi, (False, False, False))
    nl = NeighborList(Comm(), NeighborConfig(), 1.2, 0.2, box, newton=False)
    nc, width = nl.grid(lo, hi, n)
    if cells is not None:
        nc, width = np.full(3, cells), (hi - lo) / cells
    for _ in range(2):  # from a random order, then from the order of the last build
        before = {k: dict(zip(p.id.tolist(), getattr(p, k)[:n].tolist())) for k in ("x", "v")}
        nl.order_locals(p, lo, width, nc)
        cell = np.empty(n, dtype=CELL_INT)
        cell_index(p.x, n, lo, width, nc, cell)
        assert np.array_equal(np.lexsort((p.id[:n], cell)), np.arange(n))
        for k in ("x", "v"):  # the rows moved whole
            assert all(getattr(p, k)[i].tolist() == before[k][p.id[i]] for i in range(n))
        p.x[:n] += rng.normal(scale=0.3, size=(n, 3)).clip(-0.5, 0.5)


def min_image_directed_pairs(x, ids, edges, rlist):
    d = x[:, None, :] - x[None, :, :]
    d -= np.round(d / edges) * edges
    i, j = np.nonzero(((d ** 2).sum(-1) < rlist ** 2) & ~np.eye(len(x), dtype=bool))
    return sorted(zip(ids[i].tolist(), ids[j].tolist()))


def simulation_directed_pairs(sim):
    """Every (id_i, id_j) the lists of a Simulation hold, local pairs in both directions."""
    p, out = sim.p, []
    for i in range(p.n_local):
        for k in range(sim.neighbors.first[i], sim.neighbors.first[i + 1]):
            j = sim.neighbors.nbr[k]
            out.append((int(p.id[i]), int(p.id[j])))
            if j < p.n_local:
                out.append((int(p.id[j]), int(p.id[i])))
    return sorted(out)


@pytest.mark.parametrize("layout", ["linked", "sorted"])
@pytest.mark.parametrize("seed", [11, 12])
def test_periodic_lists_equal_minimum_image_brute_force(layout, seed):
    rc, skin = 1.2, 0.3
    L = 2 * (rc + skin) * (1 + 1e-9)  # only just larger than 2 (r_c + skin)
    edges = np.array([L, L * 1.3, L])
    x = random_positions(220, edges, seed)
    x[0] = [0.0, 0.0, 0.0]  # box corner
    x[1] = edges * (1 - 1e-15)  # just inside the far corner
    x[2] = [edges[0] / 2, 0.0, edges[2] * (1 - 1e-15)]  # on faces
    cfg = make_config(system={"lattice": "none", "positions": x.tolist(), "temperature": 0.0},
                      box={"edges": edges.tolist()},
                      lj={"pairs": [{"types": [0, 0], "cutoff": rc}]},
                      neighbor={"skin": skin, "cell_list": layout})
    sim = Simulation(cfg, out=None)
    sim.neighbors._maxn = 4  # force the overflow path: grown and rebuilt, never truncated
    sim.setup()
    assert sim.neighbors._maxn > 4
    ids = np.arange(len(x))
    got = simulation_directed_pairs(sim)
    assert len(got) == len(set(got))
    assert got == min_image_directed_pairs(x, ids, edges, rc + skin)


@pytest.mark.parametrize("layout", ["linked", "sorted"])
def test_a_newton_list_holds_every_pair_once_over_locals_and_ghosts(layout):
    """With ``newton`` (the SPH law's list) a pair of a local and a periodic image of
    another is found once, from the row whose image's shift points up (the others are left
    out of the cell list, ``HaloPlan.mirrored``): every minimum-image pair is in the list
    exactly once."""
    rc, skin = 1.2, 0.3
    edges = np.array([3.1, 3.9, 3.05])
    x = random_positions(300, edges, 21)
    cfg = make_config(system={"lattice": "none", "positions": x.tolist(), "temperature": 0.0},
                      box={"edges": edges.tolist()},
                      lj={"pairs": [{"types": [0, 0], "cutoff": rc}]},
                      neighbor={"skin": skin, "cell_list": layout})
    sim = Simulation(cfg, out=None)
    sim.neighbors.newton = True
    sim.halo = HaloPlan(sim.comm, sim.decomposition, sim.rlist, newton=True)
    sim._rebuild()
    assert sim.halo.unmirrored_from == 0  # (one rank: half the images are never made)
    p = sim.p
    got = sorted((min(a, b), max(a, b)) for a, b in
                 ((int(p.id[i]), int(p.id[sim.neighbors.nbr[k]])) for i in range(p.n_local)
                  for k in range(sim.neighbors.first[i], sim.neighbors.first[i + 1])))
    ghost_pairs = sum(int(np.count_nonzero(sim.neighbors.nbr[sim.neighbors.first[i]:sim.neighbors.first[i + 1]] >= p.n_local))
                      for i in range(p.n_local))
    assert ghost_pairs > 100  # pairs across the periodic faces are in it
    expect = [(a, b) for a, b in min_image_directed_pairs(x, np.arange(len(x)), edges, rc + skin)
              if a < b]
    assert got == expect


def _melt(every, check, temperature=1.44):
    from conftest import make_config
    from dd_sph.simulation import Simulation

    cfg = make_config(system={"lattice": "fcc", "density": 0.8442, "cells": [6, 6, 6],
                              "temperature": temperature},
                      neighbor={"skin": 0.3, "every": every, "check": check},
                      run={"thermo_every": 0})
    return Simulation(cfg, out=None).run(200)


def test_every_20_without_check_rebuilds_on_schedule_and_counts_late_builds():
    """LAMMPS bench/in.lj's neigh_modify every 20 check no: builds at steps 20, 40, ...;
    a hot melt moves skin/2 sooner, and those builds are counted as dangerous."""
    sim = _melt(20, False)
    assert sim.neighbors.builds == 10
    assert sim.neighbors.dangerous > 0


def test_rare_checks_give_the_same_run_when_nothing_moves_far():
    """Checked every 5 steps, a cold solid (nobody moves skin/2) gives the every-step run."""
    a, b = _melt(5, True, 0.05), _melt(1, True, 0.05)
    assert a.neighbors.builds == b.neighbors.builds == 0
    # (no build was needed: nobody is farther than skin/2 from its lattice site)
    x, a_ = np.asarray(a.gather()["x"]), a.box.edges
    d = x - Simulation(a.cfg, out=None).gather()["x"]
    d -= np.round(d / a_) * a_
    assert np.linalg.norm(d, axis=1).max() < 0.5 * a.skin
    assert np.array_equal(a.gather()["x"], b.gather()["x"])


def test_rebuild_test_on_float32_build_positions_never_underestimates_a_displacement():
    """Built positions are kept in float32: the displacement measured against them plus
    the slack bounds the true one, at coordinates up to 1e4 (brute force in float64)."""
    rng = np.random.default_rng(5)
    extent = 1.0e4
    x0 = rng.uniform(-extent, extent, (20000, 3))
    x = x0 + rng.normal(0.0, 1e-3, x0.shape)
    true = np.sqrt(((x - x0) ** 2).sum(axis=1))
    x32 = x0.astype(np.float32)
    seen = np.sqrt(((x - x32) ** 2).sum(axis=1))
    slack = single_precision_slack(extent)
    assert np.all(seen + slack >= true)
    assert np.abs(seen - true).max() > 0.1 * slack  # the rounding is there; the bound is tight
    still = np.zeros_like(x)  # (the scan of a step that moves nothing)
    d2 = verlet_first_half(x, still, still, still, np.ones(len(x)), x32, len(x), 0.0, False)[2]
    assert d2 == pytest.approx((seen ** 2).max(), rel=1e-12)


@pytest.mark.parametrize("kernel", [0, 1])
@pytest.mark.parametrize("integrator", ["verlet", "euler"])
def test_the_step_scan_finds_the_first_non_finite_rows_and_the_largest_displacement(
        integrator, kernel):
    """The scan made in the integrator's first pass, serial and threaded (``kernel``):
    the first row with a non-finite force, the first with a non-finite new position,
    max |x - x0|^2 over the new positions (numpy's figures); fixed rows of the Euler step
    do not move but are scanned."""
    from dd_sph.integrate import _EULER, _FIRST_HALF
    rng = np.random.default_rng(8)
    x0 = rng.uniform(0.0, 1.0, (1000, 3))
    x32 = x0.astype(np.float32)
    mass, dt = rng.uniform(0.5, 2.0, 1000), 1e-3
    fixed = (np.arange(1000) % 7 == 0).astype(np.int8)

    def scan(f, n):
        x, v = x0.copy(), rng.normal(size=x0.shape)
        if integrator == "verlet":
            found = _FIRST_HALF[kernel](x, v, v, f, mass, x32, n, dt, False)
        else:
            found = _EULER[kernel](x, v, f, mass, fixed, x32, n, dt)
            assert np.array_equal(x[fixed != 0], x0[fixed != 0])
        return found, ((x[:n] - x32[:n]) ** 2).sum(axis=1).max()

    f = rng.normal(size=x0.shape)
    found, most = scan(f, 1000)
    assert found == (1000, 1000, most) and most > 0.0
    f[[701, 300], [1, 2]] = [np.nan, -np.inf]
    f[[900, 600], [0, 1]] = [np.inf, np.nan]  # (and the positions these move to)
    assert scan(f, 1000)[0][:2] == (300, 300)
    f[300] = 0.0
    assert scan(f, 1000)[0][:2] == (600, 600)
    f[:] = 0.0
    found = _FIRST_HALF[kernel](x0.copy(), np.zeros_like(x0), x0, f, mass, x32, 1000, dt, False)
    assert found[:2] == (1000, 1000)
    x = x0.copy()
    x[[900, 600], [0, 1]] = [np.inf, np.nan]
    found = _FIRST_HALF[kernel](x, np.zeros_like(x0), x0, f, mass, x32, 1000, dt, False)
    assert found[:2] == (1000, 600)
    x = x0.copy()
    x[[900, 600], [0, 1]] = [np.inf, np.nan]
    assert _FIRST_HALF[kernel](x, np.zeros_like(x0), x0, f, mass, x32, 500, dt,
                               False)[:2] == (500, 500)  # (n: none among the first n)
    assert verlet_first_half(x0.copy(), np.zeros_like(x0), x0, f, mass, x32, 1000, dt,
                             False)[:2] == (-1, -1)


def test_first_moved_beyond_finds_the_first_particle_past_the_limit():
    x0 = np.zeros((6, 3))
    x = x0.copy()
    x[[2, 4], 0] = [-0.6, 0.7]
    x[1, 1] = 5.0  # along y: not looked at
    assert first_moved_beyond(x, x0.astype(np.float32), 6, 0, 0.5) == 2
    assert first_moved_beyond(x, x0.astype(np.float32), 6, 0, 0.7) == -1


# ---------------------------------------------------------------- lists along whole runs
def _grain_gas():
    """96 grains on a lattice in a periodic box, no gravity, random velocities of 1 m/s."""
    sites = np.stack(np.meshgrid(*[np.arange(k) for k in (8, 4, 4)], indexing="ij"), -1)
    x = sites.reshape(-1, 3) * 0.003 + 0.0015
    v = np.random.default_rng(3).normal(0.0, 1.0, x.shape)
    return {"granular": {"model": "hooke", "stiffness": 1000.0, "density": 1000.0,
                         "restitution": 0.9, "gravity": [0.0, 0.0, 0.0]},
            "grains": {"radius": [0.001, 0.001], "positions": x.tolist(),
                       "velocities": v.tolist()},
            "box": {"edges": [0.024, 0.012, 0.012], "periodic": [True, True, True]},
            "integrator": {"dt": 1e-5}, "run": {"thermo_every": 0, "threads": 1}}


# (tables, steps): small enough for a brute force after every step, wide enough in x
# for 3 slabs, fast enough that the displacement test decides often
LIST_RUNS = {
    "lj": ({"system": {"lattice": "fcc", "density": 0.8442, "cells": [5, 3, 3],
                       "temperature": 3.0, "seed": 1},
            "lj": {"pairs": [{"types": [0, 0], "cutoff": 2.0}]},
            "neighbor": {"skin": 0.3}, "run": {"thermo_every": 0, "threads": 1}}, 300),
    "sph": ({"sph": {"rho0": 1000.0, "k": 400.0, "mu": 0.001, "h_over_dx": 2.0,
                     "gravity": [0.0, -9.81, 0.0]},
             "fluid": {"dx": 0.02, "blocks": [{"lo": [0.0, 0.0, 0.0], "hi": [0.06, 0.12, 0.1]}]},
             "walls": {"layers": 3},
             "box": {"edges": [0.16, 0.16, 0.1], "periodic": [False, False, True]},
             "run": {"thermo_every": 0, "threads": 1}}, 80),
    "granular": (_grain_gas(), 300),
}


def _check_list_report(r, steps, nranks):
    assert r["ranks"] == nranks
    assert r["checks"] == steps + 1  # at set-up and after every step
    assert r["missing"] == [], f"pairs within the cutoff not in any list: {r['example']}"
    # the list was exact because nobody had moved skin/2 since its build ...
    assert r["worst_move"] <= 1.0 + 1e-9, r["worst_move"]
    # ... and the runs come close to it, between several rebuilds
    assert r["worst_move"] > 0.8 and r["builds"] >= 2, r


@pytest.mark.parametrize("kind", list(LIST_RUNS))
def test_after_every_step_the_lists_hold_every_pair_within_the_cutoff(kind):
    """Brute force, minimum image, by id: every pair closer than the interaction range
    is in the list after every step (for SPH's ``newton`` list: once), and no particle
    has moved skin/2 since the build it is listed from."""
    tables, steps = LIST_RUNS[kind]
    r = nbr_lists_cover.run(make_config(**tables), steps)
    assert r["newton"] == (kind == "sph")
    _check_list_report(r, steps, 1)


@pytest.mark.parametrize("nranks", [2, 3])
@pytest.mark.parametrize("kind", list(LIST_RUNS))
def test_after_every_step_the_lists_of_all_ranks_hold_every_pair_within_the_cutoff(
        kind, nranks, tmp_path):
    """As on one rank, over the lists of 2 and 3 slabs (pairs across slab faces and the
    periodic seam are held through ghosts)."""
    tables, steps = LIST_RUNS[kind]
    spec, out = tmp_path / "spec.json", tmp_path / "report.json"
    spec.write_text(json.dumps({"tables": tables}))
    proc = run_parallel("nbr_lists_cover.py", [spec, steps, out], nranks, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check_list_report(json.loads(out.read_text()), steps, nranks)


@pytest.mark.parametrize("how", ["decide", "step"])
def test_a_move_just_below_half_the_skin_keeps_the_list_and_just_above_rebuilds(how):
    """A perfect fcc lattice at rest (no forces, nothing moves); one particle near the far
    corner, where float32 rounding of the built positions is largest, is moved by hand
    along a diagonal. Below skin/2 by twice the rounding slack: no rebuild; above skin/2
    by a hair: a rebuild."""
    skin = 0.4
    cfg = make_config(system={"lattice": "fcc", "density": 0.8442, "cells": [4, 4, 4],
                              "temperature": 0.0},
                      neighbor={"skin": skin}, run={"thermo_every": 0, "threads": 1})
    direction = np.array([1.0, -2.0, 2.0]) / 3.0
    for distance, rebuilds in ((0.5 * skin - 2.0001 * single_precision_slack(6.72), False),
                               (0.5 * skin * (1 + 1e-12), True)):
        sim = Simulation(cfg, out=None)
        sim.setup()
        k = int(np.argmax(sim.p.x[:sim.p.n_local].sum(axis=1)))
        sim.p.x[k] += distance * direction
        if how == "decide":
            scan = sim.integrator.initial(sim.p, 0.0, sim.neighbors.x_built)  # (moves nothing)
            assert bool(sim.neighbors.moved(checks.step_reduction(sim, scan))) is rebuilds, distance
        else:
            sim.run(1)
            assert sim.step == 1
            assert (sim.neighbors.builds, sim.neighbors.built_step) == ((1, 1) if rebuilds else (0, 0)), distance
