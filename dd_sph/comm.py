"""All communication of dd_sph: the only module that imports mpi4py.

``Comm`` wraps a communicator with the reductions of the step and the rank-0 helpers.
``HaloPlan`` makes the ghosts at a rebuild from the swaps of the decomposition
(decomposition.py) and replays the same plan between rebuilds (``forward``), as LAMMPS'
``Comm::borders`` / ``forward_comm`` and Cabana's ``Halo`` / ``Gather``: dimension by
dimension, one swap per face with the lower and upper neighbour (the sender applies
the periodic shift, ``pbc[iswap]`` in LAMMPS); a dimension's swaps also image the
ghosts of the dimensions before it, so that edge and corner images exist. For models
that hold a pair of a local and a ghost once (``newton``), ``reverse`` replays the
plan's copies backwards and adds what a periodic image of this rank's own particle
gathered to it (``reverse_comm`` without messages): a pair with another rank's particle
is held by both ranks (``mirrored``), each adding to its own row. The images of the
rank's own particles whose shift points down are the mirrors of others (``mirrored``);
along the dimensions where no later swap sends to another rank they are not made.
``Migration`` hands particles that left the rank's region to the rank that owns them.
On one rank every swap is with itself and a send is a copy.

Compiled code that runs many steps in one call (``Model.fused_steps``) replays the halo
and reduces over ranks itself (:func:`replay`, :func:`any_rank`): it calls the MPI
library's C functions at the addresses :meth:`Comm.compiled` hands it.
"""
import ctypes
import faulthandler
import math
import os
import sys
import time
import traceback

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from .errors import UserError
from .kernels.loops import pick
from .kernels.rows import ADD_OWN_ROWS, COPY_ROWS, copy_rows, gather_rows, scatter_rows
from .kernels.verlet import first_moved_beyond

NO_RECORD = np.iinfo(np.int64).max  # Comm.first_error: no record on this rank
# set by a launcher (Open MPI, MPICH/Hydra, Slurm with PMI or PMIx) in its processes
LAUNCHER_VARIABLES = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK")


def launched():
    """Whether a launcher (``mpiexec``, ``srun``) started this process."""
    return any(k in os.environ for k in LAUNCHER_VARIABLES)


# A process started without a launcher (one rank, `python script.py`) is an Open MPI
# singleton, which by default first starts a runtime daemon so that it could spawn more
# processes; dd_sph never does, and without it MPI_Init takes 0.1 s less. Launched
# processes ignore the setting; so does every other MPI. A script of the user's that
# spawns processes (MPI.Comm.Spawn, mpi4py.futures) sets the variable to 0 itself
# (and OMPI_MCA_pml, below, to the layer its children use).
# A singleton talks to no other process, so it also takes Open MPI's own point-to-point
# layer (ob1) instead of probing UCX's transports for one: MPI_Init 0.2 s shorter. Never
# for launched processes, whose messages between nodes UCX may carry best. A variable
# the user set is kept.
os.environ.setdefault("OMPI_MCA_ess_singleton_isolated", "1")
if not launched():
    os.environ.setdefault("OMPI_MCA_pml", "ob1")
# A rank that crashes in compiled code (a segmentation fault, glibc aborting on a corrupt
# heap) prints its Python stack, the file and line that called the code, and dies by the
# signal, so that the launcher ends the job. Python's faulthandler writes without
# allocating; installed before MPI_Init, it keeps these signals from Open MPI's handler
# (``opal_signal``: a handler already there is not replaced), whose C backtrace names no
# Python line and which allocates, which can deadlock in a heap that the crash corrupted.
if not faulthandler.is_enabled() and sys.__stderr__ is not None:
    try:
        faulthandler.enable(file=sys.__stderr__)
    except (OSError, ValueError):  # (a stream without a file descriptor: left alone)
        pass
from mpi4py import MPI  # noqa: E402  (MPI_Init reads the settings above)


# message tags, one per direction, so that left == right (two ranks) works
TAG_TO_LEFT = 11
TAG_TO_RIGHT = 12

# how long the ranks that raised an error wait for the others to raise it too
AGREE_SECONDS = 10.0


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
    if not launched():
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

    def compiled(self):
        """This communicator as compiled code calls it (:func:`replay`,
        :func:`any_rank`): ``(size, the addresses of MPI_FUNCTIONS, the handles of the
        communicator, MPI_DOUBLE and MPI_MAX, MPI_PROC_NULL, requests, statuses, a
        reduction's two doubles)``; made once. None where the MPI library's functions
        cannot be found (the steps then go one by one)."""
        kept = getattr(self, "_compiled", None)
        if kept is None:
            try:  # (the symbols of mpi4py's module and of the MPI library it links)
                lib = ctypes.CDLL(MPI.__file__)
                fns = [ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
                       for name in MPI_FUNCTIONS]
            except (OSError, AttributeError):
                return None
            handle = {MPI._sizeof(kind) for kind in (MPI.Comm, MPI.Datatype, MPI.Op)}
            if len(handle) != 1:
                return None
            handles = np.array([MPI._handleof(h) for h in (self.mpi, MPI.DOUBLE, MPI.MAX)],
                               dtype=np.int32 if handle == {4} else np.intp)
            request = np.int32 if MPI._sizeof(MPI.Request) == 4 else np.intp
            kept = self._compiled = (
                self.size, np.array(fns, dtype=np.uintp), handles, np.int32(MPI.PROC_NULL),
                np.zeros(MAX_REQUESTS, dtype=request),
                np.zeros(MAX_REQUESTS * MPI._sizeof(MPI.Status), dtype=np.uint8), np.zeros(2))
        return kept

    def neighbours(self, d):
        """``(lower, upper)`` ranks along dimension ``d`` of a :meth:`cartesian`
        communicator (``MPI_Cart_shift``), -1 where a wall closes the grid."""
        return self.shifts[d]

    # (on one rank a reduction is its argument: no call into MPI, 3 us a step less)
    def sum(self, value):
        return value if self.size == 1 else self._reduce_number(value, MPI.SUM)

    def max(self, value):
        return value if self.size == 1 else self._reduce_number(value, MPI.MAX)

    def _reduce_number(self, value, op):
        """A number's reduction in a typed buffer, a float as float64 and a bool or an
        integer as int64 (so of the same kind on every rank): a third of the time of a
        pickled ``allreduce`` (3.5 against 12 us on two ranks of one machine)."""
        kind = np.asarray(value).dtype.kind
        if kind not in "biuf":
            raise TypeError(f"Comm.sum and Comm.max reduce numbers, not {type(value).__name__}")
        out = self._reduce_array(np.array([value], dtype=np.float64 if kind == "f" else np.int64),
                                 op)
        return out[0].item()

    def sum_array(self, a):
        return self._reduce_array(a, MPI.SUM)

    def max_array(self, a):
        return self._reduce_array(a, MPI.MAX)

    def max_array_while(self, a, work):
        """:meth:`max_array`, with ``work()`` done while the reduction travels
        (``MPI_Iallreduce``): its latency and ``work``'s messages overlap."""
        if self.size == 1:
            work()
            return a.copy()
        out = np.empty_like(a)
        request = self.mpi.Iallreduce(a, out, op=MPI.MAX)
        work()
        request.Wait()
        return out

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
        if self.size == 1:
            return record
        # the smallest id first, in a typed buffer (3.5 us): the records travel only when
        # some rank has one
        first = self._reduce_array(np.array([NO_RECORD if record is None else record[0]],
                                            dtype=np.int64), MPI.MIN)
        if first[0] == NO_RECORD:
            return None
        return min(r for r in self.mpi.allgather(record) if r is not None)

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

    def exchange(self, sends, recvs):
        """Post every receive ``(buffer, source, tag)``, then every send ``(buffer, dest,
        tag)``, and wait for all of them: the messages of one stage of the halo at once
        (at most one each way: one Sendrecv, which costs less than requests)."""
        if not sends and not recvs:
            return
        if len(sends) <= 1 and len(recvs) <= 1:
            send, dest, stag = sends[0] if sends else (None, MPI.PROC_NULL, 0)
            recv, source, rtag = recvs[0] if recvs else (None, MPI.PROC_NULL, 0)
            self.mpi.Sendrecv(send, dest=dest, sendtag=stag, recvbuf=recv, source=source,
                              recvtag=rtag)
            return
        requests = [self.mpi.Irecv(buf, source=source, tag=tag) for buf, source, tag in recvs]
        requests += [self.mpi.Isend(buf, dest=dest, tag=tag) for buf, dest, tag in sends]
        MPI.Request.Waitall(requests)

    def trade(self, parcels):
        """Hand packed rows (:meth:`Particles.pack`) to neighbours and take theirs, every
        parcel at once: ``parcels`` are ``(rows, dest, source, tag)``, the rows to send to
        ``dest`` and a parcel of the same kind to receive from ``source`` by ``tag`` (-1:
        no neighbour, nothing goes or comes). One exchange carries the counts of all, a
        second their rows; a parcel of no rows is no message, since both ends know its
        count. Returns the received rows, a parcel's in its place (none: no rows)."""
        counts = [np.zeros(1, dtype=np.int64) for _ in parcels]
        self.exchange([(np.array([len(rows)], dtype=np.int64), dest, tag)
                       for rows, dest, _, tag in parcels if dest >= 0],
                      [(c, source, tag) for c, (_, _, source, tag) in zip(counts, parcels)
                       if source >= 0])
        got = [np.empty(int(c[0]), dtype=rows.dtype) for c, (rows, *_) in zip(counts, parcels)]
        self.exchange([(_bytes(rows), dest, tag) for rows, dest, _, tag in parcels
                       if dest >= 0 and len(rows)],
                      [(_bytes(g), source, tag) for g, (_, _, source, tag) in zip(got, parcels)
                       if len(g)])
        return got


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


# ------------------------------------------------------------------ compiled calls
MAX_REQUESTS = 8  # room for the requests of one stage (its two swaps send and receive: 4)
MPI_FUNCTIONS = ("MPI_Sendrecv", "MPI_Isend", "MPI_Irecv", "MPI_Waitall", "MPI_Allreduce")
SENDRECV, ISEND, IRECV, WAITALL, ALLREDUCE = range(len(MPI_FUNCTIONS))


def _c_function(restype, *argtypes):
    """A compiled call of the C function at an address, ``f(address, *args)``, with the
    C types ``argtypes`` (None: an MPI handle, typed as given, an int or a pointer as the
    library's ``MPI_Comm`` is): the address is data and not a constant of the machine
    code, which so stays in Numba's cache."""
    @intrinsic
    def call(typingctx, address, *args):
        def codegen(context, builder, signature, llargs):
            ctypes_ = [given if want is None else want for want, given in zip(argtypes, args)]
            fnty = ir.FunctionType(context.get_value_type(restype),
                                   [context.get_value_type(t) for t in ctypes_])
            fn = builder.inttoptr(llargs[0], fnty.as_pointer())
            return builder.call(fn, [context.cast(builder, builder.extract_value(llargs[1], k),
                                                  args[k], ctypes_[k])
                                     for k in range(len(args))])
        return restype(address, types.StarArgTuple(args)), codegen
    return call


_ptr, _int = types.uintp, types.int32
_sendrecv = _c_function(_int, _ptr, _int, None, _int, _int, _ptr, _int, None, _int, _int, None,
                        _ptr)
_isend = _irecv = _c_function(_int, _ptr, _int, None, _int, _int, None, _ptr)
_waitall = _c_function(_int, _int, _ptr, _ptr)
_allreduce = _c_function(_int, _ptr, _ptr, _int, None, None, None)


@njit(inline="always")
def _ok(err):
    if err != 0:
        raise RuntimeError("an MPI call of a compiled step failed")


@njit(cache=True)
def any_rank(flag, mpi):
    """Whether ``flag`` is true on any rank (``MPI_Allreduce`` MAX; ``mpi``:
    :meth:`Comm.compiled`); ``flag`` itself on one rank."""
    size, fns, h, _, _, _, red = mpi
    if size == 1:
        return flag
    red[0] = 1.0 if flag else 0.0
    _ok(_allreduce(fns[ALLREDUCE], red[0:].ctypes.data, red[1:].ctypes.data, 1, h[1], h[2],
                   h[0]))
    return red[1] > 0.0


BEGIN, END, WHOLE = 0, 1, 2  # the parts of the plan that :func:`replay` makes


@njit(cache=True)
def replay(arrays, xslot, plan, mpi, part):
    """:meth:`HaloPlan.forward` (with images) from compiled code, from the plan laid out by
    :meth:`HaloPlan.compiled_plan`: stage after stage, its copies within the rank
    (``kernels.rows.copy_rows``), then its messages, every swap's rows gathered (x
    shifted), sent and received as :meth:`Comm.exchange` does (one ``MPI_Sendrecv`` for
    at most one message each way, else ``MPI_Irecv`` / ``MPI_Isend`` / ``MPI_Waitall``)
    and scattered to their ghost rows. The same rows and bits as the forward.

    ``part``: ``WHOLE``; or ``BEGIN``, the stages up to the last one with messages, whose
    messages it only posts, then ``END``, the wait for them, their scatter and the stages
    after it. In between, the rows below :meth:`HaloPlan.late_rows` are up to date: the
    pairs among them can be computed while the last messages travel (the overlap of
    communication and computation of LAMMPS' and HOOMD-blue's GPU paths)."""
    (src, src_bounds, starts, shifts, ends, copy_bounds, rows, row_bounds, rshift, dest,
     source, tag, rstart, rcount, in_bounds, swap_bounds, out, inbox, last) = plan
    _, fns, h, null, requests, statuses, _ = mpi
    stages = len(starts)
    if part != END:
        for c in range(stages if last < 0 else last + 1):
            _copy_stage(arrays, xslot, src, src_bounds, starts, shifts, ends, copy_bounds, c)
            s0, s1 = swap_bounds[c], swap_bounds[c + 1]
            sends = recvs = 0
            for s in range(s0, s1):
                if row_bounds[s + 1] > row_bounds[s]:
                    sends += 1
                    r = rows[row_bounds[s]:row_bounds[s + 1]]
                    gather_rows(arrays, r, r, out[row_bounds[s]:row_bounds[s + 1]], rshift[s],
                                xslot)
                recvs += rcount[s] > 0
            if c == last or sends > 1 or recvs > 1:
                k = _post(fns, h, requests, row_bounds, dest, source, tag, rcount, in_bounds,
                          out, inbox, s0, s1)
                if c == last:
                    continue
                _ok(_waitall(fns[WAITALL], k, requests.ctypes.data, statuses.ctypes.data))
            elif sends + recvs > 0:
                send, to, stag = out[0:0], null, np.int32(0)
                recv, frm, rtag = inbox[0:0], null, np.int32(0)
                for s in range(s0, s1):
                    if row_bounds[s + 1] > row_bounds[s]:
                        send, to, stag = out[row_bounds[s]:row_bounds[s + 1]], dest[s], tag[s]
                    if rcount[s] > 0:
                        recv, frm, rtag = inbox[in_bounds[s]:in_bounds[s + 1]], source[s], tag[s]
                _ok(_sendrecv(fns[SENDRECV], send.ctypes.data, send.size, h[1], to, stag,
                              recv.ctypes.data, recv.size, h[1], frm, rtag, h[0],
                              statuses.ctypes.data))
            _scatter(arrays, rstart, rcount, in_bounds, inbox, s0, s1)
    if part != BEGIN and last >= 0:
        s0, s1 = swap_bounds[last], swap_bounds[last + 1]
        k = 0
        for s in range(s0, s1):
            k += (row_bounds[s + 1] > row_bounds[s]) + (rcount[s] > 0)
        _ok(_waitall(fns[WAITALL], k, requests.ctypes.data, statuses.ctypes.data))
        _scatter(arrays, rstart, rcount, in_bounds, inbox, s0, s1)
        for c in range(last + 1, stages):  # (no later stage has messages)
            _copy_stage(arrays, xslot, src, src_bounds, starts, shifts, ends, copy_bounds, c)


@njit(cache=True)
def _copy_stage(arrays, xslot, src, src_bounds, starts, shifts, ends, copy_bounds, c):
    """Stage ``c``'s copies within the rank."""
    k0, k1 = copy_bounds[c], copy_bounds[c + 1]
    copy_rows(arrays, src[src_bounds[c]:src_bounds[c + 1]], starts[c], shifts[k0:k1],
              ends[k0:k1], xslot)


@njit(cache=True)
def _post(fns, h, requests, row_bounds, dest, source, tag, rcount, in_bounds, out, inbox, s0,
          s1):
    """The receives, then the sends of the swaps ``s0 .. s1 - 1`` as requests
    (``MPI_Irecv``, ``MPI_Isend``); returns how many."""
    k = 0
    for s in range(s0, s1):
        if rcount[s] > 0:
            recv = inbox[in_bounds[s]:in_bounds[s + 1]]
            _ok(_irecv(fns[IRECV], recv.ctypes.data, recv.size, h[1], source[s], tag[s], h[0],
                       requests[k:].ctypes.data))
            k += 1
    for s in range(s0, s1):
        if row_bounds[s + 1] > row_bounds[s]:
            send = out[row_bounds[s]:row_bounds[s + 1]]
            _ok(_isend(fns[ISEND], send.ctypes.data, send.size, h[1], dest[s], tag[s], h[0],
                       requests[k:].ctypes.data))
            k += 1
    return k


@njit(cache=True)
def _scatter(arrays, rstart, rcount, in_bounds, inbox, s0, s1):
    for s in range(s0, s1):
        if rcount[s] > 0:
            scatter_rows(arrays, rstart[s], inbox[in_bounds[s]:in_bounds[s + 1]])


class _Swap:
    """One exchange of the plan with another rank: local rows ``src`` go to ``dest``
    shifted by ``shift``; ``count`` rows from ``source`` land at rows ``start:start +
    count``."""

    __slots__ = ("src", "shift", "dest", "source", "tag", "start", "count", "buffers",
                 "read")

    def __init__(self, src, shift, dest, source, tag):
        self.src, self.shift, self.dest, self.source, self.tag = src, shift, dest, source, tag
        self.start = self.count = 0
        self.read = src  # the rows whose fields other than x it sends (HaloPlan.owner)
        self.buffers = {}  # persistent message buffers of forward

    def buffer(self, key, rows, width):
        """The persistent ``(rows, width)`` buffer ``key`` (no allocation per step)."""
        buf = self.buffers.get(key)
        if buf is None or buf.shape != (rows, width):
            buf = self.buffers[key] = np.empty((rows, width))
        return buf


class _Stage:
    """The swaps of one dimension: those with other ranks (``remote``), or, along a
    dimension of one region, its two swaps with this rank itself as one copy: rows
    ``src`` to the ghost rows from ``start`` on, the rows of copy ``s`` (up to
    ``ends[s]``) shifted by ``shifts[s]``."""

    __slots__ = ("remote", "src", "start", "shifts", "ends")

    def __init__(self, swaps, own):
        self.remote = [s for s, mine in zip(swaps, own) if not mine]
        copies = [s for s, mine in zip(swaps, own) if mine]
        self.src = np.concatenate([s.src for s in copies]) if copies else None
        self.start = copies[0].start if copies else 0
        self.shifts = np.array([s.shift for s in copies], dtype=np.float64).reshape(-1, 3)
        self.ends = np.cumsum([len(s.src) for s in copies], dtype=np.int64)
        # (a swap's ghost rows follow the last one's: the copies write one run of rows)
        assert all(b.start == a.start + a.count for a, b in zip(copies, copies[1:]))


class HaloPlan:
    """The ghost layer of width ``width`` around this rank's region, planned at a rebuild
    from the swaps of the decomposition (:mod:`dd_sph.decomposition`).

    ``forward`` (and, within the rank, ``reverse``) move float64 rows and replay the plan
    a dimension at a time: a dimension's swaps (to the lower and to the upper neighbour)
    select among the rows there are when it starts and fill ghost rows of their own, so
    they are independent and run at once. Each sends every field in one message (the
    fields' rows side by side); the swaps with this rank itself are one copy of every
    field (of :attr:`image_fields` at a build, where a model gives them)."""

    def __init__(self, comm, decomposition, width, image_fields=None, newton=False):
        self.comm = comm.cartesian(decomposition.grid, decomposition.box.periodic)
        self.decomposition = decomposition
        self.width = width
        # the fields a swap within the rank copies (None: every ghosted field), for a
        # model that reads an image's other fields at its owner (Model.image_fields)
        self.image_fields = image_fields
        # the swaps, by dimension: fixed by the grid and the box (the cuts move, the swaps'
        # neighbours and periodic shifts do not)
        specs = decomposition.swaps(self.comm.rank, self.comm.neighbours)
        self.specs = [[s for s in specs if s.dim == d] for d in range(3)]
        # for a model whose list is ``newton``, the dimensions from which on no swap sends
        # rows to another rank: their copies leave out the images :meth:`mirrored` names
        # (the list would not look at them, and no other rank receives them)
        rank = self.comm.rank
        sends = [s.dim for s in specs if s.dest >= 0 and not s.dest == s.source == rank]
        self.unmirrored_from = (max(sends) + 1 if sends else 0) if newton else 3
        self.stages = []  # one per dimension that has swaps, in plan order
        self._kept = {}  # fields -> (particles, capacity, row views, slot of x): _views
        self._copies = {}  # fields -> the plan laid end to end (compiled_plan)
        # per row (build): see the class; a simulation whose model does not read by owner
        # drops it once the mirrored rows are found
        self.owner = np.zeros(0, dtype=np.int64)
        self._lead = np.zeros(0, dtype=np.int8)  # per row (build): see :meth:`mirrored`

    def build(self, p):
        """Drop old ghosts, then plan and perform every swap, appending ghosts to ``p``.
        The swaps of a dimension select among the rows there are when it starts (the
        locals, then the ghosts of the dimensions before it too: LAMMPS' ``borders``).
        Along the dimensions from :attr:`unmirrored_from` on, the copies within the rank
        leave out the images that :meth:`mirrored` would name."""
        w, rank, n = self.width, self.comm.rank, p.n_local
        p.drop_ghosts()
        self.stages = []
        self._copies = {}
        lo, hi = self.decomposition.bounds(rank)
        self.owner = owner = np.arange(n, dtype=np.int64)  # (grown a stage at a time)
        self._lead = lead = np.zeros(n, dtype=np.int8)
        for d in range(3):
            c = p.x[: p.n_total, d]
            planned = []
            for spec in self.specs[d]:
                if spec.dest < 0:
                    src = np.zeros(0, np.int64)
                elif spec.side == 0:
                    src = np.flatnonzero(c < lo[d] + w)
                else:
                    src = np.flatnonzero(c >= hi[d] - w)
                if d >= self.unmirrored_from and spec.dest == spec.source == rank:
                    src = src[~_mirrors(lead[src], owner[src], spec.shift[d], n)]
                planned.append(_Swap(src, spec.shift, spec.dest, spec.source,
                                     TAG_TO_RIGHT if spec.side else TAG_TO_LEFT))
            if planned:
                first = p.n_total
                stage = _Stage(planned, self._build_stage(p, planned))
                self.stages.append(stage)
                self.owner = owner = np.concatenate(
                    [owner, np.arange(first, p.n_total, dtype=np.int64)])
                self._lead = lead = np.concatenate([lead, np.zeros(p.n_total - first, np.int8)])
                if stage.src is not None:  # (an image's source precedes it)
                    rows = slice(stage.start, stage.start + len(stage.src))
                    owner[rows] = owner[stage.src]
                    lead[rows] = _lead_of(lead[stage.src], stage)
        for stage in self.stages:
            for s in stage.remote:
                s.read = owner[s.src]

    def _build_stage(self, p, planned):
        """The swaps of one dimension at once, their ghost rows one after another in plan
        order: with other ranks through :meth:`Comm.trade` (every ghosted field of a row
        in one message), within the rank a copy field by field (``x`` shifted across
        the periodic seam) of the ghosted fields, or of :attr:`image_fields` alone (a
        ``by_owner`` model: the dam break's images carry 41 of their 198 bytes)."""
        rank = self.comm.rank
        own = [s.dest == s.source == rank for s in planned]
        copied = p.ghosted if self.image_fields is None else self.image_fields
        parcels = []
        for s, mine in zip(planned, own):
            if not mine:
                rows = p.pack(s.src, p.ghosted)
                rows["x"] += s.shift
                parcels.append((rows, s.dest, s.source, s.tag))
        got = self.comm.trade(parcels)[::-1]
        arrived = [None if mine else got.pop() for mine in own]
        start = p.n_total
        for s, rows in zip(planned, arrived):
            s.count = len(s.src) if rows is None else len(rows)
            s.start, start = start, start + s.count
        p.reserve(start)
        for s, rows in zip(planned, arrived):
            end = s.start + s.count
            if rows is None:
                for name in copied:
                    a = getattr(p, name)
                    a[s.start:end] = np.take(a, s.src, axis=0)
                p.x[s.start:end] += s.shift
            else:
                p.put_rows(s.start, rows)
        p.n_ghost = start - p.n_local
        return own

    def forward(self, p, fields=("x",), images=True):
        """Refresh the ghosts' ``fields`` from their sources, replaying the saved plan
        (``x`` shifted across the periodic seam as at the build).

        Dimensions run in plan order, so a ghost imaged again across y or z reads its
        already refreshed x-ghost source. With ``images=False`` (a model that reads
        through :attr:`owner`) the copies within the rank refresh x alone, and the
        messages take the other fields from the sources' owners. No allocation after the
        first call.
        """
        if not fields:
            return
        arrays, xslot = self._views(p, fields)
        copied, cslot = (arrays, xslot) if images else self._views(p, ("x",) * (xslot >= 0))
        for stage in self.stages:
            if stage.src is not None and copied:
                pick(COPY_ROWS, len(stage.src))(copied, stage.src, stage.start, stage.shifts,
                                                stage.ends, cslot)
            if stage.remote:
                self._forward_remote(stage.remote, arrays, xslot, images)

    def compiled_plan(self, p, fields):
        """The plan as one compiled call replays it (:func:`replay`; the forward with
        images): ``(arrays, xslot, plan, mpi)``, the row views of ``fields``, the stages
        laid end to end (every stage's copies within the rank, then its swaps with other
        ranks, their message buffers included) and :meth:`Comm.compiled`. Made once per
        build and fields."""
        arrays, xslot = self._views(p, fields)
        plan = self._copies.get(tuple(fields))
        if plan is None:
            plan = self._copies[tuple(fields)] = self._lay_out(sum(a.shape[1] for a in arrays))
        return arrays, xslot, plan, self.comm.compiled()

    def _lay_out(self, width):
        stages, remote = self.stages, [s for stage in self.stages for s in stage.remote]
        empty = np.zeros(0, dtype=np.int64)
        copies = [s for s in stages if s.src is not None]

        def bounds(counts):
            return np.cumsum([0] + list(counts), dtype=np.int64)

        sent, got = bounds(len(s.src) for s in remote), bounds(s.count for s in remote)
        return (np.concatenate([s.src for s in copies] + [empty]),
                bounds(0 if s.src is None else len(s.src) for s in stages),
                np.array([s.start for s in stages], dtype=np.int64),
                np.concatenate([s.shifts for s in copies] + [np.zeros((0, 3))]),
                np.concatenate([s.ends for s in copies] + [empty]),
                bounds(0 if s.src is None else len(s.ends) for s in stages),
                np.concatenate([s.src for s in remote] + [empty]), sent,
                np.array([s.shift for s in remote], dtype=np.float64).reshape(-1, 3),
                np.array([_peer(s.dest) for s in remote], dtype=np.int32),
                np.array([_peer(s.source) for s in remote], dtype=np.int32),
                np.array([s.tag for s in remote], dtype=np.int32),
                np.array([s.start for s in remote], dtype=np.int64),
                np.array([s.count for s in remote], dtype=np.int64), got,
                bounds(len(stage.remote) for stage in stages),
                np.empty((sent[-1], width)), np.empty((got[-1], width)), self._last_messages())

    def _last_messages(self):
        """The index of the plan's last stage with a message on this rank (-1: none)."""
        busy = [c for c, stage in enumerate(self.stages)
                if any(len(s.src) or s.count for s in stage.remote)]
        return busy[-1] if busy else -1

    def late_rows(self, p):
        """The first ghost row that the plan's last stage with messages writes (all of
        ``p``'s rows where there is none): :func:`replay` ``BEGIN`` leaves the rows below
        it up to date."""
        last = self._last_messages()
        if last < 0:
            return p.n_total
        return min(s.start for s in self.stages[last].remote)

    def _views(self, p, fields):
        """The 2D row views of ``p``'s ``fields`` and the slot of ``x`` among them (-1:
        none), made once per set of fields and again after ``p`` grows its arrays (a
        small system's step forwards in a few microseconds; making them took as long)."""
        fields = tuple(fields)  # (a model may name them in a list)
        kept = self._kept.get(fields)
        if kept is None or kept[0] is not p or kept[1] != p.capacity:
            views = tuple([_rows(getattr(p, name)) for name in fields])
            kept = self._kept[fields] = (p, p.capacity, views,
                                         fields.index("x") if "x" in fields else -1)
        return kept[2], kept[3]

    def _forward_remote(self, swaps, arrays, xslot, images):
        width = sum([a.shape[1] for a in arrays])
        sends, recvs = [], []
        for s in swaps:
            if len(s.src):
                out = s.buffer("out", len(s.src), width)
                gather_rows(arrays, s.src, s.src if images else s.read, out, s.shift, xslot)
                sends.append((out, s.dest, s.tag))
            if s.count:
                recvs.append((s.buffer("in", s.count, width), s.source, s.tag))
        self.comm.exchange(sends, recvs)
        for s in swaps:
            if s.count:
                scatter_rows(arrays, s.start, s.buffers["in"])

    def reverse(self, arrays):
        """Add each array's ghost rows that image this rank's own particles to the rows
        they were copied from, replaying the plan's copies backwards (LAMMPS'
        ``reverse_comm``, with no message): a ghost imaged again across y or z first hands
        its sum to the ghost it was copied from. ``arrays``: float64 per-row sums (forces,
        densities) that hold every row this rank has. Afterwards the locals hold their
        whole sums, since a pair with another rank's particle is held by both ranks (see
        :meth:`mirrored`); the ghost rows hold partial sums (scratch). The sums into a
        row are added in the plan's reverse order.
        """
        if not arrays:
            return
        rows = tuple([_rows(a) for a in arrays])
        for stage in reversed(self.stages):
            if stage.src is not None:
                pick(ADD_OWN_ROWS, len(stage.src))(rows, stage.src, stage.start, stage.ends)

    def drop_owners(self):
        """Free the rows' owners and shift directions (9 bytes a row), which a model that
        does not read by owner needs only up to :meth:`mirrored`; the next build makes
        them again."""
        self.owner = self._lead = None

    def mirrored(self, p):
        """The ghost rows a ``newton`` list leaves out of its cell list
        (``kernels/verlet.py``): the periodic images of this rank's own particles whose
        shift points down, its first nonzero component (along x, then y, then z)
        negative. A pair of local ``i`` and such an image of ``j`` (shifted by ``S``) is the
        pair of ``j`` and the image of ``i`` shifted by ``-S``, which the halo holds too
        (it holds every image within the ghost width of the region) and the list keeps:
        a pair with an image is found once, and the images' candidates are halved (LAMMPS'
        ``newton_pair on`` keeps such a pair once by a rule on the coordinates too). A
        ghost that images another rank's particle (received, or copied from such a ghost:
        :attr:`owner` is not a local) is never left out: that pair is held by both ranks,
        each adding to its own row, and no sum travels back. A copy within the rank takes
        its source's direction, or where the source is a local, its swap's shift's: the
        stages go along x, y, z in turn, so a copy of a ghost keeps the first nonzero
        component of its source's shift. Only the images that a later stage sends to
        another rank are left: :meth:`build` makes no others."""
        nt = p.n_total
        return np.flatnonzero(_is_mirror(self._lead[:nt], self.owner[:nt], p.n_local))


def _is_mirror(lead, owner, n):
    """Which rows (their leads and owners) :meth:`HaloPlan.mirrored` names: images of a
    local (``owner`` below ``n``) whose shift's first nonzero component is negative."""
    return (lead < 0) & (owner < n)


def _copied_lead(lead, own):
    """The sign of the first nonzero shift component of copies: their sources' ``lead``,
    or where that is 0 (a local), their own swap's shift's sign ``own``."""
    return np.where(lead != 0, lead, own)


def _lead_of(source, stage):
    """:func:`_copied_lead` of a stage's copies, from their sources' leads ``source``."""
    own = np.sign(stage.shifts.sum(axis=1)).astype(np.int8)  # (one axis each)
    return _copied_lead(source, np.repeat(own, np.diff(stage.ends, prepend=0)))


def _mirrors(lead, owner, shift, n):
    """Which of a copy's sources (their leads and owners) would become images that
    :meth:`HaloPlan.mirrored` names, shifted by ``shift`` along the swap's axis."""
    return _is_mirror(_copied_lead(lead, np.sign(shift)), owner, n)


def _bytes(packed):
    """The bytes of packed rows (:meth:`Particles.pack`), as a message carries them."""
    return packed.view(np.uint8)


def _rows(a):
    """The 2D view (rows, values per row) of a field's contiguous float64 array."""
    if a.dtype != np.float64:
        raise TypeError(f"the halo moves float64 rows, not {a.dtype}")
    return a if a.ndim == 2 else a.reshape(len(a), math.prod(a.shape[1:]))


class Migration:
    """Hands the locals that left this rank's region to the rank that now owns them, one
    dimension of the decomposition at a time."""

    def __init__(self, comm, decomposition):
        self.comm = comm.cartesian(decomposition.grid, decomposition.box.periodic)
        self.decomposition = decomposition
        self.sent = 0  # particles this rank has handed on, over all exchanges
        # per dimension: the grid coordinates of this rank and of its lower and upper
        # neighbours (-1, which no owner has, at a wall); the cuts move, the grid does not
        ranks = [(self.comm.rank, *self.comm.neighbours(d)) for d in range(3)]
        self._coords = [tuple(int(decomposition.coords(np.array([r]))[0, d]) if r >= 0 else -1
                              for r in ranks[d]) for d in range(3)]

    def exchange(self, p, hops=1, near=False):
        """Send leavers to the lower or upper neighbour along each split dimension,
        fill their places with the last locals (the order of the locals is not kept: the
        rebuild sorts them next), append arrivals.

        Positions must already be wrapped into the box. Each hop is one swap with each
        neighbour per dimension. With ``hops = 1`` (the step) an owner that is not a
        neighbour stops the run: the record ``(id, x, owner)`` of such a particle is
        returned, and the caller raises. That takes a reduction per dimension, left out
        with ``near``: the caller knows that every owner is at most a region away along
        each dimension (the jump check passed, :func:`checks.check_jumps`, and the cuts
        have not moved since the last build), and a farther one is then a fault of the
        code (RuntimeError, which aborts every rank). After the bounds moved (rebalancing)
        owners may be several regions away: with ``hops > 1`` such particles travel one
        region a hop towards their owner (by grid coordinate, not across the periodic
        seam), until no rank holds a particle that is not its own (one MAX reduction a
        hop); ``decomposition.max_hops`` hops always suffice.
        """
        for hop in range(hops):
            pending = 0
            for d in self.decomposition.split:
                bad, moved = self._hop(p, d, hops > 1, near)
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

    def _hop(self, p, d, forward, near):
        dec, rank = self.decomposition, self.comm.rank
        lower, upper = self.comm.neighbours(d)
        mine, lower_c, upper_c = self._coords[d]
        lo, hi = dec.bounds(rank)
        n = p.n_local
        x = p.x[:n, d]
        # only particles outside the region along d can have another owner along d (a
        # bound test per particle; owners are looked up for those few)
        leaving = outside = np.flatnonzero((x < lo[d]) | (x >= hi[d]))
        owner = target = outside
        if len(outside):
            owner = dec.owner(p.x[outside])
            target = dec.coords(owner)[:, d]
            leaving = outside[target != mine]
            owner, target = owner[target != mine], target[target != mine]
        go_lower = target == lower_c
        go_upper = ~go_lower & (target == upper_c)
        far = ~go_lower & ~go_upper
        if forward:
            go_lower |= far & (target < mine)
            go_upper |= far & (target > mine)
        elif near:
            if far.any():
                k = np.flatnonzero(far)[0]
                raise RuntimeError(f"particle {int(p.id[leaving[k]])} is more than a region "
                                   f"from its owner {int(owner[k])} after a passed jump check")
        else:
            k = np.flatnonzero(far)[:1]
            bad = self.comm.first_error((int(p.id[leaving[k[0]]]), p.x[leaving[k[0]]].tolist(),
                                         int(owner[k[0]])) if len(k) else None)
            if bad is not None:
                return bad, 0
        to_lower, to_upper = leaving[go_lower], leaving[go_upper]
        parcels = [(p.pack(to_lower), lower, upper, TAG_TO_LEFT),
                   (p.pack(to_upper), upper, lower, TAG_TO_RIGHT)]
        p.remove_locals(leaving)
        self.sent += len(to_lower) + len(to_upper)
        pending = 0
        for arrived in self.comm.trade(parcels):  # (both ways at once, a particle's
            if forward and len(arrived):         # every field in one message)
                pending += int(np.count_nonzero(dec.owner(arrived["x"]) != rank))
            p.append_locals(arrived)
        return None, pending


def id_blocks(natoms, nranks):
    """Bounds of the contiguous id blocks, block r = ids [b[r], b[r + 1]) with
    b[r] = ceil(r N / P), so that the block of an id is simply id * P // N."""
    return np.array([(r * natoms + nranks - 1) // nranks for r in range(nranks + 1)],
                    dtype=np.int64)


class IdBlocks:
    """Particles redistributed so that rank r holds the id block r, sorted by id
    (:func:`id_blocks`), one field at a time: ``blocks[name]`` (collective: every rank asks
    for the same fields in the same order) is the block's array of that field, made when
    asked, so that a frame written field by field holds one redistributed field at a time.

    ``fields`` maps names to local arrays (``"id"`` among them). One all-to-all of
    counts, then one Alltoallv per field; the received rows are scattered to their place
    in the block by id (no sort). ``first`` is the block's first id.
    """

    def __init__(self, comm, fields, natoms):
        self.comm, self.fields = comm, fields
        bounds = id_blocks(natoms, comm.size)
        dest = (fields["id"] * comm.size // max(natoms, 1)).astype(np.int32)
        self.order = np.argsort(dest, kind="stable")
        self.send_counts = np.bincount(dest, minlength=comm.size).astype(np.int64)
        self.recv_counts = np.empty(comm.size, dtype=np.int64)
        comm.mpi.Alltoall(self.send_counts, self.recv_counts)
        self.first = int(bounds[comm.rank])
        self.place = self._received("id") - self.first  # the block's ids, each once

    def _received(self, name):
        if self.comm.size == 1:  # (every row stays: the order is the identity, no copy)
            return self.fields[name]
        a = np.ascontiguousarray(self.fields[name][self.order])
        width = int(np.prod(a.shape[1:]))
        recv = np.empty((int(self.recv_counts.sum()),) + a.shape[1:], dtype=a.dtype)
        sc, rc = self.send_counts * width, self.recv_counts * width
        self.comm.mpi.Alltoallv([a, (sc, _displs(sc))], [recv, (rc, _displs(rc))])
        return recv

    def __getitem__(self, name):
        recv = self._received(name)
        block = np.empty_like(recv)
        block[self.place] = recv
        return block


def to_id_blocks(comm, fields, natoms):
    """Every field of :class:`IdBlocks` at once: ``(the block's arrays, its first id)``."""
    blocks = IdBlocks(comm, fields, natoms)
    return {name: blocks[name] for name in ["id"] + [k for k in fields if k != "id"]}, blocks.first


def gather_by_id(comm, fields):
    """Every rank's particles on rank 0, sorted by id (a dict of arrays); None elsewhere."""
    if comm.size == 1:  # (no pickled copy of the rows, no concatenated one)
        merged = fields
    else:
        parts = comm.gather(fields)
        if comm.rank != 0:
            return None
        merged = {k: np.concatenate([d[k] for d in parts]) for k in fields}
    order = np.argsort(merged["id"], kind="stable")
    return {k: a[order] for k, a in merged.items()}


def _displs(counts):
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
