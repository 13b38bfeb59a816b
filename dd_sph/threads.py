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
        self.fbuf = np.empty((1, 0, 3))

    def chunks(self, p, first):
        """``(bounds, fbuf)`` for the particles ``p`` and their list's row offsets."""
        nchunks = numba.get_num_threads()
        bounds = row_chunks(first, p.n_local, nchunks)
        if nchunks > 1 and self.fbuf.shape[:2] != (nchunks, len(p.f)):
            self.fbuf = np.empty((nchunks, len(p.f), 3))
        return bounds, self.fbuf
