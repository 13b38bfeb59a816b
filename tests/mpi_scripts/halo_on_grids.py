"""The halo and migration checks of tests/test_halo.py on grids of bricks, each on its own
sub-communicator of the ranks mpiexec gives (8), with periodic and walled faces; and the
neighbours of the MPI Cartesian communicator against the decomposition's.

usage: halo_on_grids.py OUT.json     (rank 0 writes the cases that passed)
"""
import json
import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).parents[1]))
from grids import play  # noqa: E402
from test_halo import EDGES, check_halo, check_migration  # noqa: E402

from dd_sph.comm import Comm, install_abort_hook  # noqa: E402
from dd_sph.decomposition import Bricks  # noqa: E402
from dd_sph.domain import Box  # noqa: E402

T, F = True, False
CASES = [((2, 2, 1), (T, T, T)), ((2, 2, 1), (F, F, T)), ((2, 1, 2), (F, T, F)),
         ((1, 2, 2), (T, F, F)), ((2, 2, 2), (T, T, T)), ((2, 2, 2), (F, F, F)),
         ((3, 2, 1), (F, T, T)), ((1, 3, 2), (T, T, F)), ((1, 1, 2), (T, T, T))]


def check(mpi_comm, grid, periodic):
    check_halo(mpi_comm, None, grid, periodic)
    if all(periodic):
        check_migration(mpi_comm, grid)
    comm = Comm(mpi_comm)
    dec = Bricks(Box.from_edges(EDGES, periodic=periodic), grid)
    cart = comm.cartesian(grid, periodic)
    for d in range(3):
        assert cart.neighbours(d) == dec.neighbours(comm.rank, d), (grid, periodic, d)
    assert np.array_equal(cart.mpi.Get_coords(comm.rank), dec.coords(np.array([comm.rank]))[0])


def main():
    install_abort_hook()  # (a failed check on one rank ends them all)
    world = MPI.COMM_WORLD
    play(world, CASES, check)
    if world.rank == 0:
        Path(sys.argv[1]).write_text(json.dumps([[list(g), list(p)] for g, p in CASES]))


if __name__ == "__main__":
    main()
