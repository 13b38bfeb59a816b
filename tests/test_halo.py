"""Halo and migration against an explicit enumeration of periodic images, through the
decomposition interface (``bounds``, ``owner``, ``swaps``) that HaloPlan and Migration
take their geometry from.

Each check runs on one rank (plain pytest, COMM_SELF) and, marked ``mpi``, on
every rank of ``mpiexec -n 2|3 python -m pytest --with-mpi`` (two ranks is the
case where the left and the right neighbour are the same rank).
"""
import itertools
import json
import sys

import numpy as np
import pytest
from mpi4py import MPI

from dd_sph.comm import BEGIN, END, WHOLE, Comm, HaloPlan, Migration, replay
from dd_sph.decomposition import Bricks, Slabs
from dd_sph.domain import Box
from dd_sph.particles import Particles
from mpirun import SCRIPTS, run_parallel, run_python

sys.path.insert(0, str(SCRIPTS))
import halo_lj_forces  # noqa: E402  (the forces of a run against a brute force, any ranks)

EDGES = np.array([7.0, 6.5, 6.2])
W = 2.0


def global_particles(box, dec, seed=1):
    """Random particles, and on every corner of every region and just inside its upper
    corner: the rows on the faces, edges and corners of the bricks."""
    rng = np.random.default_rng(seed)
    x = rng.random((300, 3)) * EDGES
    special = []
    for r in range(dec.nranks):
        lo, hi = dec.bounds(r)
        top = np.nextafter(hi, -np.inf)
        special += [lo.tolist(), top.tolist(), [lo[0], 3.0, 3.0], [top[0], 3.0, 3.0],
                    [lo[0], top[1], 3.0], [3.0, lo[1], top[2]]]
    special += [[0.0, 0.0, 0.0], (EDGES * (1 - 1e-12)).tolist(), [0.1, 6.4, 0.05]]
    return np.unique(np.vstack([x, special]), axis=0)


def local_store(comm, dec, x):
    mine = np.flatnonzero(dec.owner(x) == comm.rank)
    v = np.sin(np.arange(len(x)))[:, None] * np.array([1.0, 2.0, 3.0])
    return Particles.from_arrays(mine, np.zeros(len(mine)), x[mine], v[mine], np.ones(len(mine)))


def expected_ghosts(box, dec, rank, x):
    lo, hi = dec.bounds(rank)
    lo, hi = lo - W, hi + W
    owner = dec.owner(x)
    out = []
    ranges = [(-1, 0, 1) if box.periodic[d] else (0,) for d in range(3)]
    for s in itertools.product(*ranges):
        y = x + np.array(s) * EDGES
        inside = np.all((y >= lo) & (y < hi), axis=1)
        if s == (0, 0, 0):
            inside &= owner != rank
        out += [(int(i), tuple(y[i])) for i in np.flatnonzero(inside)]
    return sorted(out)


def ghosts_of(p):
    g = slice(p.n_local, p.n_total)
    return sorted(zip(p.id[g].tolist(), map(tuple, p.x[g])))


def first_nonzero(steps):
    """Each row's first nonzero entry (0 where there is none)."""
    return np.array([next((k for k in row if k), 0) for row in steps.tolist()])


def check_halo(mpi_comm, periodic_x, grid=None, periodic=None):
    """The ghosts of every rank are exactly the periodic images within W of its region;
    ``grid`` (default: slabs) and ``periodic`` (default: x as given, y and z periodic)."""
    comm = Comm(mpi_comm)
    periodic = periodic if periodic is not None else (periodic_x, True, True)
    box = Box.from_edges(EDGES, periodic=periodic)
    dec = Bricks(box, grid) if grid is not None else Slabs(box, comm.size)
    x = global_particles(box, dec)
    p = local_store(comm, dec, x)
    halo = HaloPlan(comm, dec, W)
    halo.build(p)
    assert ghosts_of(p) == expected_ghosts(box, dec, comm.rank, x)
    # forward replays the plan: ghosts follow their sources, shifted by the same image
    shift = p.x[p.n_local:p.n_total] - x[p.id[p.n_local:p.n_total]]
    moved = x + np.random.default_rng(2).normal(0, 0.05, x.shape)
    p.x[:p.n_local] = moved[p.id[:p.n_local]]
    p.v[:p.n_local] *= -2.0
    halo.forward(p, ("x", "v"))
    g = slice(p.n_local, p.n_total)
    assert np.abs(p.x[g] - (moved[p.id[g]] + shift)).max() < 1e-13
    assert np.array_equal(p.v[g], -2.0 * np.sin(p.id[g])[:, None] * np.array([1.0, 2.0, 3.0]))
    # and into the new arrays once the particles' arrays grew (the plan keeps row views)
    p.reserve(2 * p.capacity)
    p.x[:p.n_local] = x[p.id[:p.n_local]]
    p.v[:p.n_local] *= 3.0
    halo.forward(p, ["x", "v"])
    assert np.abs(p.x[g] - (x[p.id[g]] + shift)).max() < 1e-13
    assert np.array_equal(p.v[g], -6.0 * np.sin(p.id[g])[:, None] * np.array([1.0, 2.0, 3.0]))
    # every row's owner is the same particle: itself, or for an image of this rank's own
    # its local (or the ghost received from another rank that it images)
    owner = halo.owner
    assert len(owner) == p.n_total and np.array_equal(owner[:p.n_local], np.arange(p.n_local))
    assert np.array_equal(p.id[owner], p.id[:p.n_total])
    received = owner[g] == np.arange(p.n_local, p.n_total)  # (from another rank)
    assert (owner[owner] == owner).all() and received.any() == (comm.size > 1)
    copies = any(stage.src is not None for stage in halo.stages)  # (a periodic axis of one brick)
    assert (~received).any() == copies
    # forward without images: the images' positions follow, the other fields come from
    # the owners (the images keep what they had; the received ghosts get their sources')
    stale = p.v[g].copy()
    p.x[:p.n_local] = moved[p.id[:p.n_local]]
    p.v[:p.n_local] *= 5.0
    halo.forward(p, ("x", "v"), images=False)
    assert np.abs(p.x[g] - (moved[p.id[g]] + shift)).max() < 1e-13
    fresh = -30.0 * np.sin(p.id[g])[:, None] * np.array([1.0, 2.0, 3.0])
    assert np.allclose(p.v[g][received], fresh[received], rtol=1e-14, atol=0.0)
    assert np.array_equal(p.v[g][~received], stale[~received])
    assert np.allclose(p.v[owner[g]], fresh, rtol=1e-14, atol=0.0)
    halo.forward(p, ("x", "v"))
    # the corner particle has all 7 images on one rank; with more ranks, the x images sit
    # on the neighbours: count them over all ranks
    corner = 0  # (at the origin: the first of the sorted rows)
    assert x[corner].tolist() == [0.0, 0.0, 0.0]
    count = comm.sum(int(np.sum(p.id[p.n_local:p.n_total] == corner)))
    assert count == 2 ** sum(periodic) - 1
    # a newton list leaves out the images of this rank's own particles whose shift's first
    # nonzero component is negative (their mirror images hold their pairs), never a ghost
    # of another rank's particle (the pair is held by both ranks)
    mine = dict(zip(p.id[:p.n_local].tolist(), range(p.n_local)))
    own = np.array([i in mine for i in p.id[g].tolist()], dtype=bool)
    steps = np.rint(shift / EDGES).astype(int)  # (the image's shift in box edges)
    lead = first_nonzero(steps)
    assert (lead[own] != 0).all()
    expect = p.n_local + np.flatnonzero(own & (lead < 0))
    assert np.array_equal(halo.mirrored(p), expect)
    assert (len(expect) > 0) == own.any() == (own & (lead > 0)).any()
    # reverse adds what the ghost rows hold to their particles, through the same images,
    # where the ghosts image this rank's own: every particle receives the sum of the
    # values of its images on its rank, and nothing travels to another rank
    vals = np.random.default_rng(4 + comm.rank).normal(size=(p.n_total, 3))
    vals[:p.n_local] = 0.0
    scalar = vals[:, 0].copy()
    images = (p.id[g][own], vals[g][own].copy())
    halo.reverse((vals, scalar))
    expect = np.zeros((p.n_local, 3))
    for i, row in zip(images[0].tolist(), images[1]):
        expect[mine[i]] += row
    assert np.abs(vals[:p.n_local] - expect).max() < 1e-12
    assert np.abs(scalar[:p.n_local] - expect[:, 0]).max() < 1e-12
    assert np.count_nonzero(expect[:, 0]) == len(set(images[0].tolist()))
    assert len(images[0]) > 0 if comm.size == 1 else (~own).any()
    # the plan of a newton list makes no such image where no later dimension sends rows
    # to another rank (made in a dimension past the last that the grid splits), and only
    # those: the images it keeps are the others, with the same rows forwarded to them
    split = [d for d in range(3) if dec.grid[d] > 1]
    made_in = np.array([max((d for d in range(3) if k[d]), default=-1) for k in steps.tolist()])
    dropped = own & (lead < 0) & (made_in > max(split, default=-1))
    assert dropped.any() == (not split or (max(split) < 2 and periodic[2]))
    kept = sorted(zip(p.id[g][~dropped].tolist(), map(tuple, shift[~dropped].round(9))))
    p = local_store(comm, dec, x)
    newton = HaloPlan(comm, dec, W, newton=True)
    newton.build(p)
    g = slice(p.n_local, p.n_total)
    got = p.x[g] - x[p.id[g]]
    assert sorted(zip(p.id[g].tolist(), map(tuple, got.round(9)))) == kept
    own = np.array([i in mine for i in p.id[g].tolist()], dtype=bool)
    lead = first_nonzero(np.rint(got / EDGES).astype(int))
    assert np.array_equal(newton.mirrored(p), p.n_local + np.flatnonzero(own & (lead < 0)))
    p.x[:p.n_local] = moved[p.id[:p.n_local]]
    newton.forward(p, ("x",))
    assert np.abs(p.x[g] - (moved[p.id[g]] + got)).max() < 1e-13


def check_migration(mpi_comm, grid=None, near=False):
    """Particles moved by less than a region along each dimension reach their owners, with
    their own fields, in one exchange; it asks the other ranks whether an owner is farther
    than a neighbour once per split dimension, and not at all with ``near``."""
    comm = Comm(mpi_comm)
    box = Box.from_edges(EDGES)
    dec = Bricks(box, grid) if grid is not None else Slabs(box, comm.size)
    x = global_particles(box, dec)
    p = local_store(comm, dec, x)
    step = np.random.default_rng(3).uniform(-0.9, 0.9, x.shape) * (EDGES / np.array(dec.grid))
    p.x[:p.n_local] += step[p.id[:p.n_local]]
    box.wrap(p.x[:p.n_local], p.image[:p.n_local])
    moved = x + step
    images = np.zeros(moved.shape, dtype=np.int32)
    box.wrap(moved, images)
    v = np.sin(np.arange(len(x)))[:, None] * np.array([1.0, 2.0, 3.0])
    migration = Migration(comm, dec)
    asked = []
    first_error = migration.comm.first_error
    migration.comm.first_error = lambda record: asked.append(record) or first_error(record)
    assert migration.exchange(p, near=near) is None
    assert len(asked) == (0 if near else len(dec.split))
    n = p.n_local
    assert np.all(dec.owner(p.x[:n]) == comm.rank)
    ids = np.sort(np.concatenate(comm.mpi.allgather(p.id[:n].copy())))
    assert np.array_equal(ids, np.arange(len(x)))
    # each particle arrived with its own position and velocity; exactly the ones whose new
    # position lies in another region were handed on
    assert np.array_equal(p.x[:n], moved[p.id[:n]])
    assert np.array_equal(p.v[:n], v[p.id[:n]])
    assert np.array_equal(p.image[:n], images[p.id[:n]])
    # one send per dimension along which a particle changed brick (a diagonal move hops
    # along x, then along y)
    hops = np.count_nonzero(dec.coords(dec.owner(moved)) != dec.coords(dec.owner(x)))
    assert comm.sum(migration.sent) == hops > 0


@pytest.mark.parametrize("periodic_x", [True, False])
def test_halo_one_rank(periodic_x):
    check_halo(MPI.COMM_SELF, periodic_x)


def check_compiled_replay(comm, periodic, dec_of):
    """The plan laid end to end (``compiled_plan``) and replayed in one compiled call
    (``replay``: the copies within the rank and the messages to the others) gives
    the ghost rows the forward gives, to the bit."""
    comm = Comm(comm)
    box = Box.from_edges(EDGES, periodic=periodic)
    dec = dec_of(box, comm.size)
    x = global_particles(box, dec)
    p = local_store(comm, dec, x)
    halo = HaloPlan(comm, dec, W)
    halo.build(p)
    rng = np.random.default_rng(5 + comm.rank)
    p.x[:p.n_local] += rng.normal(0, 0.05, (p.n_local, 3))
    p.v[:p.n_local] = rng.normal(size=(p.n_local, 3))
    arrays, xslot, plan, mpi = halo.compiled_plan(p, ("x", "v"))
    assert len(plan[2]) == len(halo.stages)
    late = halo.late_rows(p)
    replayed = {}
    for parts in ((WHOLE,), (BEGIN, END)):
        p.x[p.n_local:p.n_total] = p.v[p.n_local:p.n_total] = np.nan
        for part in parts:
            replay(arrays, xslot, plan, mpi, part)
            replayed[part] = p.x[:p.n_total].copy(), p.v[:p.n_total].copy()
    p.x[p.n_local:p.n_total] = p.v[p.n_local:p.n_total] = np.nan
    halo.forward(p, ("x", "v"))
    for part in (WHOLE, END):
        assert np.array_equal(replayed[part][0], p.x[:p.n_total])
        assert np.array_equal(replayed[part][1], p.v[:p.n_total])
    # after the first part, the rows below the late ones are the forward's already
    assert np.array_equal(replayed[BEGIN][0][:late], p.x[:late])
    assert np.array_equal(replayed[BEGIN][1][:late], p.v[:late])
    return p.n_ghost


@pytest.mark.parametrize("periodic", [(True, True, True), (False, True, False),
                                      (False, False, False)])
def test_the_plan_in_one_compiled_call_is_the_forward(periodic):
    ghosts = check_compiled_replay(MPI.COMM_SELF, periodic, Slabs)
    assert (ghosts > 0) == any(periodic)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("periodic", [(True, True, True), (False, True, False)])
def test_the_plan_in_one_compiled_call_is_the_forward_mpi(periodic):
    """With messages: slabs, and bricks cut along y and z too (four swaps a stage with
    two ranks along a periodic axis)."""
    assert check_compiled_replay(MPI.COMM_WORLD, periodic, Slabs) > 0
    grid = (1, 2, 1) if MPI.COMM_WORLD.size == 2 else (1, 1, 3)
    assert check_compiled_replay(MPI.COMM_WORLD, periodic,
                                 lambda box, n: Bricks(box, grid)) > 0


def test_the_threaded_row_kernels_give_the_serial_bits(monkeypatch):
    """forward and reverse with the row kernels compiled threaded (``kernels/loops.py``,
    from THREADED_ROWS rows on) and serial: the same ghost rows and sums, to the bit, in
    a box thinner than twice the halo width in z, where both swaps of a stage copy the
    same rows (whose sums must then be added in the plan's order)."""
    import dd_sph.comm as comm_module
    comm = Comm(MPI.COMM_SELF)
    box = Box.from_edges([7.0, 6.5, 3.0], periodic=(True, True, True))
    dec = Slabs(box, 1)
    x = np.random.default_rng(6).random((400, 3)) * box.edges

    def run(kernel):
        monkeypatch.setattr(comm_module, "pick", lambda kernels, n: kernels[kernel])
        p = local_store(comm, dec, x)
        halo = HaloPlan(comm, dec, W)
        halo.build(p)
        assert p.n_ghost > 3 * p.n_local  # (each z swap copies every row)
        p.x[:p.n_local] += np.random.default_rng(7).normal(0, 0.05, (p.n_local, 3))
        halo.forward(p, ("x", "v"))
        vals = np.random.default_rng(8).normal(size=(p.n_total, 3))
        scalar = vals[:, 0].copy()
        expect = vals.copy()  # the plan's copies backwards, one row after the other
        for stage in reversed(halo.stages):
            for k in range(len(stage.src) - 1, -1, -1):
                expect[stage.src[k]] += expect[stage.start + k]
        halo.reverse((vals, scalar))
        assert np.array_equal(vals, expect) and np.array_equal(scalar, expect[:, 0])
        return p.x[:p.n_total].copy(), p.v[:p.n_total].copy(), vals

    for a, b in zip(run(0), run(1)):
        assert np.array_equal(a, b)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("periodic_x", [True, False])
def test_halo_mpi(periodic_x):
    check_halo(MPI.COMM_WORLD, periodic_x)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("near", [False, True])
def test_migration_mpi(near):
    check_migration(MPI.COMM_WORLD, near=near)


def check_reductions(mpi_comm):
    """``Comm.sum`` and ``max`` of numbers in typed buffers keep an integer's and a
    float's kind; ``first_error`` is the record of the smallest id over ranks, or None."""
    comm = Comm(mpi_comm)
    r, n = comm.rank, comm.size
    total = comm.sum(r + 1)
    assert total == n * (n + 1) // 2 and isinstance(total, int)
    most = comm.max(0.5 * r)
    assert most == 0.5 * (n - 1) and isinstance(most, float)
    assert comm.max(r == n - 1) and not comm.max(False)
    assert comm.sum(np.float32(0.25)) == 0.25 * n and comm.max(np.int32(r)) == n - 1
    # every rank but the first has a record when there are several: the last one's is first
    mine = (10 + n - 1 - r, [float(r)], "what") if r > 0 or n == 1 else None
    assert comm.first_error(mine) == (10, [float(n - 1)], "what")
    assert comm.first_error(None) is None
    if n > 1:
        with pytest.raises(TypeError, match="reduce numbers, not str"):
            comm.max("x")


def test_reductions_one_rank():
    check_reductions(MPI.COMM_SELF)


@pytest.mark.mpi(min_size=2)
def test_reductions_mpi():
    check_reductions(MPI.COMM_WORLD)


@pytest.mark.parametrize("origin", [(0.0, 0.0, 0.0), (0.1, -3.3, 1e-3)])
def test_wrap_keeps_positions_in_the_half_open_box(origin):
    box = Box.from_edges(EDGES, origin)
    rng = np.random.default_rng(4)
    x = box.lo + rng.uniform(-3, 4, (20000, 3)) * EDGES
    x[:4] = [box.lo - 5e-324, box.hi, box.lo - EDGES, np.nextafter(box.lo, -np.inf)]
    x[4:8] = box.lo + np.array([-6.9, 7.0 * 3, -1e-17, 1e-17])[:, None]
    start = x.copy()
    image = np.full(x.shape, 2, dtype=np.int32)
    box.wrap(x, image)
    assert np.all((x >= box.lo) & (x < box.hi))
    # the images crossed: x + (image - 2) L is where the particle was (to the round-off of
    # the fold onto lo)
    unwrapped = x + (image - 2) * EDGES
    assert np.allclose(unwrapped, start, rtol=0, atol=1e-12 * np.abs(start).max())
    assert np.array_equal(image[1] - 2, [1, 1, 1])  # hi is lo of the next image


def test_slab_width_check():
    from dd_sph.errors import UserError
    narrow = Box.from_edges([2.0, 9.0, 9.0], periodic=(False, True, True))
    Slabs(narrow, 1).check_width(2.8)  # one rank and walls in x: no x swap at all
    exact = Box.from_edges([14.0, 9.0, 9.0])
    Slabs(exact, 5).check_width(2.8)  # 14 / 5 = 2.8 exactly, whatever linspace rounds to
    with pytest.raises(UserError, match="at most 5 ranks"):
        Slabs(exact, 6).check_width(2.8)


@pytest.mark.parametrize("nranks", [1, 2, 3])
@pytest.mark.parametrize("periodic_x", [True, False])
def test_the_slabs_swap_list_is_the_two_neighbours_then_the_periodic_images(nranks, periodic_x):
    """Slabs through the interface: regions [cut_r, cut_r+1) x box, neighbours along x
    only, and the swaps x-lower, x-upper (the periodic seam shifts by the edge), then
    the images of the rank's own rows along the periodic y and z (none along a wall)."""
    box = Box.from_edges(EDGES, periodic=(periodic_x, True, False))
    dec = Slabs(box, nranks)
    assert dec.grid == (nranks, 1, 1) and dec.split == (0,)
    for r in range(nranks):
        lo, hi = dec.bounds(r)
        assert lo.tolist() == [EDGES[0] * r / nranks, 0.0, 0.0]
        assert np.isclose(hi[0], EDGES[0] * (r + 1) / nranks) and hi[1:].tolist() == EDGES[1:].tolist()
        assert dec.owner(np.array([[lo[0], 1.0, 1.0], [np.nextafter(hi[0], 0.0), 1.0, 1.0]])).tolist() == [r, r]
        left = (r - 1) % nranks if (periodic_x or r > 0) else -1
        right = (r + 1) % nranks if (periodic_x or r < nranks - 1) else -1
        assert dec.neighbours(r, 0) == (left, right)
        assert dec.neighbours(r, 1) == (r, r) and dec.neighbours(r, 2) == (-1, -1)
        got = [(s.dim, s.side, s.dest, s.source, s.shift.tolist()) for s in dec.swaps(r)]
        L, Ly = EDGES[0], EDGES[1]
        want = []
        if left >= 0 or right >= 0:
            want += [(0, 0, left, right, [L if r == 0 else 0.0, 0.0, 0.0]),
                     (0, 1, right, left, [-L if r == nranks - 1 else 0.0, 0.0, 0.0])]
        want += [(1, 0, r, r, [0.0, Ly, 0.0]), (1, 1, r, r, [0.0, -Ly, 0.0])]
        assert got == want


@pytest.mark.mpi(min_size=3)
def test_a_particle_that_would_skip_a_slab_is_named_on_every_rank():
    comm = Comm(MPI.COMM_WORLD)
    box = Box.from_edges(EDGES * np.array([2, 1, 1]), periodic=(False, True, True))
    dec = Slabs(box, comm.size)
    x = np.array([[0.5 * (dec.bounds(r)[0][0] + dec.bounds(r)[1][0]), 3.0, 3.0]
                  for r in range(comm.size)])
    p = local_store(comm, dec, x)
    if comm.rank == 0:
        p.x[0, 0] = dec.bounds(2)[0][0] + 0.1  # two slabs away, not rank 0's neighbour
    assert Migration(comm, dec).exchange(p) == (0, [dec.bounds(2)[0][0] + 0.1, 3.0, 3.0], 2)


def _check_forces_report(r, nranks):
    assert r["ranks"] == nranks
    assert r["across"] > 100  # pairs across the periodic faces, which need the shifted images
    # after set-up (ghosts just built) and after steps where the ghosts were only refreshed
    assert r["built"][0] == r["steps"][0] == 0
    assert any(b < s for b, s in zip(r["built"], r["steps"])), r
    assert max(r["errors"]) < 1e-10 * r["fmax"], r


def test_lj_forces_on_one_rank_equal_a_minimum_image_brute_force(tmp_path):
    halo_lj_forces.main(tmp_path / "forces.json")
    _check_forces_report(json.loads((tmp_path / "forces.json").read_text()), 1)


@pytest.mark.parametrize("nranks", [2, 3])
def test_lj_forces_on_ranks_equal_a_minimum_image_brute_force(nranks, tmp_path):
    """Gathered by id, the forces of 2 and 3 slabs are those of a numpy sum over all pairs
    of the same positions: ghosts of the periodic seam carry the box shift, at the build
    and in every forward between builds."""
    out = tmp_path / "forces.json"
    proc = run_parallel("halo_lj_forces.py", [out], nranks, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check_forces_report(json.loads(out.read_text()), nranks)


@pytest.mark.parametrize("nranks", [2, 3])
def test_the_mpi_marked_halo_and_migration_tests_pass_on_ranks(nranks):
    """The ``mpi`` tests of this file (halo, migration, reductions, a particle skipping a
    slab) in plain pytest too: run with --with-mpi on 2 and 3 ranks."""
    proc = run_python(["-m", "pytest", "-q", "-p", "no:cacheprovider", "--with-mpi", "-m", "mpi",
                       __file__], nranks, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    expect = "8 passed" if nranks == 3 else "7 passed"
    assert expect in proc.stdout, proc.stdout[-2000:]
