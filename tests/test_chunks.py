"""The row chunks of the threaded pair loops (dd_sph/kernels/chunks.py): the blocks of rows
a chunk writes against a brute-force set, and a scatter loop in chunks against a serial
count, with every buffer row that no flag covers left as NaN."""
import numpy as np
import pytest
from numba import njit, prange

from dd_sph.kernels.chunks import (BLOCK, add_chunks, chunk_target, row_chunks, touched_blocks,
                                   written_rows)


def chain_list(n, ghosts, reach, seed=3):
    """A half list over ``n`` locals sorted along a line (row i's locals j in i+1 ..
    i+reach) and ``ghosts`` ghost rows after them, each ghost the neighbour of a few
    locals near it along the line (as the images of a periodic face are)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        local = [j for j in range(i + 1, min(i + reach + 1, n)) if rng.random() < 0.7]
        g = n + (i * ghosts) // n
        near = [g + d for d in (-1, 0, 1) if n <= g + d < n + ghosts and rng.random() < 0.5]
        rows.append(local + near)
    first = np.zeros(n + 1, dtype=np.int32)
    first[1:] = np.cumsum([len(r) for r in rows])
    nbr = np.array([j for r in rows for j in r], dtype=np.int32)
    return nbr, first


def test_touched_blocks_are_the_blocks_of_each_chunks_rows_and_their_pairs():
    n, ghosts = 1000, 400
    nbr, first = chain_list(n, ghosts, 30)
    bounds = row_chunks(first, n, 3)
    blocks = touched_blocks(nbr, first, np.arange(n + ghosts), bounds, n + ghosts)
    assert blocks.shape == (3, -(-(n + ghosts) // BLOCK))
    for c in range(3):
        rows = set(range(bounds[c], bounds[c + 1]))
        rows |= set(nbr[first[bounds[c]]:first[bounds[c + 1]]].tolist())
        assert set(np.flatnonzero(blocks[c]).tolist()) == {r // BLOCK for r in rows}
    # rows in order: each chunk flags a part of the rows only (what the flags save)
    assert (blocks.sum(axis=1) < 0.7 * blocks.shape[1]).all()
    one = touched_blocks(nbr, first, np.arange(n + ghosts), row_chunks(first, n, 1), n + ghosts)
    assert np.array_equal(one[0], blocks.max(axis=0))  # one chunk: every row written
    # where the ghosts are periodic images of locals, a pair adds at the image's owner:
    # the blocks flagged are those of the owners' rows, and no ghost block
    owner = np.r_[np.arange(n), np.arange(ghosts) * 7 % n]
    blocks = touched_blocks(nbr, first, owner, bounds, n + ghosts)
    for c in range(3):
        rows = set(range(bounds[c], bounds[c + 1]))
        rows |= set(owner[nbr[first[bounds[c]]:first[bounds[c + 1]]]].tolist())
        assert set(np.flatnonzero(blocks[c]).tolist()) == {r // BLOCK for r in rows}
    assert not blocks[:, -(-n // BLOCK):].any()


@njit(parallel=True)
def count_pairs(nbr, first, owner, bounds, blocks, out, buf):
    """out[i] = 1 + the pairs of row i (both rows of a pair, the second at ``owner[j]``),
    threaded as the SPH loops are, with the start values in the written rows only."""
    for b in prange(blocks.shape[1]):
        lo, hi = written_rows(blocks, b, len(out))
        for i in range(lo, hi):
            out[i, 0] = 1.0 if i < len(first) - 1 else 0.0
            out[i, 1] = 0.0
    for c in prange(len(bounds) - 1):
        t = chunk_target(buf, c, bounds, blocks)
        for i in range(bounds[c], bounds[c + 1]):
            for k in range(first[i], first[i + 1]):
                t[i, 1] += 1.0
                t[owner[nbr[k]], 1] += 1.0
    add_chunks(buf, out, bounds, blocks)


@pytest.mark.parametrize("images", [False, True])
@pytest.mark.parametrize("chunks", [1, 2, 3, 5])
def test_chunked_scatter_equals_a_serial_count_and_reads_no_unflagged_row(chunks, images):
    """With the ghosts their own owners, or periodic images of locals (the sums at their
    owners): the count of a serial loop, and the rows of no chunk (the images') untouched."""
    n, ghosts = 1000, 400
    nbr, first = chain_list(n, ghosts, 30)
    owner = np.r_[np.arange(n), np.arange(ghosts) * 7 % n if images else np.arange(n, n + ghosts)]
    bounds = row_chunks(first, n, chunks)
    blocks = touched_blocks(nbr, first, owner, bounds, n + ghosts)
    out = np.full((n + ghosts, 2), np.nan)
    buf = np.full((chunks,) + out.shape, np.nan) if chunks > 1 else out.reshape((1,) + out.shape)
    count_pairs(nbr, first, owner, bounds, blocks, out, buf)
    rows = np.repeat(np.arange(n), np.diff(first))
    expect = np.bincount(np.r_[rows, owner[nbr]], minlength=n + ghosts)
    written = np.repeat(blocks.max(axis=0), BLOCK)[:n + ghosts] == 1
    assert np.array_equal(out[written, 1], expect[written])
    assert np.isnan(out[~written]).all() and (expect[~written] == 0).all()
    assert (~written).any() == images
    assert np.array_equal(out[written, 0], (np.arange(n + ghosts) < n)[written].astype(float))
    if chunks > 1:  # the rows no flag covers were never zeroed: their NaN went unread
        unflagged = np.repeat(blocks == 0, BLOCK, axis=1)[:, :n + ghosts]
        assert np.isnan(buf[:, :, 1][unflagged]).all() and unflagged.any()


@njit(parallel=True)
def sum_terms(nbr, first, owner, w, bounds, blocks, out, buf, first_is_out):
    """out[i] = sum of w over row i's pairs and half of w over the pairs that add at i as
    their ``owner[j]``, threaded as the SPH sums whose start is zero are."""
    for b in prange(blocks.shape[1]):
        lo, hi = written_rows(blocks, b, len(out))
        for i in range(lo, hi):
            out[i, 0] = 0.0
    for c in prange(len(bounds) - 1):
        t = chunk_target(buf, c, bounds, blocks, first_is_out)
        for i in range(bounds[c], bounds[c + 1]):
            for k in range(first[i], first[i + 1]):
                t[i, 0] += w[k]
                t[owner[nbr[k]], 0] += 0.5 * w[k]
    add_chunks(buf, out, bounds, blocks, first_is_out)


@pytest.mark.parametrize("chunks", [1, 2, 3, 5])
def test_an_output_that_is_its_first_chunk_gives_the_same_bits(chunks):
    """``ChunkBuffers.outputs``: chunk 0 adds into the output itself (start zero), and the
    sum is bit for bit that of a buffer of its own, with the images' rows untouched."""
    from dd_sph.threads import ChunkBuffers
    n, ghosts = 1000, 400
    nbr, first = chain_list(n, ghosts, 30)
    owner = np.r_[np.arange(n), np.arange(ghosts) * 7 % n]
    w = np.random.default_rng(2).uniform(0.1, 1.0, len(nbr))  # sums that round
    bounds = row_chunks(first, n, chunks)
    blocks = touched_blocks(nbr, first, owner, bounds, n + ghosts)
    out = np.full((n + ghosts, 1), np.nan)
    buf = np.full((chunks,) + out.shape, np.nan) if chunks > 1 else out.reshape((1,) + out.shape)
    sum_terms(nbr, first, owner, w, bounds, blocks, out, buf, False)
    own = ChunkBuffers().outputs("S", chunks, out.shape)
    own[:] = np.nan
    sum_terms(nbr, first, owner, w, bounds, blocks, own[0], own, True)
    assert np.array_equal(own[0], out, equal_nan=True)
    written = np.repeat(blocks.max(axis=0), BLOCK)[:n + ghosts] == 1
    assert np.isnan(own[0][~written]).all() and (~written).any()
    rows = np.repeat(np.arange(n), np.diff(first))
    expect = np.bincount(rows, w, n + ghosts) + np.bincount(owner[nbr], 0.5 * w, n + ghosts)
    assert np.allclose(own[0][written, 0], expect[written], rtol=1e-12)
