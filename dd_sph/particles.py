"""Structure-of-arrays particle store laid out as ``[locals | ghosts]``.

Every per-particle field is one contiguous array with a capacity of at least
``n_local + n_ghost`` rows; capacity grows geometrically so that steady runs
allocate nothing. The base fields below are always there; a model adds its own
(``Model.fields``; SPH: ``rho``, ``p``, ``fixed``, ``L``). Ghosts are always the tail and
are dropped before locals are reordered, migrated or compacted.
"""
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


class Particles:
    """Locals followed by ghosts; ``self.<field>[:n_local]`` are the owned particles."""

    def __init__(self, capacity=0, extra_fields=None):
        self.fields = {**BASE_FIELDS, **(extra_fields or {})}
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
        n = self.n_local
        for name in self.fields:
            for col in self._columns(name, n):
                col[:] = col[order]

    def take_locals(self, rows):
        """Copies of every field at the local ``rows`` (a dict, for packing)."""
        return {name: getattr(self, name)[rows] for name in self.fields}

    def keep_locals(self, mask):
        """Compact the locals to those where ``mask`` is true, keeping their order (ghosts dropped)."""
        self.drop_ghosts()
        if np.count_nonzero(mask) == self.n_local:
            return
        keep = np.flatnonzero(mask)
        for name in self.fields:
            for col in self._columns(name, self.n_local):
                col[: len(keep)] = col[keep]
        self.n_local = len(keep)

    def _columns(self, name, n):
        """The first ``n`` rows of a field as 1-D views, one per component: reordering a
        column at a time needs a scratch of one column, not of the whole field."""
        a = getattr(self, name)[:n]
        return a.reshape(len(a), int(np.prod(a.shape[1:]))).T if a.ndim > 1 else (a,)

    def append_locals(self, fields):
        """Append particles given as a dict of arrays (ghosts dropped)."""
        self.drop_ghosts()
        n = len(fields["id"])
        self.reserve(self.n_local + n)
        for name in self.fields:
            getattr(self, name)[self.n_local:self.n_local + n] = fields[name]
        self.n_local += n


def _grown(rows):
    """The capacity one growth gives ``rows``: 1.25 times, and 16 rows more."""
    return int(1.25 * rows) + 16
