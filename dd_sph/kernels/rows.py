"""Row copies of the halo: the ghosts' rows from their sources and their sums back.

Rows are those of a 2D view ``(n, width)`` of a float64 field (a 1D field is
``(n, 1)``). Every kernel takes a tuple of such views, the fields of one message: a
message row holds their rows side by side, the first field's columns first, and
``xslot`` names the field that is shifted across a periodic seam (the positions; -1:
none). A swap with this rank itself copies (or adds) straight between rows of the same
arrays: its ghosts lie after every row it reads.
"""
from numba import njit, prange

from .loops import serial_and_threaded


@njit(inline="always")
def _put(dst, i, d0, src, r, s0, w, add):
    """``dst[i, d0:d0 + w] = src[r, s0:s0 + w]`` (``+=`` with ``add``), written out for the
    widths the models move (1: rho, p; 3: x, v, f; 6: the SPH correction's A and L): a
    loop of a run-time width per row cost three times as much for a 1D field."""
    if w == 1:
        if add:
            dst[i, d0] += src[r, s0]
        else:
            dst[i, d0] = src[r, s0]
    elif w == 3:
        if add:
            dst[i, d0] += src[r, s0]
            dst[i, d0 + 1] += src[r, s0 + 1]
            dst[i, d0 + 2] += src[r, s0 + 2]
        else:
            dst[i, d0] = src[r, s0]
            dst[i, d0 + 1] = src[r, s0 + 1]
            dst[i, d0 + 2] = src[r, s0 + 2]
    elif w == 6:  # the correction sums A and matrices L (symmetric 3 x 3)
        for c in range(6):
            if add:
                dst[i, d0 + c] += src[r, s0 + c]
            else:
                dst[i, d0 + c] = src[r, s0 + c]
    else:
        for c in range(w):
            if add:
                dst[i, d0 + c] += src[r, s0 + c]
            else:
                dst[i, d0 + c] = src[r, s0 + c]


@njit(cache=True)
def gather_rows(arrays, rows, read, out, shift, xslot):
    """``out[k] = [a[rows[k]] for a in arrays]``, the field ``xslot`` plus ``shift``, the
    other fields from the rows ``read[k]`` (``rows``, or their owners: ``HaloPlan.owner``)."""
    at = 0
    for f in range(len(arrays)):
        a = arrays[f]
        w = a.shape[1]
        if f == xslot:  # the positions: three columns
            for k in range(len(rows)):
                r = rows[k]
                out[k, at] = a[r, 0] + shift[0]
                out[k, at + 1] = a[r, 1] + shift[1]
                out[k, at + 2] = a[r, 2] + shift[2]
        else:
            _gather_field(out, at, a, read)
        at += w


@njit(cache=True)
def _gather_field(out, at, a, read):
    """``out[k, at:at + w] = a[read[k]]``: one field of :func:`gather_rows`, a call of its
    own (inlined in the loop over the fields' tuple, the copy of two 1D fields took ten
    times as long as that of one)."""
    w = a.shape[1]
    for k in range(len(read)):
        _put(out, k, at, a, read[k], 0, w, False)


@njit(cache=True)
def scatter_rows(arrays, start, buf):
    """``a[start + k] = `` the columns of ``a`` in ``buf[k]``, for every ``a`` in ``arrays``."""
    at = 0
    for f in range(len(arrays)):
        a = arrays[f]
        w = a.shape[1]
        for k in range(buf.shape[0]):
            _put(a, start + k, 0, buf, k, at, w, False)
        at += w


def _copy_rows(arrays, rows, start, shifts, ends, xslot):
    """``a[start + k] = a[rows[k]]`` for every ``a``, the field ``xslot`` plus
    ``shifts[s]`` for the rows ``k`` of swap ``s``: ``ends[s - 1] <= k < ends[s]``. The
    rows a stage writes lie after every row it reads, so its rows run in parallel."""
    for f in range(len(arrays)):
        a = arrays[f]
        w = a.shape[1]
        if f == xslot:  # the positions: three columns
            for s in range(len(ends)):
                s0, s1, s2 = shifts[s, 0], shifts[s, 1], shifts[s, 2]
                k0 = 0 if s == 0 else ends[s - 1]  # (a prange over a conditional ran serial)
                for k in prange(k0, ends[s]):
                    r = rows[k]
                    a[start + k, 0] = a[r, 0] + s0
                    a[start + k, 1] = a[r, 1] + s1
                    a[start + k, 2] = a[r, 2] + s2
        else:
            for k in prange(len(rows)):
                _put(a, start + k, 0, a, rows[k], 0, w, False)


def _add_own_rows(arrays, rows, start, ends):
    """``a[rows[k]] += a[start + k]`` for every ``a`` in ``arrays``, swap by swap from the
    last (``ends``: the swaps' ends, as in :func:`_copy_rows`): a row that two swaps
    copied (the lower and the upper one, in that order) takes the later swap's sum first,
    as the plan replayed backwards adds them. A swap copies a row once, so its rows run
    in parallel."""
    for f in range(len(arrays)):
        a = arrays[f]
        w = a.shape[1]
        for back in range(len(ends)):  # (a loop of negative step kept prange serial)
            s = len(ends) - 1 - back
            k0 = 0 if s == 0 else ends[s - 1]
            for k in prange(k0, ends[s]):
                _put(a, rows[k], 0, a, start + k, 0, w, True)


# serial and threaded (kernels/loops.py: the threaded ones from THREADED_ROWS rows on)
COPY_ROWS, ADD_OWN_ROWS = serial_and_threaded(_copy_rows), serial_and_threaded(_add_own_rows)
copy_rows = COPY_ROWS[0]  # the serial one, which the compiled halo replay calls (comm.py)
