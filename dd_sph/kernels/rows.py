"""Row copies of the halo: the ghosts' rows from their sources and their sums back.

Rows are those of a 2D view ``(n, width)`` of a field (a 1D field is ``(n, 1)``). Numpy's
fancy indexing moves one element at a time through a general iterator; these loops move
the rows of the halo four to eight times faster.
"""
from numba import njit


@njit(cache=True)
def gather_rows(a, rows, out):
    """``out[k] = a[rows[k]]`` (``out`` may be rows of ``a`` past every ``rows[k]``)."""
    for k in range(len(rows)):
        r = rows[k]
        for c in range(a.shape[1]):
            out[k, c] = a[r, c]


@njit(cache=True)
def add_rows(a, rows, b):
    """``a[rows[k]] += b[k]``; ``rows`` has no repeats (one ghost per source and swap)."""
    for k in range(len(rows)):
        r = rows[k]
        for c in range(a.shape[1]):
            a[r, c] += b[k, c]
