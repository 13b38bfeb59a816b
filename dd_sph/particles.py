"""Structure-of-arrays particle store laid out as ``[locals | ghosts]``.

Every per-particle field is one contiguous array with a capacity of at least
``n_local + n_ghost`` rows; capacity grows geometrically so that steady runs
allocate nothing. The base fields below are always there; a model adds its own
(``Model.fields``; SPH: ``rho``, ``p``, ``fixed``, ``L``). Ghosts are always the tail and
are dropped before locals are reordered, migrated or compacted.
"""
import math

import numpy as np

from .heap import release_freed

# name -> (dtype, trailing shape)
BASE_FIELDS = {
    "id": (np.int64, ()),
    "type": (np.int32, ()),
    "x": (np.float64, (3,)),
    "v": (np.float64, (3,)),
    "f": (np.float64, (3,)),
    "mass": (np.float64, ()),
    # periodic images crossed since the start (LAMMPS' image flags): the unwrapped
    # position is x + image * edges; kept by the locals only
    "image": (np.int32, (3,)),
}
# fields a ghost row does not carry: forces are its owner's, images its owner's count
NOT_GHOSTED = ("f", "image")
# a field up to this size is reordered whole, a larger one a column at a time
WHOLE_FIELD_BYTES = 1 << 20


class Particles:
    """Locals followed by ghosts; ``self.<field>[:n_local]`` are the owned particles."""

    def __init__(self, capacity=0, extra_fields=None):
        self.fields = {**BASE_FIELDS, **(extra_fields or {})}
        self.ghosted = tuple(name for name in self.fields if name not in NOT_GHOSTED)
        self._row_types = {}  # names -> the structured dtype of their rows (row_type)
        self.n_local = 0
        self.n_ghost = 0
        self._cap = 0
        for name, (dtype, shape) in self.fields.items():
            setattr(self, name, np.zeros((0,) + shape, dtype=dtype))
        self.reserve(capacity)

    @classmethod
    def from_arrays(cls, ids, types, x, v, mass, extra_fields=None, **extra):
        """Locals from arrays; ``extra`` gives initial values of extra fields (else zero).
        The arrays get the room of one growth at once (:meth:`reserve`), for the ghosts and
        the arrivals the first build brings: no copy of every field then."""
        n = len(ids)
        p = cls(_grown(n), extra_fields)
        p.n_local = n
        p.id[:n] = ids
        p.type[:n] = types
        p.x[:n] = x
        p.v[:n] = v
        p.mass[:n] = mass
        for name, values in extra.items():
            getattr(p, name)[:n] = values
        return p

    @property
    def n_total(self):
        return self.n_local + self.n_ghost

    @property
    def capacity(self):
        """Rows the arrays hold; it changes exactly when :meth:`reserve` makes new ones."""
        return self._cap

    def reserve(self, n):
        """Make room for ``n`` rows, keeping the content; grows by 1.25x at least (and
        hands the old rows' memory back to the system: :mod:`dd_sph.heap`)."""
        if n <= self._cap:
            return
        cap = max(n, _grown(self._cap))
        for name, (dtype, shape) in self.fields.items():
            old = getattr(self, name)
            new = np.zeros((cap,) + shape, dtype=dtype)
            new[: self.n_total] = old[: self.n_total]
            setattr(self, name, new)
            del old
        self._cap = cap
        release_freed()

    def drop_ghosts(self):
        self.n_ghost = 0

    def permute_locals(self, order):
        """Reorder the locals so that new row ``k`` is old row ``order[k]`` (ghosts dropped)."""
        self.drop_ghosts()
        self._gather_locals(order)

    def row_type(self, names):
        """The structured dtype of a row of the fields ``names``: the rows of a message
        that carries them all (made once per set of names)."""
        kind = self._row_types.get(names)
        if kind is None:
            kind = self._row_types[names] = np.dtype(
                [(name, *self.fields[name]) for name in names], align=True)
        return kind

    def pack(self, rows, names=None):
        """The fields ``names`` (all of them by default) at the rows ``rows``, packed into
        one structured array (:meth:`row_type`): one message carries them."""
        names = tuple(self.fields) if names is None else names
        out = np.empty(len(rows), dtype=self.row_type(names))
        if len(rows):
            for name in names:
                out[name] = np.take(getattr(self, name), rows, axis=0)
        return out

    def put_rows(self, start, packed):
        """Write the packed rows ``packed`` (:meth:`pack`) from row ``start`` on, field by
        field of its names (the capacity must hold them: :meth:`reserve`)."""
        if len(packed):
            for name in packed.dtype.names:
                getattr(self, name)[start:start + len(packed)] = packed[name]

    def remove_locals(self, rows):
        """Drop the locals ``rows`` (increasing, distinct), each place below the new count
        filled with one of the last locals that stays (ghosts dropped): every field moves
        ``len(rows)`` rows at most, not all of them (LAMMPS' ``AtomVec::copy`` of the last
        atom into a leaver's place in ``Comm::exchange``). The order of the locals is not
        kept: the migration's caller sorts them next (``NeighborList.order_locals``), by
        keys of their own (cell and id) that no order before changes."""
        self.drop_ghosts()
        n, m = self.n_local, len(rows)
        if not m:
            return
        left = n - m
        holes = rows[rows < left]
        stays = np.ones(m, dtype=bool)
        stays[rows[rows >= left] - left] = False
        movers = left + np.flatnonzero(stays)
        for name in self.fields:
            a = getattr(self, name)
            a[holes] = a[movers]
        self.n_local = left

    def _gather_locals(self, rows):
        """Every field's new row ``k`` is its local row ``rows[k]``. A field of a small
        system is gathered whole (one call a field); a field of more than
        ``WHOLE_FIELD_BYTES`` a column at a time, with a scratch of one column."""
        n, m = self.n_local, len(rows)
        for name in self.fields:
            a = getattr(self, name)
            if a[:n].nbytes <= WHOLE_FIELD_BYTES:
                a[:m] = np.take(a, rows, axis=0)
                continue
            cols = a[:n].reshape(n, math.prod(a.shape[1:])).T if a.ndim > 1 else (a[:n],)
            for col in cols:  # (indexing: np.take would copy a strided column first)
                col[:m] = col[rows]

    def append_locals(self, packed):
        """Append particles given as packed rows of every field (:meth:`pack`; ghosts
        dropped)."""
        self.drop_ghosts()
        self.reserve(self.n_local + len(packed))
        self.put_rows(self.n_local, packed)
        self.n_local += len(packed)


def _grown(rows):
    """The capacity one growth gives ``rows``: 1.25 times, and 16 rows more."""
    return int(1.25 * rows) + 16
