"""Verlet neighbour lists with a skin, and the displacement test for their rebuild.

The list holds, for each local ``i``, every ``j`` with ``|x_i - x_j| < r_c + skin``
(Verlet 1967): each local pair once (``j > i``, Newton's third law) and every
local-ghost pair (the ghost's owner computes its own copy of the pair), over the ghosts
in the cell list. A ``newton`` list (LAMMPS' ``newton_pair on`` for the periodic images
of the rank's own particles) leaves the images whose shift points down out of the cell
list (``HaloPlan.mirrored``): a pair of ``i`` with such an image of ``j`` is the pair of
``j`` with the image of ``i`` shifted the other way, so each pair with an image is found
once, and half the images' candidates are never looked at. The law adds the image's
share to its particle (``HaloPlan.reverse``, or at once at the image's owner row,
``HaloPlan.owner``); a pair with another rank's particle is on both ranks, as without
``newton``. It stays valid while no particle has moved more than ``skin / 2`` since the
build.

It is stored compressed (CSR): ``nbr[first[i]:first[i + 1]]``. Rows are built a
block at a time into a scratch of fixed width; a row that overflows reports its true
count, and the block is built again wider, so no pair is ever lost.
"""
import numpy as np
from numba import njit, prange, uint64

from .pairs import separation


@njit(inline="always")
def _take(i, j, x, nlocal, rlist2, rows, r, count):
    if j == i or (j < nlocal and j < i):
        return count
    if separation(x, i, j)[3] < rlist2:
        if count < rows.shape[1]:
            rows[r, count] = j
        count += 1
    return count


@njit(inline="always")
def _stencil(c, nc, reach):
    """The stencil of cell ``c``: its x and y ranges and the z range of each (ax, ay) row."""
    nx, ny, nz = nc[0], nc[1], nc[2]
    cz = c % nz
    cy = (c // nz) % ny
    cx = c // (ny * nz)
    return (max(cx - reach, 0), min(cx + reach + 1, nx), max(cy - reach, 0),
            min(cy + reach + 1, ny), max(cz - reach, 0), min(cz + reach + 1, nz))


@njit(parallel=True, cache=True, error_model="numpy")
def verlet_rows_linked(x, r0, r1, nlocal, cell, nc, reach, head, nxt, rlist2, rows, counts):
    """Rows ``r0 .. r1 - 1`` of the half list into the scratch ``rows[i - r0]``, from the
    linked cell list ``head``/``nxt`` of locals and ghosts.

    Cells are at least ``r_list / reach`` wide, so neighbours lie within ``reach`` cells
    along each axis: a (2 reach + 1)^3 stencil. Half-width cells (``reach = 2``) look
    at 125/8 = 15.6 instead of 27 cell volumes of candidates. Rows longer than the
    scratch are truncated but counted in ``counts``; returns the largest count. (A
    periodic axis holds twice the range, so a particle never meets its own image.)
    """
    ny, nz = nc[1], nc[2]
    for i in prange(r0, r1):
        x0, x1, y0, y1, z0, z1 = _stencil(cell[i], nc, reach)
        r = i - r0
        count = 0
        for ax in range(x0, x1):
            for ay in range(y0, y1):
                row = (ax * ny + ay) * nz
                for az in range(z0, z1):
                    j = head[row + az]
                    while j >= 0:
                        count = _take(i, j, x, nlocal, rlist2, rows, r, count)
                        j = nxt[j]
        counts[r] = count
    return _largest(counts, r1 - r0)


@njit(parallel=True, cache=True, error_model="numpy")
def verlet_rows_sorted(x, r0, r1, nlocal, cell, nc, reach, start, order, gstart, gorder,
                       in_cell_order, rlist2, rows, counts):
    """As :func:`verlet_rows_linked`, from the sorted cell lists of the locals
    (``start``/``order``) and of the ghosts (``gstart``/``gorder``), kept apart so that a
    row meets the local pairs j > i without looking at the others: with the locals
    ``in_cell_order`` (the simulation sorts them by cell at each build, so ``order`` is
    the identity), the locals of a stencil row's z run that come after ``i`` are the
    index range from ``i + 1``. The cells along z of a stencil row are consecutive, one
    run of each list.

    Branch free: every candidate is written at the running count, which only a kept one
    advances (whether a candidate lies within the list range is a coin toss the branch
    predictor would lose); once a row overflows the scratch, the writes stay in its last
    column and the count still tells. The indices of the candidates and of the scratch
    are unsigned, so that no load or store tests for a negative index (Python's
    wraparound): the dam break's 25 180 rows take 0.75 of the time they took with signed
    ones (18.5 -> 13.7 ms, the same lists). Measured against one sorted list of locals and
    ghosts whose candidates were each tested with branches: the dam break in its surge
    (25 180 particles, 1 rank) builds its list in 0.63-0.67 of the time (22.1-22.6 ->
    14.0-14.9 ms, its two cell sorts counted and the old one's not; the branches alone:
    0.9), and in.lj's whole rebuilds at 32 000 atoms take 0.54 of theirs.
    """
    ny, nz = nc[1], nc[2]
    last = uint64(rows.shape[1] - 1)
    for i in prange(r0, r1):
        x0, x1, y0, y1, z0, z1 = _stencil(cell[i], nc, reach)
        r = uint64(i - r0)
        ui = uint64(i)
        xi, yi, zi = x[ui, 0], x[ui, 1], x[ui, 2]
        count = uint64(0)
        for ax in range(x0, x1):
            for ay in range(y0, y1):
                row = (ax * ny + ay) * nz
                k0 = max(start[row + z0], i + 1) if in_cell_order else start[row + z0]
                for k in range(uint64(k0), uint64(start[row + z1])):
                    j = k if in_cell_order else uint64(order[k])
                    dx = xi - x[j, 0]
                    dy = yi - x[j, 1]
                    dz = zi - x[j, 2]
                    rows[r, min(count, last)] = j
                    count += uint64((dx * dx + dy * dy + dz * dz < rlist2) & (j > ui))
                for k in range(uint64(gstart[row + z0]), uint64(gstart[row + z1])):
                    j = uint64(gorder[k])
                    dx = xi - x[j, 0]
                    dy = yi - x[j, 1]
                    dz = zi - x[j, 2]
                    rows[r, min(count, last)] = j
                    count += uint64(dx * dx + dy * dy + dz * dz < rlist2)
        counts[r] = count
    return _largest(counts, r1 - r0)


@njit(inline="always")
def _largest(counts, m):
    most = 0
    for r in range(m):
        most = max(most, counts[r])
    return most


@njit(cache=True, error_model="numpy")
def _is_identity(order):
    for k in range(len(order)):
        if order[k] != k:
            return False
    return True


@njit(cache=True, error_model="numpy")
def pack_rows(rows, counts, m, nbr, first, r0, at):
    """Append ``m`` scratch rows to the flat list ``nbr`` from ``at``; sets ``first``
    (unsigned indices: no negative-index test at the copies)."""
    at = uint64(at)
    for r in range(uint64(m)):
        first[r0 + r] = at
        n = uint64(counts[r])
        for k in range(n):
            nbr[at + k] = rows[r, k]
        at += n
    return at


BLOCK = 4096  # rows built at a time: the scratch stays small while the list is exact
MAX_PAIRS = 2 ** 32 - 1
SPARE = 1.03  # room for more pairs at later builds (in.lj: under 1 % more over 1000 steps)


def verlet_list(x, nlocal, cell, nc, reach, linked, head, nxt, start, order, gstart, gorder,
                rlist2, width=64, nbr=None):
    """The half list of the first ``nlocal`` particles against all of ``x``, compressed:
    the neighbours of ``i`` are ``nbr[first[i]:first[i + 1]]``.

    Every local pair once (``j > i``, Newton's third law) and every pair of a local and a
    ghost of the cell list (the ghost's owner computes its own copy; a ``newton`` list's
    cell list leaves the mirrored images out). Rows are built ``BLOCK`` at a time into a
    scratch of ``width`` columns, which grows (and the block is built again) when a row
    overflows, then packed: the list costs 4 bytes per pair, where a padded table would
    cost its longest row (twice the mean: rows at a brick face hold all their ghost
    pairs) for every particle. ``nbr`` (the last build's array) is reused; without one,
    the rows are counted first, so that the array is allocated once, at its size.
    The cells: ``linked`` and ``head``/``nxt`` over locals and ghosts, else the sorted lists
    of the locals (``start``/``order``) and of the ghosts (``gstart``/``gorder``), from
    :func:`dd_sph.kernels.cells.sorted_cells`.
    Returns ``(nbr, first, width)``; both are 32-bit (unsigned: the pair loops then
    index with no negative-index wraparound test), so a rank holds at most 2^32 - 1 pairs;
    beyond, ``nbr`` and ``first`` are None (the caller stops).
    """
    first = np.empty(nlocal + 1, dtype=np.uint32)
    rows = np.empty((min(BLOCK, max(nlocal, 1)), width), dtype=np.int32)
    counts = np.empty(len(rows), dtype=np.int64)
    in_cell_order = not linked and _is_identity(order)

    def block(r0, r1):
        nonlocal rows
        while True:
            if linked:
                most = verlet_rows_linked(x, r0, r1, nlocal, cell, nc, reach, head, nxt, rlist2,
                                          rows, counts)
            else:
                most = verlet_rows_sorted(x, r0, r1, nlocal, cell, nc, reach, start, order,
                                          gstart, gorder, in_cell_order, rlist2, rows, counts)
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


@njit(cache=True, error_model="numpy")
def rows_below(nbr, first, n, limit):
    """The ``n`` rows of the compressed list ``nbr``/``first`` in a new order: first those
    whose neighbours all lie below the row ``limit``, then the others, each in increasing
    order; and how many come first. The order is unsigned, so that the rows it names are
    indexed with no negative-index test."""
    inner = np.empty(n, dtype=np.bool_)
    count = 0
    for i in range(n):
        below = True
        for k in range(first[i], first[i + 1]):
            if nbr[k] >= limit:
                below = False
                break
        inner[i] = below
        count += below
    order = np.empty(n, dtype=np.uint32)
    a, b = 0, count
    for i in range(n):
        if inner[i]:
            order[a] = i
            a += 1
        else:
            order[b] = i
            b += 1
    return order, count


def single_precision_slack(extent):
    """Bound on how far rounding positions within ``|x_d| <= extent`` to float32 moves
    them: at most ``extent 2^-24`` a component, ``sqrt(3) extent 2^-24`` in all. The
    rebuild test takes it off ``skin / 2`` when the built positions are kept in float32."""
    return float(np.sqrt(3.0) * 2.0 ** -24 * extent)


@njit(cache=True, error_model="numpy")
def first_moved_beyond(x, x0, n, d, limit):
    """Index of the first of ``n`` particles that moved more than ``limit`` along axis
    ``d`` since ``x0``, else -1."""
    for i in range(n):
        if abs(x[i, d] - x0[i, d]) > limit:
            return i
    return -1


@njit(cache=True, error_model="numpy")
def first_outside(x, n, lo, hi, periodic, mobile, masked):
    """Index of the first of ``n`` rows with ``x_d < lo_d`` or ``x_d >= hi_d`` along an
    axis ``d`` that is not ``periodic``, among those where ``mobile`` is true (all of them
    without ``masked``), else -1."""
    for i in range(n):
        if masked and not mobile[i]:
            continue
        for d in range(3):
            if not periodic[d] and (x[i, d] < lo[d] or x[i, d] >= hi[d]):
                return i
    return -1


@njit(cache=True, error_model="numpy")
def nearest_face(x, n, lo, hi, periodic, mobile, masked):
    """The smallest distance ``x_d - lo_d`` or ``hi_d - x_d`` of the first ``n`` rows (those
    where ``mobile`` is true, with ``masked``) along the axes that are not ``periodic``;
    inf without any."""
    near = np.inf
    for i in range(n):
        if masked and not mobile[i]:
            continue
        for d in range(3):
            if not periodic[d]:
                near = min(near, x[i, d] - lo[d], hi[d] - x[i, d])
    return near


@njit(cache=True, error_model="numpy")
def first_nonfinite(a, n):
    """Index of the first of ``n`` rows of ``a`` holding a NaN or infinity, else -1."""
    for i in range(n):
        for d in range(a.shape[1]):
            if not np.isfinite(a[i, d]):
                return i
    return -1
