"""Numba threads per rank, and the per-thread force buffers of the threaded pair loops."""
import os

import numba
import numpy as np

from .kernels.chunks import row_chunks


def default_threads(ranks_on_node):
    """Cores per rank: the cores this process is bound to when the launcher bound it
    (mpirun --bind-to, Slurm --cpus-per-task), else the node's cores over its ranks."""
    cores = os.cpu_count() or 1
    bound = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    return max(1, bound if bound < cores else cores // ranks_on_node)


def set_threads(n, comm):
    """Use ``n`` threads (0: :func:`default_threads`), at most Numba's pool; returns it."""
    if n <= 0:
        n = default_threads(comm.ranks_on_node())
    n = min(n, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(n)
    return n


class ChunkBuffers:
    """The rows' chunks of a threaded pair loop (``kernels/chunks.py``): one chunk of about
    equal pair count per thread, and a force buffer per chunk, grown on demand."""

    def __init__(self):
        self._stores = {}

    def chunks(self, p, first):
        """``(bounds, fbuf)`` for the particles ``p`` and their list's row offsets: the
        force buffers :meth:`buffer` gives for ``p.f``."""
        nchunks = numba.get_num_threads()
        return row_chunks(first, p.n_local, nchunks), self.buffer("f", nchunks, p.f)

    def buffer(self, key, nchunks, out):
        """The per-chunk buffers of the output ``out`` of the pair loop ``key``: a
        C-contiguous ``(nchunks, *out.shape)`` array, a view of a store that only grows (so
        the ghosts' count changing at every list build allocates nothing once the store
        holds the largest); for one chunk, ``out`` itself as ``(1, *out.shape)``."""
        if nchunks == 1:
            return out.reshape((1,) + out.shape)
        return self._view(key, (nchunks,) + out.shape)

    def outputs(self, key, nchunks, shape):
        """The output of the pair loop ``key`` whose start values are zero, shaped
        ``shape``, and its chunks' buffers: a C-contiguous ``(nchunks, *shape)`` view of a
        store that only grows, whose ``[0]`` is the output itself (chunk 0 adds there:
        ``chunk_target`` and ``add_chunks`` with ``first_is_out``)."""
        return self._view(key, (nchunks,) + tuple(shape))

    def _view(self, key, shape):
        """A C-contiguous ``shape`` view of the store ``key``, grown (by a quarter more)
        when it holds less."""
        size = int(np.prod(shape))
        store = self._stores.get(key)
        if store is None or len(store) < size:
            store = self._stores[key] = np.empty(int(size * 1.25) + 1)
        return store[:size].reshape(shape)
