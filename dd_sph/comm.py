"""All communication of dd_sph: the only module that imports mpi4py.

``Comm`` wraps a communicator with the reductions of the step and the rank-0 helpers.
``HaloPlan`` makes the ghosts at a rebuild from the swaps of the decomposition
(decomposition.py) and replays the same plan between rebuilds (``forward``), as LAMMPS'
``Comm::borders`` / ``forward_comm`` and Cabana's ``Halo`` / ``Gather``: dimension by
dimension, one swap per face with the lower and upper neighbour (the sender applies
the periodic shift, ``pbc[iswap]`` in LAMMPS); a dimension's swaps also image the
ghosts of the dimensions before it, so that edge and corner images exist. ``reverse``
replays the plan backwards and adds what the ghost rows gathered to their sources
(``reverse_comm``), for models that hold each local-ghost pair once (``newton``).
``Migration`` hands particles that left the rank's region to the rank that owns them.
On one rank every swap is with itself and a send is a copy.
"""
import math
import os
import sys
import time
import traceback

import numpy as np

from .errors import UserError
from .kernels.rows import add_rows, gather_rows
from .kernels.verlet import first_moved_beyond
from .particles import NOT_GHOSTED

# A process started without a launcher (one rank, `python script.py`) is an Open MPI
# singleton, which by default first starts a runtime daemon so that it could spawn more
# processes; dd_sph never does, and without it MPI_Init takes 0.1 s less. Launched
# processes ignore the setting; so does every other MPI. A script of the user's that
# spawns processes (MPI.Comm.Spawn, mpi4py.futures) sets the variable to 0 itself.
os.environ.setdefault("OMPI_MCA_ess_singleton_isolated", "1")
from mpi4py import MPI  # noqa: E402  (MPI_Init reads the setting above)


# message tags, one per direction, so that left == right (two ranks) works
TAG_TO_LEFT = 11
TAG_TO_RIGHT = 12

# how long the ranks that raised an error wait for the others to raise it too
AGREE_SECONDS = 10.0
# set by a launcher (Open MPI, MPICH/Hydra, Slurm with PMI or PMIx) in its processes
LAUNCHER_VARIABLES = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK")


def world_rank():
    """This process's rank in MPI_COMM_WORLD (for messages printed by rank 0 only)."""
    return MPI.COMM_WORLD.Get_rank()


def finalize_and_exit(status):
    """End MPI and the process at once, skipping the interpreter's clean-up (for a file
    library left in a state that its own clean-up at exit would crash in)."""
    sys.stdout.flush()
    sys.stderr.flush()
    MPI.Finalize()
    os._exit(status)


def launcher_watch():
    """A function that tells whether the launcher that started this process has ended
    (its parent is gone: ``mpiexec`` or ``srun`` was killed). Ranks of a killed launcher
    would otherwise run on until the runtime notices, and write more files. A process
    that no launcher started never reports this (it may outlive its shell)."""
    if not any(k in os.environ for k in LAUNCHER_VARIABLES):
        return lambda: False
    parent = os.getppid()
    return lambda: os.getppid() != parent


def orphaned_exit(rank, step):
    """The launcher was killed: stop at once, writing nothing more."""
    sys.stderr.write(f"ERROR: the launcher of rank {rank} ended at step {step}: stopping "
                     "without writing further files\n")
    sys.stderr.flush()
    os._exit(2)


_CARTESIAN = {}  # (communicator, grid, periodic) -> (communicator, its Cartesian Comm)
_unanswered = []  # timed-out agreements, kept with the buffers that MPI may still fill


class Comm:
    """A communicator and the reductions of the step."""

    def __init__(self, mpi_comm=None):
        self.mpi = mpi_comm if mpi_comm is not None else MPI.COMM_WORLD
        self.rank = self.mpi.Get_rank()
        self.size = self.mpi.Get_size()
        # a communicator of its own for agreeing on errors: its barrier can never be
        # matched with a collective call of the step that other ranks are waiting in
        self._errors = self.mpi.Dup() if self.size > 1 else None

    def agree_or_abort(self, message, seconds=AGREE_SECONDS):
        """Called by each rank that raised a user error, before any collective clean-up.

        Returns when every rank raised one too (the checks of the step are collective, so
        they fail everywhere at once). An error that only some ranks met would leave the
        others waiting forever in the step's next collective call: after ``seconds`` this
        rank prints ``ERROR: message`` itself and aborts the whole job with exit status 2.
        """
        if self._errors is None:
            return
        request = self._errors.Ibarrier()
        deadline = time.monotonic() + seconds
        while not request.Test():
            if time.monotonic() > deadline:
                sys.stderr.write(f"ERROR: {message} (met on rank {self.rank} only; "
                                 "stopping every rank)\n")
                sys.stderr.flush()
                MPI.COMM_WORLD.Abort(2)
            time.sleep(0.002)

    def cartesian(self, grid, periodic):
        """This communicator as the MPI Cartesian topology ``grid`` (C order, ranks kept:
        no reordering), the one the halo and the migration talk through; made once per
        grid and kept (communicators are a finite resource of the MPI library)."""
        key = (id(self.mpi), tuple(grid), tuple(bool(p) for p in periodic))
        if key not in _CARTESIAN:
            cart = Comm.__new__(Comm)
            cart.mpi = self.mpi.Create_cart(list(grid), periods=list(key[2]), reorder=False)
            cart.rank, cart.size, cart._errors = self.rank, self.size, None
            cart.shifts = [tuple(-1 if r == MPI.PROC_NULL else r for r in cart.mpi.Shift(d, 1))
                           for d in range(3)]
            _CARTESIAN[key] = (self.mpi, cart)  # (the parent kept: its id stays its own)
        return _CARTESIAN[key][1]

    def neighbours(self, d):
        """``(lower, upper)`` ranks along dimension ``d`` of a :meth:`cartesian`
        communicator (``MPI_Cart_shift``), -1 where a wall closes the grid."""
        return self.shifts[d]

    # (on one rank a reduction is its argument: no call into MPI, 3 us a step less)
    def sum(self, value):
        return value if self.size == 1 else self.mpi.allreduce(value, op=MPI.SUM)

    def max(self, value):
        return value if self.size == 1 else self.mpi.allreduce(value, op=MPI.MAX)

    def sum_array(self, a):
        return self._reduce_array(a, MPI.SUM)

    def max_array(self, a):
        return self._reduce_array(a, MPI.MAX)

    def _reduce_array(self, a, op):
        if self.size == 1:
            return a.copy()
        out = np.empty_like(a)
        self.mpi.Allreduce(a, out, op=op)
        return out

    def first_given(self, obj):
        """The first rank's ``obj`` that is not None (in rank order), or None: the same
        on every rank."""
        return next((x for x in self.mpi.allgather(obj) if x is not None), None)

    def agree_on_fault(self, fault, seconds=AGREE_SECONDS):
        """After a call that every rank made: ``(the first rank's fault or None, alone)``,
        the same on every rank, ``fault`` being this rank's (None: none).

        A rank without a fault waits for the others as long as it takes (they may be slow
        writers). A rank with one waits ``seconds`` at most: a fault that made the call
        skip one of its own collective steps (parallel HDF5) holds the other ranks inside
        it, where no agreement can reach them; it then returns its own fault, ``alone``.
        """
        mine = np.array([fault is not None], dtype=np.int8)
        every = np.zeros(self.size, dtype=np.int8)
        request = self.mpi.Iallgather(mine, every)
        if fault is None:
            request.Wait()
        else:
            deadline = time.monotonic() + seconds
            while not request.Test():
                if time.monotonic() > deadline:
                    _unanswered.append((request, mine, every))
                    return fault, True
                time.sleep(0.002)
        if not every.any():
            return None, False
        return self.first_given(fault), False

    def first_error(self, record):
        """The record (a tuple starting with a particle id, or None) with the smallest id
        over all ranks, or None: lets every rank raise the same message."""
        found = [r for r in self.mpi.allgather(record) if r is not None]
        return min(found) if found else None

    def gather(self, obj):
        return self.mpi.gather(obj, root=0)

    def barrier(self):
        self.mpi.Barrier()

    def bcast(self, obj):
        return self.mpi.bcast(obj, root=0)

    def on_rank0(self, action):
        """Run ``action`` (file work) on rank 0 alone and share its outcome: the
        :class:`UserError` it raised there (no space, no permission, a damaged file) is
        raised on every rank with the same message. Returns ``action``'s result on
        rank 0, None on the others."""
        result = problem = None
        if self.rank == 0:
            try:
                result = action()
            except UserError as e:
                problem = (type(e), str(e))
        problem = self.bcast(problem)
        if problem:
            raise problem[0](problem[1])
        return result

    def bcast_arrays(self, arrays):
        """Rank 0's dict of numpy arrays on every rank: their shapes and types, then one
        buffer broadcast per array (no pickling of the data, no 2 GiB pickle limit)."""
        meta = self.bcast({k: (a.shape, a.dtype.str) for k, a in arrays.items()}
                          if self.rank == 0 else None)
        out = {}
        for k, (shape, dtype) in meta.items():
            a = np.ascontiguousarray(arrays[k]) if self.rank == 0 else np.empty(shape, dtype)
            if a.size:
                self.mpi.Bcast(a.reshape(-1), root=0)
            out[k] = a
        return out

    def ranks_on_node(self):
        """Number of ranks sharing this node (for the default thread count)."""
        node = self.mpi.Split_type(MPI.COMM_TYPE_SHARED)
        n = node.Get_size()
        node.Free()
        return n

    def sendrecv(self, send, dest, recv, source, tag):
        """Send ``send`` to ``dest``, receive into ``recv`` from ``source``.

        -1 means no neighbour (a wall: nothing goes or comes); the same rank is a copy.
        """
        if dest == self.rank and source == self.rank:
            recv[...] = send
            return
        self.mpi.Sendrecv(send, dest=_peer(dest), sendtag=tag,
                          recvbuf=recv, source=_peer(source), recvtag=tag)

    def sendrecv_count(self, n, dest, source, tag):
        out = np.zeros(1, dtype=np.int64)
        self.sendrecv(np.array([n], dtype=np.int64), dest, out, source, tag)
        return int(out[0])


def _peer(r):
    return MPI.PROC_NULL if r < 0 else r


def install_abort_hook():
    """On more than one rank, an uncaught exception prints its rank and traceback and
    aborts the whole job, so that no rank is left waiting in a collective."""
    if MPI.COMM_WORLD.Get_size() == 1 or getattr(sys.excepthook, "dd_sph", False):
        return
    previous = sys.excepthook

    def hook(kind, value, tb):
        rank = MPI.COMM_WORLD.Get_rank()
        text = "".join(traceback.format_exception(kind, value, tb))
        sys.stderr.write(f"[rank {rank}] {text}")
        sys.stderr.flush()
        try:
            MPI.COMM_WORLD.Abort(1)
        finally:
            previous(kind, value, tb)

    hook.dd_sph = True
    sys.excepthook = hook


class _Swap:
    """One exchange of the plan: local rows ``src`` go to ``dest`` shifted by ``shift``;
    ``count`` rows from ``source`` land at rows ``start:start + count``."""

    __slots__ = ("src", "shift", "dest", "source", "tag", "start", "count", "buf", "back")

    def __init__(self, src, shift, dest, source, tag):
        self.src, self.shift, self.dest, self.source, self.tag = src, shift, dest, source, tag
        self.start = self.count = 0
        self.buf = {}  # persistent send buffers of forward(), one per field
        self.back = {}  # persistent receive buffers of reverse(), one per row shape


class HaloPlan:
    """The ghost layer of width ``width`` around this rank's region, planned at a rebuild
    from the swaps of the decomposition (:mod:`dd_sph.decomposition`)."""

    def __init__(self, comm, decomposition, width):
        self.comm = comm.cartesian(decomposition.grid, decomposition.box.periodic)
        self.decomposition = decomposition
        self.width = width
        self.swaps = []

    def build(self, p):
        """Drop old ghosts, then plan and perform every swap, appending ghosts to ``p``.
        The swaps of a dimension select among the rows there are when it starts (the
        locals, then the ghosts of the dimensions before it too: LAMMPS' ``borders``)."""
        w, rank = self.width, self.comm.rank
        p.drop_ghosts()
        self.swaps = []
        lo, hi = self.decomposition.bounds(rank)
        specs = self.decomposition.swaps(rank, self.comm.neighbours)
        for d in range(3):
            c = p.x[: p.n_total, d]
            planned = []
            for spec in (s for s in specs if s.dim == d):
                if spec.dest < 0:
                    src = np.zeros(0, np.int64)
                elif spec.side == 0:
                    src = np.flatnonzero(c < lo[d] + w)
                else:
                    src = np.flatnonzero(c >= hi[d] - w)
                planned.append(_Swap(src, spec.shift, spec.dest, spec.source,
                                     TAG_TO_RIGHT if spec.side else TAG_TO_LEFT))
            for s in planned:
                self._build_swap(p, s)

    def _build_swap(self, p, s):
        s.count = self.comm.sendrecv_count(len(s.src), s.dest, s.source, s.tag)
        s.start = p.n_total
        p.reserve(s.start + s.count)
        for name in p.fields:
            if name not in NOT_GHOSTED:
                self._move(p, s, name, keep=False)
        p.n_ghost += s.count
        self.swaps.append(s)

    def _move(self, p, s, name, keep=True):
        """One field of one swap. ``keep``: forward's fields (float rows), moved by the
        rows kernel, straight into the ghost rows on a swap with this rank itself, else
        through a persistent send buffer (no allocation per step); the fields only a
        build sends go through a temporary."""
        a = getattr(p, name)
        if keep:
            rows = _rows(a)
            if s.dest == self.comm.rank and s.source == self.comm.rank:
                # (the sources all lie before the ghosts)
                gather_rows(rows, s.src, rows[s.start:s.start + s.count])
                if name == "x":
                    a[s.start:s.start + s.count] += s.shift
                return
            buf = s.buf.get(name)
            if buf is None or buf.shape[0] != len(s.src):
                buf = s.buf[name] = np.empty((len(s.src),) + a.shape[1:], dtype=a.dtype)
            gather_rows(rows, s.src, _rows(buf))
        else:
            buf = np.take(a, s.src, axis=0)
        if name == "x":
            buf += s.shift
        self.comm.sendrecv(buf, s.dest, a[s.start:s.start + s.count], s.source, s.tag)

    def forward(self, p, fields=("x",)):
        """Refresh the ghosts' ``fields`` from their sources, replaying the saved plan.

        Swaps run in plan order, so a ghost imaged again across y or z reads its
        already refreshed x-ghost source. No allocation after the first call.
        """
        for s in self.swaps:
            for name in fields:
                self._move(p, s, name)

    def reverse(self, arrays):
        """Add each array's ghost rows to the rows they were made from, replaying the plan
        backwards (LAMMPS' ``reverse_comm``): a ghost imaged again across y or z first
        hands its sum to its x-ghost source, which then hands everything to its owner.
        ``arrays``: per-row sums (forces, densities) that hold every row this rank has.
        Afterwards the locals hold their whole sums (the ghost rows: partial sums, scratch).
        """
        for s in reversed(self.swaps):
            for a in arrays:
                rows = _rows(a)
                ghosts = rows[s.start:s.start + s.count]
                if s.dest == self.comm.rank and s.source == self.comm.rank:
                    add_rows(rows, s.src, ghosts)
                    continue
                key = (rows.shape[1], a.dtype.str)
                back = s.back.get(key)
                if back is None or back.shape[0] != len(s.src):
                    back = s.back[key] = np.empty((len(s.src), rows.shape[1]), dtype=a.dtype)
                # the ghosts go back to where they came from; this rank's rows that another
                # rank holds as ghosts come back from there
                self.comm.sendrecv(ghosts, s.source, back, s.dest,
                                   TAG_TO_LEFT + TAG_TO_RIGHT - s.tag)
                add_rows(rows, s.src, back)


def _rows(a):
    """The 2D view (rows, values per row) of a field's contiguous array."""
    return a.reshape(a.shape[0], math.prod(a.shape[1:]))


class Migration:
    """Hands the locals that left this rank's region to the rank that now owns them, one
    dimension of the decomposition at a time."""

    def __init__(self, comm, decomposition):
        self.comm = comm.cartesian(decomposition.grid, decomposition.box.periodic)
        self.decomposition = decomposition
        self.sent = 0  # particles this rank has handed on, over all exchanges

    def exchange(self, p, hops=1):
        """Send leavers to the lower or upper neighbour along each split dimension,
        compact, append arrivals.

        Positions must already be wrapped into the box. Each hop is one swap with each
        neighbour per dimension. With ``hops = 1`` (the step) an owner that is not a
        neighbour stops the run: the record ``(id, x, owner)`` of such a particle is
        returned, and the caller raises. After the bounds moved (rebalancing) owners may
        be several regions away: with ``hops > 1`` such particles travel one region a hop
        towards their owner (by grid coordinate, not across the periodic seam), until no
        rank holds a particle that is not its own (one MAX reduction a hop);
        ``decomposition.max_hops`` hops always suffice.
        """
        for hop in range(hops):
            pending = 0
            for d in self.decomposition.split:
                bad, moved = self._hop(p, d, forward=hops > 1)
                if bad is not None:
                    return bad
                pending += moved
            if hops == 1 or not self.comm.max(pending):
                return None
        raise RuntimeError(f"particles still away from their owners after {hops} hops")

    def jumped(self, p, x_built):
        """The first particle, over ranks, that moved farther along a split dimension
        than the narrowest region since the positions ``x_built``: ``(id, x, dimension,
        limit)``, or None (collective)."""
        dec = self.decomposition
        for d in dec.split:
            limit = dec.narrowest(d)
            k = first_moved_beyond(p.x, x_built, p.n_local, d, limit)
            bad = self.comm.first_error((int(p.id[k]), p.x[k].tolist()) if k >= 0 else None)
            if bad is not None:
                return bad[0], bad[1], d, limit
        return None

    def _hop(self, p, d, forward):
        dec, rank = self.decomposition, self.comm.rank
        lower, upper = self.comm.neighbours(d)
        lo, hi = dec.bounds(rank)
        mine = dec.coords(np.array([rank]))[0, d]
        n = p.n_local
        x = p.x[:n, d]
        # only particles outside the region along d can have another owner along d (a
        # bound test per particle; owners are looked up for those few)
        outside = np.flatnonzero((x < lo[d]) | (x >= hi[d]))
        owner = dec.owner(p.x[outside])
        target = dec.coords(owner)[:, d]
        leaving = outside[target != mine]
        owner, target = owner[target != mine], target[target != mine]
        # the neighbours' coordinates along d (-1, which no target has, at a wall)
        lower_c, upper_c = (dec.coords(np.array([r]))[0, d] if r >= 0 else -1
                            for r in (lower, upper))
        go_lower = target == lower_c
        go_upper = ~go_lower & (target == upper_c)
        far = ~go_lower & ~go_upper
        if forward:
            go_lower |= far & (target < mine)
            go_upper |= far & (target > mine)
        else:
            k = np.flatnonzero(far)[:1]
            bad = self.comm.first_error((int(p.id[leaving[k[0]]]), p.x[leaving[k[0]]].tolist(),
                                         int(owner[k[0]])) if len(k) else None)
            if bad is not None:
                return bad, 0
        to_lower, to_upper = leaving[go_lower], leaving[go_upper]
        out = [(p.take_locals(to_lower), lower, upper, TAG_TO_LEFT),
               (p.take_locals(to_upper), upper, lower, TAG_TO_RIGHT)]
        stay = np.ones(n, dtype=bool)
        stay[leaving] = False
        p.keep_locals(stay)
        self.sent += len(to_lower) + len(to_upper)
        pending = 0
        for fields, dest, source, tag in out:
            count = self.comm.sendrecv_count(len(fields["id"]), dest, source, tag)
            arrived = {}
            for name, a in fields.items():
                arrived[name] = np.empty((count,) + a.shape[1:], dtype=a.dtype)
                self.comm.sendrecv(np.ascontiguousarray(a), dest, arrived[name], source, tag)
            if forward and count:
                pending += int(np.count_nonzero(dec.owner(arrived["x"]) != rank))
            p.append_locals(arrived)
        return None, pending


def id_blocks(natoms, nranks):
    """Bounds of the contiguous id blocks, block r = ids [b[r], b[r + 1]) with
    b[r] = ceil(r N / P), so that the block of an id is simply id * P // N."""
    return np.array([(r * natoms + nranks - 1) // nranks for r in range(nranks + 1)],
                    dtype=np.int64)


def to_id_blocks(comm, fields, natoms):
    """Redistribute particles so that rank r holds the id block r, sorted by id.

    ``fields`` maps names to local arrays (``"id"`` among them). One all-to-all of
    counts, then one Alltoallv per field; the received rows are scattered to their
    place in the block by id (no sort). Returns the block's arrays and its first id.
    """
    bounds = id_blocks(natoms, comm.size)
    dest = (fields["id"] * comm.size // max(natoms, 1)).astype(np.int32)
    order = np.argsort(dest, kind="stable")
    send_counts = np.bincount(dest, minlength=comm.size).astype(np.int64)
    recv_counts = np.empty(comm.size, dtype=np.int64)
    comm.mpi.Alltoall(send_counts, recv_counts)
    first, nrecv = int(bounds[comm.rank]), int(recv_counts.sum())
    out, place = {}, None
    for name in ["id"] + [k for k in fields if k != "id"]:
        a = np.ascontiguousarray(fields[name][order])
        width = int(np.prod(a.shape[1:]))
        recv = np.empty((nrecv,) + a.shape[1:], dtype=a.dtype)
        sc, rc = send_counts * width, recv_counts * width
        comm.mpi.Alltoallv([a, (sc, _displs(sc))], [recv, (rc, _displs(rc))])
        if place is None:
            place = recv - first  # the ids of the block, each exactly once
        block = np.empty_like(recv)
        block[place] = recv
        out[name] = block
    return out, first


def gather_by_id(comm, fields):
    """Every rank's particles on rank 0, sorted by id (a dict of arrays); None elsewhere."""
    parts = comm.gather(fields)
    if comm.rank != 0:
        return None
    merged = {k: np.concatenate([d[k] for d in parts]) for k in fields}
    order = np.argsort(merged["id"], kind="stable")
    return {k: a[order] for k, a in merged.items()}


def _displs(counts):
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
