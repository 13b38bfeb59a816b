"""Load balancing: cut planes that follow the work (LAMMPS ``fix balance ... shift xyz``).

At a neighbour-list rebuild, before migration, the work of every brick under the current
cuts is counted from the particles' positions: each particle carries a weight, 1
(``balance.mode = "count"``), its rank's work since the last rebuild (the force
computation and the list build, without their communication, as LAMMPS' ``weight time``
takes Pair and Neigh) over the rank's particle count (``"time"``), one plus its pairs in
the last list (``"pairs"``, LAMMPS' ``weight neigh``: ``w_i = 1 + n_i``, a function of the
state alone, so that a run repeats its bits), or the rank's time shared out over its
particles in proportion to those (``"cost"``, ``weight time`` with ``weight neigh``),

    w_i = T_r (1 + n_i) / sum_{k of rank r} (1 + n_k),

so that a wall particle, whose pairs with other walls the SPH passes never visit, weighs
less than a fluid one. Before any work time is measured (the set-up, which builds twice
with ``pairs``, ``time`` and ``cost``), ``time`` and ``cost`` weigh 1 + n_i where there
is a list. The imbalance is the largest brick's work over the mean,

    I = max_b W_b / (W / P),   W_b = sum_{i in brick b} w_i.

When ``I`` exceeds ``balance.threshold`` (or at every ``balance.every``-th rebuild) the
planes move:

* along a grid cut in one dimension (slabs), exactly: the ``P - 1`` planes go to the cuts
  of the cumulative work, ``W(x < c_k) = k W / P``, all searched together (one SUM
  reduction of 255 (P - 1) numbers per round, 8 rounds), each then put in the middle of the gap
  between the particles on either side of it, so that none sits on a plane;
* along a grid cut in two or three, the planes of one dimension shape the bricks of all
  the others, and cuts that share the work out along each dimension alone (LAMMPS'
  ``shift``) leave bricks 10-15 % over the mean where the work is not a product of
  its marginals (a spreading dam break). The work is summed into a histogram over the
  cut dimensions (one SUM reduction of :data:`HISTOGRAM_BINS` numbers) whose prefix sums
  give every brick's work for any planes on its bin edges. From the marginal cuts, the
  planes are placed two at a time, each pair at the positions that minimise the largest
  brick's work (ties: the sum of the squared works) with the others fixed (searched on
  a lattice of strides refined down to one bin), pair after pair until no pair improves.
  For two planes (the grid 2 x 2 x 1) that is the best placement on the bins. Every rank
  computes the same planes from the same sums.

Finally every brick is widened to at least the ghost width (one halo swap per face needs
it); the outer planes stay at the box faces. The particles that changed owner migrate in
the rebuild's exchange.
"""
import itertools

import numpy as np

# the cuts along one dimension are searched together: each round one SUM reduction of the
# work below SEARCH_POINTS points spread evenly inside each cut's bracket, which it so
# narrows SEARCH_POINTS + 1 times; SEARCH_ROUNDS rounds narrow the box edge 2^64 times,
# below the spacing of float64 numbers (60 halvings did it with 60 reductions)
SEARCH_POINTS = 255
SEARCH_ROUNDS = 8
HISTOGRAM_BINS = 1 << 18  # bins of the work histogram over the cut dimensions


class Balancer:
    """Moves ``bricks.cuts`` (shared with the halo and the migration) when due; its
    reductions go through ``comm`` (a :class:`dd_sph.comm.Comm`)."""

    def __init__(self, cfg, comm, bricks, min_width, restored=False):
        self.mode, self.threshold, self.every = cfg.mode, cfg.threshold, cfg.every
        self.comm, self.bricks, self.min_width = comm, bricks, min_width
        self.restored = restored  # the cuts came from a checkpoint, no rebuild since
        self.count = 0  # rebalances done
        self.imbalance = 1.0  # of the last rebuild, before any rebalance there
        # the weights read the last list's pairs (time and cost until a time is measured),
        # so that set-up builds twice
        self.reads_pairs = self.mode in ("pairs", "time", "cost")
        # the weights read the ranks' measured work (Simulation times it)
        self.weighs_time = self.mode in ("time", "cost")

    def rebalance(self, x, work_time, build, pairs=None):
        """Move the cuts if due at rebuild number ``build``; ``x`` are this rank's wrapped
        positions, ``work_time`` its work since the last rebuild (force computation and list
        build: ``Simulation``), ``pairs`` (with ``pairs``, ``time`` and ``cost``) the pairs
        in each one's row of the last list. Each particle weighs 1, or with ``pairs`` 1 +
        its pairs, or with ``time`` its rank's work time over its count, or with ``cost``
        that time shared out by 1 + pairs; while no rank has timed a force computation
        (set-up) 1 + pairs stand in with ``time`` and ``cost`` where there is a list, else
        counts, and without a list ``pairs`` counts, except at a restart's replayed build,
        which keeps the cuts of its checkpoint. Collective; returns whether the cuts moved."""
        restored, self.restored = self.restored, False
        # every rank times the same force computations and builds: whether any work is
        # timed is the same on every rank, so it is read from this rank's own
        timed = self.weighs_time and work_time > 0.0
        w = 1.0
        if self.mode == "pairs":
            if pairs is not None:
                w = 1.0 + pairs
            elif restored:
                return False
        elif self.weighs_time:
            share = 1.0 + pairs if pairs is not None else None
            if timed:
                w = (share * (work_time / share.sum()) if self.mode == "cost" and share is not None
                     else work_time / max(len(x), 1))
            elif share is not None and not restored:
                w = share
            elif restored:
                return False
        bricks = self.bricks
        owners = bricks.owner_from(x, self.comm.rank)
        counts = (np.bincount(owners, weights=w, minlength=bricks.nranks) if np.ndim(w)
                  else w * np.bincount(owners, minlength=bricks.nranks).astype(np.float64))
        # one reduction: the total work, then each brick's under the current cuts
        sums = self.comm.sum_array(np.concatenate(
            [[float(np.sum(w)) if np.ndim(w) else w * len(x)], counts]))
        total, work = float(sums[0]), sums[1:]
        self.imbalance = float(work.max() * len(work) / total) if total > 0 else 1.0
        due = self.imbalance > self.threshold or (self.every and build % self.every == 0)
        if not due or total <= 0:
            return False
        split = [d for d in range(3) if bricks.grid[d] > 1]
        if len(split) == 1:
            d = split[0]
            cuts = bricks.cuts[d]
            if np.ndim(w):  # (one weight each: in the order of the sorted coordinates)
                order = np.argsort(x[:, d], kind="stable")
                xs, ws = x[order, d], w[order]
            else:  # (the sort alone: 0.18 against 0.77 ms for 12 000 nearly sorted x)
                xs, ws = np.sort(x[:, d]), w
            bricks.cuts[d] = balanced_bounds(self.comm, xs, ws, total, cuts[0], cuts[-1],
                                             self.min_width, bricks.grid[d])
        else:
            lo, hi = [c[0] for c in bricks.cuts], [c[-1] for c in bricks.cuts]
            work = self.comm.sum_array(work_histogram(x, lo, hi, bricks.grid, w))
            planes = climbed_planes(work, bricks.grid)
            for d in split:
                edges = lo[d] + (hi[d] - lo[d]) * np.asarray(planes[d]) / work.shape[d]
                edges[0], edges[-1] = lo[d], hi[d]
                bricks.cuts[d] = widened(edges, self.min_width)
        self.count += 1
        return True


def _work_below(xs, w, cuts):
    """The work ``W(x < c)`` for each cut, of the sorted ``xs`` weighing ``w`` each (a
    number, or one weight per x in the same order)."""
    k = np.searchsorted(xs, cuts, side="left")
    if np.ndim(w):
        return np.concatenate([[0.0], np.cumsum(w)])[k]
    return w * k.astype(np.float64)


def balanced_bounds(comm, xs, w, total, lo, hi, min_width, parts):
    """Planes ``lo = b_0 < ... < b_P = hi`` (P = ``parts``) cutting the work ``total``
    into equal shares along one dimension, each layer at least ``min_width`` wide.
    ``xs``: this rank's sorted coordinates along it, of weight ``w`` (a number, or one
    per coordinate). Collective."""
    target = total * np.arange(1, parts) / parts
    a = np.full(parts - 1, float(lo))  # invariant: W(< a) < target <= W(< b)
    b = np.full(parts - 1, float(hi))
    spread = np.arange(1, SEARCH_POINTS + 1) / (SEARCH_POINTS + 1)
    cut = np.arange(parts - 1)
    for _ in range(SEARCH_ROUNDS):
        m = a[:, None] + (b - a)[:, None] * spread  # increasing along each row
        low = comm.sum_array(_work_below(xs, w, m.ravel())).reshape(m.shape) < target[:, None]
        k = np.count_nonzero(low, axis=1)  # (W is monotone: the points below come first)
        a = np.where(k > 0, m[cut, np.maximum(k - 1, 0)], a)
        b = np.where(k < SEARCH_POINTS, m[cut, np.minimum(k, SEARCH_POINTS - 1)], b)
    # the gap around each cut, between the last particle before b and the first from b
    # on (the box faces where a rank has none there: they lose every max and min)
    padded = np.concatenate([[lo], xs, [hi]])
    k = np.searchsorted(xs, b, side="left")
    gap = comm.max_array(np.concatenate([padded[k], -padded[k + 1]]))
    cuts = 0.5 * (gap[:parts - 1] - gap[parts - 1:])
    return widened(np.concatenate([[lo], cuts, [hi]]), min_width)


def work_histogram(x, lo, hi, grid, w=1.0):
    """This rank's work in the bins of the cut dimensions: ``n`` equal bins along each
    (``n^k <= HISTOGRAM_BINS`` for k cut dimensions), one along the others, each particle
    weighing ``w`` (a number or one weight per particle); a particle beyond a face (a
    wall) counts in the bin at that face."""
    split = [d for d in range(3) if grid[d] > 1]
    n = int(round(HISTOGRAM_BINS ** (1.0 / len(split))))
    shape = tuple(n if d in split else 1 for d in range(3))
    index = [np.clip(((x[:, d] - lo[d]) * (shape[d] / (hi[d] - lo[d]))).astype(np.int64), 0,
                     shape[d] - 1) for d in range(3)]
    flat = np.ravel_multi_index(tuple(index), shape)
    size = int(np.prod(shape))
    if np.ndim(w):
        return np.bincount(flat, weights=w, minlength=size).reshape(shape)
    return w * np.bincount(flat, minlength=size).astype(np.float64).reshape(shape)


def climbed_planes(work, grid):
    """Bin-edge planes for ``grid`` over the histogram ``work``: the marginal cuts, then
    the descent of the module docstring. Returns a list of 3 integer arrays."""
    prefix = np.zeros(tuple(s + 1 for s in work.shape))
    prefix[1:, 1:, 1:] = work.cumsum(0).cumsum(1).cumsum(2)
    total = prefix[-1, -1, -1]
    planes = []
    for d in range(3):
        others = tuple(e for e in range(3) if e != d)
        marginal = np.concatenate([[0.0], np.cumsum(work.sum(axis=others))])
        inner = np.searchsorted(marginal, total * np.arange(1, grid[d]) / grid[d])
        planes.append(_increasing(np.concatenate([[0], inner, [work.shape[d]]]), work.shape[d]))
    inner = [(d, k) for d in range(3) for k in range(1, grid[d])]
    top, squares = _scores(prefix, planes, inner[:1], np.array([[planes[inner[0][0]][inner[0][1]]]]))
    best = (top[0], squares[0])
    improved = True
    while improved:
        improved = False
        for pair in itertools.combinations(inner, 2):
            values, score = _pair_search(prefix, planes, pair)
            if score < best:
                best, improved = score, True
                for (d, k), v in zip(pair, values):
                    planes[d][k] = v
    return planes


def _pair_search(prefix, planes, pair):
    """The best positions of two planes ``(d, k)`` with the others fixed: every
    combination on a lattice of about 33 positions each over their range, then again
    around the best with a quarter of the stride, down to single bins. Returns the
    positions and their score."""
    n = [prefix.shape[d] - 1 for d, _ in pair]
    at = np.array([planes[d][k] for d, k in pair])
    stride = np.array([max(1, m // 32) for m in n])
    window = np.array(n)
    while True:
        axes = [np.union1d(np.arange(max(1, c - w), min(m - 1, c + w) + 1, s), [c])
                for c, w, s, m in zip(at, window, stride, n)]
        values = np.array(list(itertools.product(*axes)))
        top, squares = _scores(prefix, planes, pair, values)
        best = np.lexsort((squares, top))[0]
        at = values[best]
        if np.all(stride == 1):
            return at, (top[best], squares[best])
        window, stride = 2 * stride, np.maximum(1, stride // 4)


def _scores(prefix, planes, moved, values):
    """For each row of ``values`` (positions of the planes ``moved``, the others as in
    ``planes``): the largest brick's work and the sum of the squared works (inf where the
    planes would not increase). A brick's work comes from the prefix sums ``prefix[i, j,
    k]`` (work in the bins below ``(i, j, k)``) at its corners."""
    rows = len(values)
    index = []
    for d in range(3):
        a = np.repeat(np.asarray(planes[d])[None, :], rows, axis=0)
        for j, (e, k) in enumerate(moved):
            if e == d:
                a[:, k] = values[:, j]
        index.append(a)
    valid = np.all([np.all(np.diff(a, axis=1) > 0, axis=1) for a in index], axis=0)
    corners = prefix[index[0][:, :, None, None], index[1][:, None, :, None],
                     index[2][:, None, None, :]]
    w = np.diff(np.diff(np.diff(corners, axis=1), axis=2), axis=3).reshape(rows, -1)
    return (np.where(valid, w.max(axis=1), np.inf),
            np.where(valid, (w * w).sum(axis=1), np.inf))


def _increasing(edges, n):
    """Integer edges ``0 = e_0 < e_1 < ... < e_P = n``, moved apart where they coincide."""
    e = np.array(edges, dtype=np.int64)
    for k in range(1, len(e) - 1):
        e[k] = max(e[k], e[k - 1] + 1)
    for k in range(len(e) - 2, 0, -1):
        e[k] = min(e[k], e[k + 1] - 1)
    return e


def widened(bounds, min_width):
    """The planes with every layer at least ``min_width`` wide, moving inner bounds as
    little as it takes (left to right, then right to left); the ends stay."""
    b = np.array(bounds, dtype=np.float64)
    n = len(b) - 1
    for k in range(1, n):
        b[k] = max(b[k], b[k - 1] + min_width)
    for k in range(n - 1, 0, -1):
        b[k] = min(b[k], b[k + 1] - min_width)
    return b
