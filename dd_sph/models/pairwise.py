"""What the pair potentials given per type pair share: the symmetric type-pair matrices
of their constants and the per-thread force buffers of their threaded kernels (the
pattern of ``lj.lj_forces``: one chunk of rows per thread, each adding its forces into
its own buffer, summed in chunk order, so the forces depend on the thread count only).
"""
import numpy as np

from ..threads import ChunkBuffers
from .md import PointParticles


def type_matrix(pairs, ntypes, value, shape=()):
    """``M[a, b] = M[b, a] = value(pair)`` for every entry ``pair`` of ``pairs`` (with
    ``types = [a, b]``), a C-contiguous float array of shape (ntypes, ntypes) + ``shape``."""
    m = np.zeros((ntypes, ntypes) + tuple(shape))
    for p in pairs:
        a, b = p.types
        m[a, b] = m[b, a] = value(p)
    return m


class ThreadedPairs(PointParticles):
    """MD particles whose pair kernel takes the rows' chunk bounds and force buffers."""

    def __init__(self, cfg):
        super().__init__(cfg)
        self.buffers = ChunkBuffers()

    def chunks(self, p, first):
        """``(bounds, fbuf)``: one chunk of rows of about equal pair counts per thread."""
        return self.buffers.chunks(p, first)
