"""Rows cut into chunks, one per thread, for the threaded pair loops: each chunk adds its
forces into a buffer of its own (Newton's third law writes rows of other chunks) and the
buffers are summed in chunk order, so a result depends on the number of chunks, never on
the scheduling (the pattern of LAMMPS' OPENMP package, whose threads own force arrays
they reduce afterwards)."""
import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def row_chunks(first, nlocal, nchunks):
    """Row bounds that split the first ``nlocal`` rows into ``nchunks`` runs of about
    equal pair counts (rows near a brick face hold every ghost pair, so rows differ)."""
    bounds = np.empty(nchunks + 1, dtype=np.int64)
    total = np.int64(first[nlocal]) - np.int64(first[0])
    bounds[0] = 0
    c = 1
    for i in range(nlocal):
        done = np.int64(first[i + 1]) - np.int64(first[0])
        while c < nchunks and done * nchunks >= total * c:
            bounds[c] = i + 1
            c += 1
    while c <= nchunks:
        bounds[c] = nlocal
        c += 1
    return bounds

