"""Verlet neighbour lists with a skin, and the displacement test for their rebuild.

The list holds, for each local ``i``, every ``j`` with ``|x_i - x_j| < r_c + skin``
(Verlet 1967): each local pair once (``j > i``, Newton's third law) and every
local-ghost pair (the ghost's owner computes its own copy of the pair). It stays
valid while no particle has moved more than ``skin / 2`` since the build.

Rows have a fixed capacity ``nbr.shape[1]``; the build records the true count of
every row in ``nn`` and returns the largest, so that a caller whose capacity was
too small grows it and builds again instead of losing pairs.
"""
import numpy as np
from numba import njit, prange

from .pairs import separation


@njit(inline="always")
def _take(i, j, x, nlocal, rlist2, nbr, count):
    if j == i or (j < nlocal and j < i):
        return count
    if separation(x, i, j)[3] < rlist2:
        if count < nbr.shape[1]:
            nbr[i, count] = j
        count += 1
    return count


@njit(parallel=True, cache=True, error_model="numpy")
def verlet_build(x, nlocal, cell, nc, reach, linked, head, nxt, start, order, rlist2, nbr, nn):
    """Build the half list of the first ``nlocal`` particles against all of ``x``.

    Cells are at least ``r_list / reach`` wide, so neighbours lie within ``reach`` cells
    along each axis: a (2 reach + 1)^3 stencil. Half-width cells (``reach = 2``) look
    at 125/8 = 15.6 instead of 27 cell volumes of candidates. ``linked`` selects the
    cell layout: ``head``/``nxt`` (linked list) or ``start``/``order`` (sorted), where
    the cells along z of a stencil row are consecutive, one run of ``order``. Returns
    the largest row count; rows longer than the capacity are truncated in ``nbr`` but
    counted in ``nn``.
    """
    nx, ny, nz = nc[0], nc[1], nc[2]
    for i in prange(nlocal):
        c = cell[i]
        cz = c % nz
        cy = (c // nz) % ny
        cx = c // (ny * nz)
        z0 = max(cz - reach, 0)
        z1 = min(cz + reach + 1, nz)
        count = 0
        for ax in range(max(cx - reach, 0), min(cx + reach + 1, nx)):
            for ay in range(max(cy - reach, 0), min(cy + reach + 1, ny)):
                row = (ax * ny + ay) * nz
                if linked:
                    for az in range(z0, z1):
                        j = head[row + az]
                        while j >= 0:
                            count = _take(i, j, x, nlocal, rlist2, nbr, count)
                            j = nxt[j]
                else:
                    for k in range(start[row + z0], start[row + z1]):
                        count = _take(i, order[k], x, nlocal, rlist2, nbr, count)
        nn[i] = count
    most = 0
    for i in range(nlocal):
        most = max(most, nn[i])
    return most


@njit(parallel=True, cache=True, error_model="numpy")
def max_displacement2(x, x0, n):
    """Largest squared displacement of the first ``n`` particles since ``x0``."""
    d2 = np.zeros(n)
    for i in prange(n):
        d2[i] = ((x[i, 0] - x0[i, 0]) ** 2 + (x[i, 1] - x0[i, 1]) ** 2
                 + (x[i, 2] - x0[i, 2]) ** 2)
    return d2.max() if n > 0 else 0.0


@njit(cache=True, error_model="numpy")
def first_nonfinite(a, n):
    """Index of the first of ``n`` rows of ``a`` holding a NaN or infinity, else -1."""
    for i in range(n):
        for d in range(a.shape[1]):
            if not np.isfinite(a[i, d]):
                return i
    return -1
