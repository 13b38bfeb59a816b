"""Rows cut into chunks, one per thread, for the threaded pair loops: each chunk adds its
forces into a buffer of its own (Newton's third law writes rows of other chunks) and the
buffers are summed in chunk order, so a result depends on the number of chunks, never on
the scheduling (the pattern of LAMMPS' OPENMP package, whose threads own force arrays
they reduce afterwards).

A threaded pair loop over half-list rows reads::

    initialise out (the start values of every row)
    for c in prange(nchunks):
        target = chunk_target(buf, c, bounds)   # buf[0] is out itself for one chunk
        for i in rows bounds[c] .. bounds[c + 1]: add row i's and its pairs' terms to target
    add_chunks(buf, out, bounds)                # nothing for one chunk

so that one chunk gives the bits of the serial loop.
"""
import numpy as np
from numba import njit, prange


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


@njit(inline="always")
def chunk_target(buf, c, bounds):
    """Where chunk ``c`` of the chunks ``bounds`` adds its terms: ``buf[c]`` (``buf``: one
    C-contiguous array per chunk, each shaped as the output; for one chunk the output
    itself, as ``out.reshape((1,) + out.shape)``), zeroed from row ``bounds[c]`` on when
    there are several chunks. A half list holds a local pair in the row of the smaller
    index (j > i, both list builders) and ghosts after the locals, so chunk c writes no
    row before its first. Always the one array ``buf[c]``: a loop that takes either the
    output or a buffer (``out if nchunks == 1 else buf[c]``) ran 35 % slower in the SPH
    density pass (parallel=True)."""
    b = buf[c]
    if len(bounds) > 2:
        b[bounds[c]:] = 0.0
    return b


@njit(parallel=True, cache=True, error_model="numpy")
def add_chunks(buf, out, bounds):
    """out += buf[0] + buf[1] + ... in chunk order, row by row (rows in parallel), each
    buffer from its chunk's first row on (:func:`chunk_target`); nothing for one chunk
    (whose buffer is ``out``). ``out`` and each ``buf[c]`` are C-contiguous and alike."""
    nchunks = len(bounds) - 1
    rows = out.shape[0]
    if nchunks == 1 or rows == 0:
        return
    width = out.size // rows
    flat = out.reshape((rows, width))
    parts = buf.reshape((nchunks, rows, width))
    for i in prange(rows):
        for d in range(width):
            acc = flat[i, d]
            for c in range(nchunks):
                if bounds[c] <= i:
                    acc += parts[c, i, d]
            flat[i, d] = acc
