"""Domain decomposition: which rank owns which region of the box, and the geometry that
the halo, the migration, the cell lists, the balancing and the checkpoint take from it.

A decomposition is a grid of ``grid = (Px, Py, Pz)`` regions, one per rank, with

    owner(x)             the rank owning each position (wrapped into the box)
    coords(ranks)        the ranks' grid coordinates
    bounds(rank)         ``(lo, hi)``: the rank's region ``[lo, hi)`` as 3-vectors
    neighbours(rank, d)  the ``(lower, upper)`` ranks along dimension d (-1 at a wall)
    swaps(rank)          the halo's exchanges, dimension by dimension (:class:`Swap`)
    check_width(w)       every region at least the ghost width; else the largest rank count
    balancer(...)        what moves the bounds with the work
    state() / restore()  the bounds a checkpoint stores

The halo swaps dimension by dimension, x, then y including the x ghosts, then z
including both (LAMMPS' ``Comm::borders``), so ghosts at edges and corners arrive
without diagonal messages; along a dimension of one region a swap is the periodic
image of the rank's own rows (or none at a wall).

``Slabs`` is the grid ``(P, 1, 1)``: every rank's x bounds in one array, so that
rebalancing has one place to move them. ``Balancer`` moves the bounds so that the slabs
follow the work (LAMMPS ``fix balance ... shift x``).

At a neighbour-list rebuild, before migration, the work of every slab under the
current bounds is estimated from the particles' x: each particle carries the weight
``w_r`` of the rank holding it, 1 (``balance.mode = "count"``) or that rank's force
time since the last rebuild over its particle count (``"time"``, LAMMPS' ``weight
time``). The imbalance is the largest slab's work over the mean,

    I = max_k W_k / (W / P),   W_k = sum_r w_r #{x in [b_k, b_k+1)}.

When ``I`` exceeds ``balance.threshold`` (or at every ``balance.every``-th rebuild),
the P - 1 inner bounds move to the cuts of the cumulative work,
``W(< b_k) = k W / P``: all cuts are bisected together, one SUM reduction of P - 1
numbers per halving, then each cut is put in the middle of the gap between the
particles on either side of it, so that none sits on a bound. Finally every slab is
widened to at least the ghost width (one halo swap per face needs it); the outer
bounds stay at the box faces. The particles that changed owner migrate in the
rebuild's exchange.
"""
from dataclasses import dataclass

import numpy as np

from .errors import UserError


@dataclass(frozen=True)
class Swap:
    """One exchange of the halo along dimension ``dim``: the rows within the ghost width
    of the region's lower (``side`` 0) or upper (1) face go to ``dest``, their positions
    shifted by ``shift`` (a periodic image across the box), while rows from ``source``
    arrive (-1: none goes or comes)."""

    dim: int
    side: int
    dest: int
    source: int
    shift: np.ndarray


class Decomposition:
    """The interface; a subclass gives ``grid``, :meth:`owner`, :meth:`coords`,
    :meth:`bounds`, :meth:`check_width`, :meth:`balancer`, :meth:`state` and
    :meth:`restore`. ``region`` names a rank's region in messages."""

    region = "region"

    def __init__(self, box, nranks):
        self.box = box
        self.nranks = nranks

    def neighbours(self, rank, d):
        """``(lower, upper)`` ranks along dimension ``d``; -1 where a non-periodic face
        closes the grid (along a dimension of one region: the rank itself, or -1)."""
        c = self.coords(np.array([rank]))[0]
        n = self.grid[d]
        out = []
        for step in (-1, 1):
            k = c[d] + step
            if not 0 <= k < n:
                if not self.box.periodic[d]:
                    out.append(-1)
                    continue
                k %= n
            nc = c.copy()
            nc[d] = k
            out.append(self.rank_at(nc))
        return tuple(out)

    def swaps(self, rank):
        """The halo's exchanges in order: along x, y, z, each to the lower, then to the
        upper neighbour. Rows that cross the box's periodic seam are shifted by its edge."""
        c = self.coords(np.array([rank]))[0]
        out = []
        for d in range(3):
            lower, upper = self.neighbours(rank, d)
            for side, dest, source, first in ((0, lower, upper, c[d] == 0),
                                              (1, upper, lower, c[d] == self.grid[d] - 1)):
                if dest < 0 and source < 0:  # (a wall on both sides: no swap at all)
                    continue
                shift = np.zeros(3)
                if first:
                    shift[d] = self.box.edges[d] if side == 0 else -self.box.edges[d]
                out.append(Swap(d, side, dest, source, shift))
        return out

    @property
    def split(self):
        """The dimensions it cuts (migration hops and the jump check go along these)."""
        return tuple(d for d in range(3) if self.grid[d] > 1)

    @property
    def max_hops(self):
        """Hops that bring any particle to its owner after the bounds moved."""
        return max(self.grid) - 1


class Slabs(Decomposition):
    """Slabs along x, ``[cuts[r], cuts[r + 1])`` of rank r: the grid (P, 1, 1)."""

    region = "slab"
    split = (0,)  # (one slab too: the same code path on one rank)

    def __init__(self, box, nranks):
        super().__init__(box, nranks)
        self.grid = (nranks, 1, 1)
        self.cuts = np.linspace(box.lo[0], box.hi[0], nranks + 1)

    def coords(self, ranks):
        ranks = np.asarray(ranks)
        return np.stack([ranks, np.zeros_like(ranks), np.zeros_like(ranks)], axis=-1)

    def rank_at(self, c):
        return int(c[0])

    def bounds(self, rank):
        lo, hi = self.box.lo.copy(), self.box.hi.copy()
        lo[0], hi[0] = self.cuts[rank], self.cuts[rank + 1]
        return lo, hi

    def owner(self, x):
        """Rank owning each position (already wrapped into the box)."""
        r = np.searchsorted(self.cuts, x[:, 0], side="right")
        r -= 1
        return np.clip(r, 0, self.nranks - 1, out=r)

    def narrowest(self, d):
        """The narrowest region along the split dimension ``d``."""
        return float(np.min(np.diff(self.cuts)))

    def check_width(self, width):
        """Every slab must be at least the ghost width wide (one swap per face).

        One rank with a wall in x has no x swap, so any width does. Round-off of the
        bounds (1e-9 relative) is forgiven: it eats into the skin, never into the cutoff.
        """
        if self.nranks == 1 and not self.box.periodic[0]:
            return
        need = width * (1.0 - 1e-9)
        if _narrowest(self.box, self.nranks) < need:
            most = next((n for n in range(self.nranks - 1, 0, -1)
                         if _narrowest(self.box, n) >= need), 1)
            raise UserError(
                f"slabs of {_narrowest(self.box, self.nranks):g} along x are narrower than the "
                f"ghost width {width:g} (cutoff + skin) on {self.nranks} ranks: this box allows "
                f"at most {most} rank{'s' if most > 1 else ''}")

    def balancer(self, cfg, comm, min_width, restored):
        return Balancer(cfg, comm, self, min_width, restored)

    def state(self):
        """What a checkpoint stores: the cuts."""
        return self.cuts

    def restore(self, cuts, min_width):
        """Take a checkpoint's cuts when they are of as many ranks (widened: this job's
        ghost width may exceed the one they were cut for); returns whether it did."""
        if cuts is None or len(cuts) != self.nranks + 1:
            return False
        self.cuts = widened(np.array(cuts, dtype=np.float64), min_width)
        return True


def _narrowest(box, n):
    return float(np.min(np.diff(np.linspace(box.lo[0], box.hi[0], n + 1))))


BISECTIONS = 60  # halvings of the box edge: below the spacing of float64 numbers


class Balancer:
    """Moves ``slabs.cuts`` (shared with the halo and the migration) when due; its
    reductions go through ``comm`` (a :class:`dd_sph.comm.Comm`)."""

    def __init__(self, cfg, comm, slabs, min_width, restored=False):
        self.mode, self.threshold, self.every = cfg.mode, cfg.threshold, cfg.every
        self.comm, self.slabs, self.min_width = comm, slabs, min_width
        self.restored = restored  # the bounds came from a checkpoint, no rebuild since
        self.count = 0  # rebalances done
        self.imbalance = 1.0  # of the last rebuild, before any rebalance there

    def rebalance(self, x, force_time, build):
        """Move the cuts if due at rebuild number ``build``; ``x`` are this rank's wrapped
        positions, ``force_time`` its force computation since the last rebuild. Each
        particle weighs 1, or with ``time`` its rank's force time over its count; while
        no rank has timed a force computation (set-up) counts stand in, except at a
        restart's replayed build, which keeps the time-balanced bounds of its checkpoint.
        Collective; returns whether the bounds moved."""
        restored, self.restored = self.restored, False
        w = 1.0
        if self.mode == "time":
            if self.comm.sum(force_time) > 0.0:
                w = force_time / max(len(x), 1)
            elif restored:
                return False
        xs = np.sort(x[:, 0])
        bounds = self.slabs.cuts
        total = self.comm.sum(w * len(xs))
        below = self.comm.sum_array(w * _counts_below(xs, bounds[1:-1]))
        work = np.diff(np.concatenate([[0.0], below, [total]]))
        self.imbalance = float(work.max() * len(work) / total) if total > 0 else 1.0
        due = self.imbalance > self.threshold or (self.every and build % self.every == 0)
        if not due or total <= 0:
            return False
        self.slabs.cuts = balanced_bounds(self.comm, xs, w, total, bounds[0], bounds[-1],
                                          self.min_width)
        self.count += 1
        return True


def _counts_below(xs, cuts):
    """``#{x < c}`` for each cut, of the sorted ``xs``."""
    return np.searchsorted(xs, cuts, side="left").astype(np.float64)


def balanced_bounds(comm, xs, w, total, lo, hi, min_width):
    """Bounds ``lo = b_0 < ... < b_P = hi`` (P = ``comm.size``) cutting the work
    ``total`` into equal shares, each slab at least ``min_width`` wide. ``xs``: this
    rank's sorted x, each of weight ``w``. Collective."""
    nranks = comm.size
    target = total * np.arange(1, nranks) / nranks
    a = np.full(nranks - 1, float(lo))  # invariant: W(< a) < target <= W(< b)
    b = np.full(nranks - 1, float(hi))
    for _ in range(BISECTIONS):
        m = 0.5 * (a + b)
        low = comm.sum_array(w * _counts_below(xs, m)) < target
        a = np.where(low, m, a)
        b = np.where(low, b, m)
    # the gap around each cut, between the last particle before b and the first from b
    # on (the box faces where a rank has none there: they lose every max and min)
    padded = np.concatenate([[lo], xs, [hi]])
    k = np.searchsorted(xs, b, side="left")
    gap = comm.max_array(np.concatenate([padded[k], -padded[k + 1]]))
    cuts = 0.5 * (gap[:nranks - 1] - gap[nranks - 1:])
    return widened(np.concatenate([[lo], cuts, [hi]]), min_width)


def widened(bounds, min_width):
    """The bounds with every slab at least ``min_width`` wide, moving inner bounds as
    little as it takes (left to right, then right to left); the ends stay."""
    b = np.array(bounds, dtype=np.float64)
    n = len(b) - 1
    for k in range(1, n):
        b[k] = max(b[k], b[k - 1] + min_width)
    for k in range(n - 1, 0, -1):
        b[k] = min(b[k], b[k + 1] - min_width)
    return b
