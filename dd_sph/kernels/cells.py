"""Cell lists over locals and ghosts.

The grid covers the region the particles (locals and ghosts) occupy; cells
are at least the interaction range over ``reach`` wide, so the neighbours of a
particle lie within ``reach`` cells of its own along each axis (27 cells for
``reach = 1`` (Allen & Tildesley, *Computer Simulation of
Liquids*, 2nd ed., sec. 5.3). Grid edges are hard: images across periodic
faces are ghosts, never wrapped cell indices. Two layouts:

* linked list: ``head[ncells]`` and ``next[n]`` start at -1 and are filled in
  a ``prange`` loop with an atomic exchange,
  ``old = atomic_xchg(head, c, i); next[i] = old``;
* sorted (CSR): a counting sort gives ``start[ncells + 1]`` and ``order[n]``,
  the particles of cell ``c`` being ``order[start[c]:start[c + 1]]``; the
  stable order is also the permutation that reorders particles by cell. The
  Verlet build keeps one for the locals and one for the ghosts.
"""
import numpy as np
from numba import njit, prange

from .atomic import atomic_xchg

# cell and particle indices of the cell lists: 4 bytes, for up to 2^31 - 1 of either on a
# rank (the caller checks); halves their memory and the bandwidth of the list build
CELL_INT = np.int32


def grid_shape(lo, hi, rng, reach=1, max_cells=None):
    """Cells per axis (at least 1, each at least ``rng / reach`` wide) and their widths.

    With ``max_cells``, a grid of more cells (a few particles in a large box) is made
    coarser, every axis alike, until it has at most that many: wider cells only add
    candidates, which the distance test drops, while the cell arrays stay within a
    multiple of the particle count instead of growing with the box's volume.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    nc = np.maximum(np.floor(np.minimum((hi - lo) * reach / rng, 2.0 ** 40)), 1).astype(np.int64)
    if max_cells is not None:
        while float(np.prod(nc.astype(np.float64))) > max_cells:
            shrink = (float(np.prod(nc.astype(np.float64))) / max_cells) ** (1.0 / 3.0)
            nc = np.maximum((nc / max(shrink, 1.01)).astype(np.int64), 1)
    return nc, (hi - lo) / nc


@njit(parallel=True, cache=True, error_model="numpy")
def cell_index(x, n, lo, width, nc, cell):
    """Flat cell index ``(ix * ny + iy) * nz + iz`` of the first ``n`` positions.

    Positions on or beyond the grid edges (round-off, ghosts at the rim) are
    clamped into the outermost cells, which is exact because the grid reaches
    beyond the particles by at least the interaction range.
    """
    for i in prange(n):
        c = 0
        for d in range(3):
            k = int(np.floor((x[i, d] - lo[d]) / width[d]))
            if k < 0:
                k = 0
            elif k >= nc[d]:
                k = nc[d] - 1
            c = c * nc[d] + k
        cell[i] = c


@njit(parallel=True, cache=True, error_model="numpy")
def linked_cells(cell, n, ncells, head, nxt):
    """Fill ``head`` and ``next`` for the first ``n`` particles, in parallel."""
    for c in prange(ncells):
        head[c] = -1
    for i in prange(n):
        nxt[i] = atomic_xchg(head, cell[i], i)


@njit(cache=True, error_model="numpy")
def sorted_cells(cell, i0, i1, ncells, start, order):
    """Counting sort of the particles ``i0 .. i1 - 1`` by cell (stable: ties keep index
    order): cell ``c`` holds ``order[start[c]:start[c + 1]]`` (particle indices)."""
    start[:] = 0
    for i in range(i0, i1):
        start[cell[i] + 1] += 1
    for c in range(ncells):
        start[c + 1] += start[c]
    cursor = start[:ncells].copy()
    for i in range(i0, i1):
        c = cell[i]
        order[cursor[c]] = i
        cursor[c] += 1


SHORT_RUN = 32  # cells of at most this many particles are put in id order by insertion


@njit(cache=True, error_model="numpy")
def cell_id_order(cell, ids, n, ncells, start, order):
    """The permutation that puts the first ``n`` particles in (cell, id) order: the
    counting sort of :func:`sorted_cells`, then each cell's particles by id (insertion
    for a cell of at most :data:`SHORT_RUN`, nearly in order from the last build; else a
    sort of its ids). 4 bytes a particle besides ``cell``, where a sort of 64-bit keys
    ``cell * span + id`` holds the keys, the 8-byte permutation and the sort's buffer."""
    sorted_cells(cell, 0, n, ncells, start, order)
    for c in range(ncells):
        a, b = start[c], start[c + 1]
        if b - a <= SHORT_RUN:
            for k in range(a + 1, b):
                i = order[k]
                key = ids[i]
                m = k - 1
                while m >= a and ids[order[m]] > key:
                    order[m + 1] = order[m]
                    m -= 1
                order[m + 1] = i
        else:
            run = order[a:b].copy()
            order[a:b] = run[np.argsort(ids[run])]
