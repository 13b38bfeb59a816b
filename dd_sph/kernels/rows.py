"""Row copies of the halo: the ghosts' rows from their sources and their sums back.

Rows are those of a 2D view ``(n, width)`` of a float64 field (a 1D field is
``(n, 1)``). Every kernel takes a tuple of such views, the fields of one message: a
message row holds their rows side by side, the first field's columns first, and
``xslot`` names the field that is shifted across a periodic seam (the positions; -1:
none). A swap with this rank itself copies (or adds) straight between rows of the same
arrays: its ghosts lie after every row it reads.
"""
from numba import njit


@njit(cache=True)
def gather_rows(arrays, rows, out, shift, xslot):
    """``out[k] = [a[rows[k]] for a in arrays]``, the field ``xslot`` plus ``shift``."""
    at = 0
    for f in range(len(arrays)):
        a = arrays[f]
        for k in range(len(rows)):
            r = rows[k]
            for c in range(a.shape[1]):
                out[k, at + c] = a[r, c] + shift[c] if f == xslot else a[r, c]
        at += a.shape[1]


@njit(cache=True)
def scatter_rows(arrays, start, buf):
    """``a[start + k] = `` the columns of ``a`` in ``buf[k]``, for every ``a`` in ``arrays``."""
    at = 0
    for f in range(len(arrays)):
        a = arrays[f]
        for k in range(buf.shape[0]):
            for c in range(a.shape[1]):
                a[start + k, c] = buf[k, at + c]
        at += a.shape[1]


@njit(cache=True)
def copy_rows(arrays, rows, start, shift, xslot):
    """``a[start + k] = a[rows[k]]`` (the field ``xslot`` plus ``shift[k]``), every ``a``."""
    for f in range(len(arrays)):
        a = arrays[f]
        for k in range(len(rows)):
            r = rows[k]
            for c in range(a.shape[1]):
                a[start + k, c] = a[r, c] + shift[k, c] if f == xslot else a[r, c]


@njit(cache=True)
def pack_rows(arrays, start, out):
    """``out[k] = [a[start + k] for a in arrays]``: ghost rows into one message."""
    at = 0
    for f in range(len(arrays)):
        a = arrays[f]
        for k in range(out.shape[0]):
            for c in range(a.shape[1]):
                out[k, at + c] = a[start + k, c]
        at += a.shape[1]


@njit(cache=True)
def add_rows(arrays, rows, buf):
    """``a[rows[k]] += `` the columns of ``a`` in ``buf[k]``; ``rows`` has no repeats (one
    ghost per source and swap)."""
    at = 0
    for f in range(len(arrays)):
        a = arrays[f]
        for k in range(len(rows)):
            r = rows[k]
            for c in range(a.shape[1]):
                a[r, c] += buf[k, at + c]
        at += a.shape[1]


@njit(cache=True)
def add_own_rows(arrays, rows, start):
    """``a[rows[k]] += a[start + k]`` for every ``a`` in ``arrays``, from the last ``k`` to
    the first: a row that two swaps copied (the lower and the upper one, in that order)
    takes the later swap's sum first, as the plan replayed backwards adds them."""
    for f in range(len(arrays)):
        a = arrays[f]
        for k in range(len(rows) - 1, -1, -1):
            r = rows[k]
            for c in range(a.shape[1]):
                a[r, c] += a[start + k, c]
