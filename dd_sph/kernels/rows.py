"""Row copies of the halo: the ghosts' rows from their sources and their sums back.

Rows are those of a 2D view ``(n, width)`` of a field (a 1D field is ``(n, 1)``).
Measured on 15 000 of 65 000 rows: the gather runs at 0.8 (1 column) to 2.2 (9 columns)
times the speed of ``np.take``, and on a swap with this rank itself it writes straight
into the ghost rows (``np.take`` into rows of its own source array would go through a
copy); the add runs 2.5 to 9 times as fast as numpy's ``a[rows] += b``.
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
