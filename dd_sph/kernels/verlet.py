"""Verlet neighbour lists with a skin, and the displacement test for their rebuild.

The list holds, for each local ``i``, every ``j`` with ``|x_i - x_j| < r_c + skin``
(Verlet 1967): each local pair once (``j > i``, Newton's third law) and every
local-ghost pair (the ghost's owner computes its own copy of the pair). With
``newton`` (LAMMPS' ``newton_pair on``) a local-ghost pair is held once over all
ranks and images instead, in the row of the particle with the smaller id, and the
law adds the ghost's share back to its owner (``HaloPlan.reverse``). It stays valid
while no particle has moved more than ``skin / 2`` since the build.

It is stored compressed (CSR): ``nbr[first[i]:first[i + 1]]``. Rows are built a
block at a time into a scratch of fixed width; a row that overflows reports its true
count, and the block is built again wider, so no pair is ever lost.
"""
import numpy as np
from numba import njit, prange

from .pairs import separation


@njit(inline="always")
def _take(i, j, x, nlocal, ids, newton, rlist2, rows, r, count):
    if j == i or (j < nlocal and j < i) or (newton and j >= nlocal and ids[j] < ids[i]):
        return count
    if separation(x, i, j)[3] < rlist2:
        if count < rows.shape[1]:
            rows[r, count] = j
        count += 1
    return count


@njit(parallel=True, cache=True, error_model="numpy")
def verlet_rows(x, r0, r1, nlocal, ids, newton, cell, nc, reach, linked, head, nxt, start,
                order, rlist2, rows, counts):
    """Rows ``r0 .. r1 - 1`` of the half list into the scratch ``rows[i - r0]``.

    Cells are at least ``r_list / reach`` wide, so neighbours lie within ``reach`` cells
    along each axis: a (2 reach + 1)^3 stencil. Half-width cells (``reach = 2``) look
    at 125/8 = 15.6 instead of 27 cell volumes of candidates. ``linked`` selects the
    cell layout: ``head``/``nxt`` (linked list) or ``start``/``order`` (sorted), where
    the cells along z of a stencil row are consecutive, one run of ``order``. Rows
    longer than the scratch are truncated but counted in ``counts``; returns the
    largest count. ``newton``: a ghost ``j`` only where ``ids[j] > ids[i]`` (the other copy
    of the pair, ghost ``i`` in row ``j``, is dropped on ``j``'s rank; a periodic axis
    holds twice the range, so a particle never meets its own image).
    """
    nx, ny, nz = nc[0], nc[1], nc[2]
    for i in prange(r0, r1):
        c = cell[i]
        cz = c % nz
        cy = (c // nz) % ny
        cx = c // (ny * nz)
        z0 = max(cz - reach, 0)
        z1 = min(cz + reach + 1, nz)
        r = i - r0
        count = 0
        for ax in range(max(cx - reach, 0), min(cx + reach + 1, nx)):
            for ay in range(max(cy - reach, 0), min(cy + reach + 1, ny)):
                row = (ax * ny + ay) * nz
                if linked:
                    for az in range(z0, z1):
                        j = head[row + az]
                        while j >= 0:
                            count = _take(i, j, x, nlocal, ids, newton, rlist2, rows, r, count)
                            j = nxt[j]
                else:
                    for k in range(start[row + z0], start[row + z1]):
                        count = _take(i, order[k], x, nlocal, ids, newton, rlist2, rows,
                                      r, count)
        counts[r] = count
    most = 0
    for r in range(r1 - r0):
        most = max(most, counts[r])
    return most


@njit(cache=True, error_model="numpy")
def pack_rows(rows, counts, m, nbr, first, r0, at):
    """Append ``m`` scratch rows to the flat list ``nbr`` from ``at``; sets ``first``."""
    for r in range(m):
        first[r0 + r] = at
        for k in range(counts[r]):
            nbr[at + k] = rows[r, k]
        at += counts[r]
    return at


BLOCK = 4096  # rows built at a time: the scratch stays small while the list is exact
MAX_PAIRS = 2 ** 32 - 1
SPARE = 1.03  # room for more pairs at later builds (in.lj: under 1 % more over 1000 steps)


def verlet_list(x, nlocal, cell, nc, reach, linked, head, nxt, start, order, rlist2,
                width=64, nbr=None, ids=None, newton=False):
    """The half list of the first ``nlocal`` particles against all of ``x``, compressed:
    the neighbours of ``i`` are ``nbr[first[i]:first[i + 1]]``.

    Every local pair once (``j > i``, Newton's third law) and every local-ghost pair
    (the ghost's owner computes its own copy; with ``newton``, only the copy in the row
    of the smaller of the ``ids``: see the module). Rows are built ``BLOCK`` at a time into a
    scratch of ``width`` columns, which grows (and the block is built again) when a row
    overflows, then packed: the list costs 4 bytes per pair, where a padded table would
    cost its longest row (twice the mean: rows at a slab face hold all their ghost
    pairs) for every particle. ``nbr`` (the last build's array) is reused; without one,
    the rows are counted first, so that the array is allocated once, at its size.
    Returns ``(nbr, first, width)``; both are 32-bit (unsigned: the pair loops then
    index with no negative-index wraparound test), so a rank holds at most 2^32 - 1 pairs;
    beyond, ``nbr`` and ``first`` are None (the caller stops).
    """
    first = np.empty(nlocal + 1, dtype=np.uint32)
    if ids is None:
        ids = np.empty(0, dtype=np.int64)  # only read with ``newton``
    rows = np.empty((min(BLOCK, max(nlocal, 1)), width), dtype=np.int32)
    counts = np.empty(len(rows), dtype=np.int64)

    def block(r0, r1):
        nonlocal rows
        while True:
            most = verlet_rows(x, r0, r1, nlocal, ids, newton, cell, nc, reach, linked, head,
                               nxt, start, order, rlist2, rows, counts)
            if most <= rows.shape[1]:
                return int(counts[:r1 - r0].sum())
            # overflow: grow and build again, never truncate
            rows = np.empty((len(rows), int(most * 1.2) + 8), dtype=np.int32)

    if nbr is None:
        total = sum(block(r0, min(r0 + BLOCK, nlocal)) for r0 in range(0, nlocal, BLOCK))
        nbr = np.empty(int(SPARE * total) + 64, dtype=np.uint32)
    at = 0
    for r0 in range(0, nlocal, BLOCK):
        r1 = min(r0 + BLOCK, nlocal)
        need = at + block(r0, r1)
        if need > MAX_PAIRS:  # the caller stops every rank
            return None, None, rows.shape[1]
        if need > len(nbr):
            grown = np.empty(max(int(SPARE * need), int(1.25 * len(nbr))), dtype=np.uint32)
            grown[:at] = nbr[:at]
            nbr = grown
        at = pack_rows(rows, counts, r1 - r0, nbr, first, r0, at)
    first[nlocal] = at
    if len(nbr) > 1.5 * at + 1024:  # far fewer pairs than before (particles left): shrink
        nbr = nbr[:int(SPARE * at) + 64].copy()
    return nbr, first, rows.shape[1]


def single_precision_slack(extent):
    """Bound on how far rounding positions within ``|x_d| <= extent`` to float32 moves
    them: at most ``extent 2^-24`` a component, ``sqrt(3) extent 2^-24`` in all. The
    rebuild test takes it off ``skin / 2`` when the built positions are kept in float32."""
    return float(np.sqrt(3.0) * 2.0 ** -24 * extent)


@njit(parallel=True, cache=True, error_model="numpy")
def max_displacement2(x, x0, n):
    """Largest squared displacement of the first ``n`` particles since ``x0`` (a max
    reduction: nothing is allocated per step)."""
    most = 0.0
    for i in prange(n):
        d2 = ((x[i, 0] - x0[i, 0]) ** 2 + (x[i, 1] - x0[i, 1]) ** 2
              + (x[i, 2] - x0[i, 2]) ** 2)
        most = max(most, d2)
    return most


@njit(cache=True, error_model="numpy")
def first_moved_beyond(x, x0, n, d, limit):
    """Index of the first of ``n`` particles that moved more than ``limit`` along axis
    ``d`` since ``x0``, else -1."""
    for i in range(n):
        if abs(x[i, d] - x0[i, d]) > limit:
            return i
    return -1


@njit(cache=True, error_model="numpy")
def first_nonfinite(a, n):
    """Index of the first of ``n`` rows of ``a`` holding a NaN or infinity, else -1."""
    for i in range(n):
        for d in range(a.shape[1]):
            if not np.isfinite(a[i, d]):
                return i
    return -1
