"""Halo and migration against an explicit enumeration of periodic images.

Each check runs on one rank (plain pytest, COMM_SELF) and, marked ``mpi``, on
every rank of ``mpiexec -n 2|3 python -m pytest --with-mpi`` (two ranks is the
case where the left and the right neighbour are the same rank).
"""
import itertools

import numpy as np
import pytest
from mpi4py import MPI

from dd_sph.comm import Comm, HaloPlan, Migration
from dd_sph.domain import Box, Slabs
from dd_sph.particles import Particles

EDGES = np.array([7.0, 6.5, 6.2])
W = 2.0


def global_particles(box, slabs, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.random((300, 3)) * EDGES
    special = []
    for r in range(slabs.nranks):
        special += [[slabs.lo(r), 3.0, 3.0], [slabs.hi(r) - 1e-9, 3.0, 3.0]]
    special += [[0.0, 0.0, 0.0], (EDGES * (1 - 1e-12)).tolist(), [0.1, 6.4, 0.05]]
    return np.vstack([x, special])


def local_store(comm, slabs, x):
    mine = np.flatnonzero(slabs.owner(x[:, 0]) == comm.rank)
    return Particles.from_arrays(mine, np.zeros(len(mine)), x[mine], np.zeros((len(mine), 3)),
                                 np.ones(len(mine)))


def expected_ghosts(box, slabs, rank, x):
    lo = np.array([slabs.lo(rank), 0.0, 0.0]) - W
    hi = np.array([slabs.hi(rank), EDGES[1], EDGES[2]]) + W
    owner = slabs.owner(x[:, 0])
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


def check_halo(mpi_comm, periodic_x):
    comm = Comm(mpi_comm)
    box = Box.from_edges(EDGES, periodic=(periodic_x, True, True))
    slabs = Slabs(box, comm.size)
    x = global_particles(box, slabs)
    p = local_store(comm, slabs, x)
    halo = HaloPlan(comm, slabs, W)
    halo.build(p)
    assert ghosts_of(p) == expected_ghosts(box, slabs, comm.rank, x)
    # forward replays the plan: ghosts follow their sources, shifted by the same image
    shift = p.x[p.n_local:p.n_total] - x[p.id[p.n_local:p.n_total]]
    moved = x + np.random.default_rng(2).normal(0, 0.05, x.shape)
    p.x[:p.n_local] = moved[p.id[:p.n_local]]
    halo.forward(p, ("x",))
    assert np.abs(p.x[p.n_local:p.n_total] - (moved[p.id[p.n_local:p.n_total]] + shift)).max() < 1e-13
    # the corner particle has all 7 images on one rank; with more ranks, the x images sit
    # on the neighbours: count them over all ranks
    corner = len(x) - 3
    count = comm.sum(int(np.sum(p.id[p.n_local:p.n_total] == corner)))
    assert count == (7 if periodic_x else 3)


def check_migration(mpi_comm):
    comm = Comm(mpi_comm)
    box = Box.from_edges(EDGES)
    slabs = Slabs(box, comm.size)
    x = global_particles(box, slabs)
    p = local_store(comm, slabs, x)
    step = np.random.default_rng(3).uniform(-0.9, 0.9, x.shape) * (EDGES[0] / comm.size)
    p.x[:p.n_local] += step[p.id[:p.n_local]]
    box.wrap(p.x[:p.n_local])
    assert Migration(comm, slabs).exchange(p) is None
    n = p.n_local
    assert np.all(slabs.owner(p.x[:n, 0]) == comm.rank)
    ids = np.sort(np.concatenate(comm.mpi.allgather(p.id[:n].copy())))
    assert np.array_equal(ids, np.arange(len(x)))


@pytest.mark.parametrize("periodic_x", [True, False])
def test_halo_one_rank(periodic_x):
    check_halo(MPI.COMM_SELF, periodic_x)


def test_migration_one_rank():
    check_migration(MPI.COMM_SELF)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("periodic_x", [True, False])
def test_halo_mpi(periodic_x):
    check_halo(MPI.COMM_WORLD, periodic_x)


@pytest.mark.mpi(min_size=2)
def test_migration_mpi():
    check_migration(MPI.COMM_WORLD)


def test_wrap_keeps_positions_in_the_half_open_box():
    box = Box.from_edges(EDGES)
    x = np.array([[-1e-18, 7.0, 13.0], [7.0 * (1 - 1e-17), -6.5, -1e-300]])
    box.wrap(x)
    assert np.all((x >= 0) & (x < EDGES))
