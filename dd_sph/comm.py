"""All communication of dd_sph: the only module that imports mpi4py.

``Comm`` wraps a communicator with the reductions the step needs. ``HaloPlan``
makes the ghosts at a rebuild and replays the same plan between rebuilds
(``forward``), as LAMMPS' ``Comm::borders`` / ``forward_comm`` and Cabana's
``Halo`` / ``Gather``: first one swap per x face with the left and right rank
(the periodic shift is applied by the sender, ``pbc[iswap]`` in LAMMPS), then
the y and z faces, which are swaps with itself and also image the x ghosts so
that edge and corner images exist. On one rank every swap is with itself and a
send is a copy.
"""
import numpy as np
from mpi4py import MPI

# message tags, one per direction, so that left == right (two ranks) works
TAG_TO_LEFT = 11
TAG_TO_RIGHT = 12


class Comm:
    """A communicator and the reductions of the step."""

    def __init__(self, mpi_comm=None):
        self.mpi = mpi_comm if mpi_comm is not None else MPI.COMM_WORLD
        self.rank = self.mpi.Get_rank()
        self.size = self.mpi.Get_size()

    def sum(self, value):
        return self.mpi.allreduce(value, op=MPI.SUM)

    def max(self, value):
        return self.mpi.allreduce(value, op=MPI.MAX)

    def min(self, value):
        return self.mpi.allreduce(value, op=MPI.MIN)

    def sum_array(self, a):
        out = np.empty_like(a)
        self.mpi.Allreduce(a, out, op=MPI.SUM)
        return out

    def max_array(self, a):
        out = np.empty_like(a)
        self.mpi.Allreduce(a, out, op=MPI.MAX)
        return out

    def ranks_on_node(self):
        """Number of ranks sharing this node (for the default thread count)."""
        node = self.mpi.Split_type(MPI.COMM_TYPE_SHARED)
        n = node.Get_size()
        node.Free()
        return n

    def barrier(self):
        self.mpi.Barrier()

    def exchange(self, send, dest, recv_shape, source, tag):
        """Send ``send`` to ``dest`` and receive an array of ``recv_shape`` from ``source``.

        ``dest``/``source`` of -1 mean no neighbour (a wall); the same rank means a copy.
        """
        if dest == self.rank and source == self.rank:
            return send.copy()
        recv = np.empty(recv_shape, dtype=send.dtype)
        self.mpi.Sendrecv(send, dest=_peer(dest), sendtag=tag,
                          recvbuf=recv, source=_peer(source), recvtag=tag)
        return recv

    def exchange_count(self, n, dest, source, tag):
        if dest == self.rank and source == self.rank:
            return n
        out = np.zeros(1, dtype=np.int64)
        self.mpi.Sendrecv(np.array([n], dtype=np.int64), dest=_peer(dest), sendtag=tag,
                          recvbuf=out, source=_peer(source), recvtag=tag)
        return int(out[0])


def _peer(r):
    return MPI.PROC_NULL if r < 0 else r


class _Swap:
    """One exchange of the plan: rows ``src`` go to ``dest`` shifted by ``shift``;
    ``count`` rows from ``source`` land at ``start``."""

    __slots__ = ("src", "shift", "dest", "source", "tag", "start", "count")

    def __init__(self, src, shift, dest, source, tag):
        self.src, self.shift, self.dest, self.source, self.tag = src, shift, dest, source, tag
        self.start = 0
        self.count = 0


class HaloPlan:
    """Ghost layer of width ``width`` around this rank's slab, planned at a rebuild."""

    # per-particle fields a ghost carries when it is made
    BUILD_FLOAT = ("x", "v", "mass")
    BUILD_INT = ("id", "type")

    def __init__(self, comm, slabs, width):
        self.comm = comm
        self.slabs = slabs
        self.width = width
        self.swaps = []

    def build(self, p):
        """Drop old ghosts, then plan and perform every swap, appending ghosts to ``p``."""
        box, w, rank = self.slabs.box, self.width, self.comm.rank
        p.drop_ghosts()
        self.swaps = []
        left, right = self.slabs.neighbours(rank)
        lo, hi = self.slabs.lo(rank), self.slabs.hi(rank)
        L = box.edges[0]
        xs = p.x[: p.n_local, 0]
        to_left = np.flatnonzero(xs < lo + w)
        to_right = np.flatnonzero(xs >= hi - w)
        # the sender applies the periodic shift when its particles cross x = box.lo / box.hi
        shift_l = np.array([L if rank == 0 else 0.0, 0.0, 0.0])
        shift_r = np.array([-L if rank == self.slabs.nranks - 1 else 0.0, 0.0, 0.0])
        swaps_x = [_Swap(to_left, shift_l, left, right, TAG_TO_LEFT),
                   _Swap(to_right, shift_r, right, left, TAG_TO_RIGHT)]
        for s in swaps_x:
            if s.dest < 0:
                s.src = s.src[:0]
            self._perform_build(p, s)
        for d in (1, 2):
            if not box.periodic[d]:
                continue
            n = p.n_total
            c = p.x[:n, d]
            shift = np.zeros(3)
            shift[d] = box.edges[d]
            pair = [_Swap(np.flatnonzero(c < box.lo[d] + w), shift, rank, rank, 0),
                    _Swap(np.flatnonzero(c >= box.hi[d] - w), -shift, rank, rank, 0)]
            for s in pair:
                self._perform_build(p, s)

    def _perform_build(self, p, s):
        c = self.comm
        s.count = c.exchange_count(len(s.src), s.dest, s.source, s.tag)
        fl = np.concatenate([_column(getattr(p, k)[s.src]) for k in self.BUILD_FLOAT], axis=1)
        fl[:, 0:3] += s.shift
        it = np.stack([getattr(p, k)[s.src].astype(np.int64) for k in self.BUILD_INT], axis=1)
        rf = c.exchange(fl, s.dest, (s.count, fl.shape[1]), s.source, s.tag)
        ri = c.exchange(it, s.dest, (s.count, it.shape[1]), s.source, s.tag)
        s.start = p.n_total
        p.reserve(s.start + s.count)
        sl = slice(s.start, s.start + s.count)
        col = 0
        for k in self.BUILD_FLOAT:
            a = getattr(p, k)
            width = 1 if a.ndim == 1 else a.shape[1]
            a[sl] = rf[:, col] if a.ndim == 1 else rf[:, col:col + width]
            col += width
        for j, k in enumerate(self.BUILD_INT):
            getattr(p, k)[sl] = ri[:, j]
        p.n_ghost += s.count
        self.swaps.append(s)

    def forward(self, p, fields=("x",)):
        """Refresh the ghosts' ``fields`` from their sources, replaying the saved plan."""
        c = self.comm
        for s in self.swaps:
            for k in fields:
                a = getattr(p, k)
                buf = a[s.src]
                if k == "x":
                    buf += s.shift
                a[s.start:s.start + s.count] = c.exchange(
                    buf, s.dest, (s.count,) + a.shape[1:], s.source, s.tag)


def _column(a):
    return a.reshape(len(a), int(np.prod(a.shape[1:]))).astype(np.float64, copy=False)
