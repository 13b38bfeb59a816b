"""Rows cut into chunks, one per thread, for the threaded pair loops: each chunk adds its
forces into a buffer of its own (Newton's third law writes rows of other chunks) and the
buffers are summed in chunk order, so a result depends on the number of chunks, never on
the scheduling (the pattern of LAMMPS' OPENMP package, whose threads own force arrays
they reduce afterwards).

A threaded pair loop over half-list rows reads::

    initialise out (the start values of the rows in written_rows)
    for c in prange(nchunks):
        target = chunk_target(buf, c, bounds, blocks)   # buf[0] is out itself for one chunk
        for i in rows bounds[c] .. bounds[c + 1]: add row i's and its pairs' terms to target
    add_chunks(buf, out, bounds, blocks)                # nothing for one chunk

so that one chunk gives the bits of the serial loop. A pass whose start values are zero
(the SPH correction, density-gradient and wall sums) keeps its output as ``buf[0]``
(``ChunkBuffers.outputs``, ``first_is_out``): chunk 0 adds there, and its buffer is
neither zeroed nor summed. ``blocks`` (:func:`touched_blocks`,
made with the list at each build) flags the blocks of ``BLOCK`` rows that a chunk writes:
only those of its buffer are zeroed and summed. With rows sorted by cell a chunk writes
its own rows, the first rows of the next chunk and the rows its pairs add to near its
part of the region (a periodic image's owner, ``HaloPlan.owner``: no image row): in the
quasi-2D dam break on two threads (25 180 locals, 20 144 ghosts, every one an image) the
chunks zero and sum 10 752 and 15 488 of the 45 324 rows, where from the chunk's first
row on they were 45 376 and 35 584.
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


BLOCK = 64  # rows per flag of :func:`touched_blocks`


@njit(cache=True, error_model="numpy")
def touched_blocks(nbr, first, owner, bounds, nrows):
    """``blocks[c, b] = 1`` when chunk ``c`` of the chunks ``bounds`` of the list
    ``nbr``, ``first`` writes a row of block ``b`` (rows ``b * BLOCK`` .. ``b * BLOCK +
    BLOCK - 1`` of ``nrows``): one of its own rows or the rows its pairs add to,
    ``owner[j]`` (``HaloPlan.owner``: a periodic image's particle). A pair loop
    that visits a subset of the list's pairs (the pairs within the support) writes a
    subset of these rows. The blocks no chunk flags (of periodic images alone) are the
    rows no pass writes or reads (:func:`written_rows`).
    Serial: once per build, a pass over the list (0.3 ms for the dam break's 450 000
    pairs), where a threaded kernel costs a second more to compile and more to load."""
    nchunks = len(bounds) - 1
    nb = (nrows + BLOCK - 1) // BLOCK
    blocks = np.zeros((nchunks, nb), dtype=np.uint8)
    for c in range(nchunks):
        for i in range(bounds[c], bounds[c + 1]):
            blocks[c, i // BLOCK] = 1
            for k in range(first[i], first[i + 1]):
                blocks[c, owner[nbr[k]] // BLOCK] = 1
    return blocks


@njit(inline="always")
def written_rows(blocks, k, nrows):
    """Rows ``lo, hi`` of block ``k`` (of ``nrows``) when a chunk writes there (``blocks``),
    else the empty range ``0, 0``: a pass sets the start values of those rows only, the
    others (periodic images, whose sums go to their owners) being neither written nor
    read. A pass's first loop runs over the blocks, ``for k in prange(blocks.shape[1])``."""
    for c in range(blocks.shape[0]):
        if blocks[c, k]:
            return k * BLOCK, min(k * BLOCK + BLOCK, nrows)
    return 0, 0


@njit(inline="always")
def chunk_target(buf, c, bounds, blocks, first_is_out=False):
    """Where chunk ``c`` of the chunks ``bounds`` adds its terms: ``buf[c]`` (``buf``: one
    C-contiguous array per chunk, each shaped as the output; for one chunk the output
    itself, as ``out.reshape((1,) + out.shape)``), zeroed in the blocks of rows
    ``blocks[c]`` flags (:func:`touched_blocks`) when there are several chunks. Always the
    one array ``buf[c]``: a loop that takes either the output or a buffer
    (``out if nchunks == 1 else buf[c]``) ran 35 % slower in the SPH density pass
    (parallel=True). ``first_is_out``: ``buf[0]`` is the output itself, whose start
    values are zero and already set (``ChunkBuffers.outputs``), so chunk 0 adds there
    and its rows are not zeroed again; :func:`add_chunks` then sums the chunks from 1 on,
    with the same bits, as 0 + b_0 = b_0."""
    b = buf[c]
    if len(bounds) > 2 and not (first_is_out and c == 0):
        rows = b.shape[0]
        for k in range(blocks.shape[1]):
            if blocks[c, k]:
                b[k * BLOCK:min(k * BLOCK + BLOCK, rows)] = 0.0
    return b


@njit(parallel=True, cache=True, error_model="numpy")
def add_chunks(buf, out, bounds, blocks, first_is_out=False):
    """out += buf[0] + buf[1] + ... in chunk order, element by element (blocks of rows in
    parallel), each buffer in the blocks ``blocks`` flags for its chunk
    (:func:`chunk_target`); nothing for one chunk (whose buffer is ``out``). ``out`` and
    each ``buf[c]`` are C-contiguous and alike. ``first_is_out``: ``buf[0]`` is ``out``,
    and the sum starts at ``buf[1]``."""
    nchunks = len(bounds) - 1
    rows = out.shape[0]
    if nchunks == 1 or rows == 0:
        return
    width = out.size // rows
    flat = out.reshape(out.size)
    parts = buf.reshape((nchunks, out.size))
    for k in prange(blocks.shape[1]):
        lo, hi = k * BLOCK * width, min(k * BLOCK + BLOCK, rows) * width
        for c in range(1 if first_is_out else 0, nchunks):
            if blocks[c, k]:
                for e in range(lo, hi):
                    flat[e] += parts[c, e]
