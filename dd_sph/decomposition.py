"""Domain decomposition: which rank owns which region of the box, and the geometry that
the halo, the migration, the cell lists, the balancing and the checkpoint take from it.

The box is cut into a grid of ``grid = (Px, Py, Pz)`` bricks, one per rank, by planes:
``cuts[d]`` holds the ``P_d + 1`` positions along dimension d (box faces at the ends),
and brick ``(i, j, k)`` is ``[cuts[0][i], cuts[0][i+1]) x [cuts[1][j], ...) x ...``.
Ranks are laid out in C order, rank = ``(i Py + j) Pz + k``, as ``MPI_Cart_create``
numbers them (comm.py takes the neighbours from a Cartesian communicator). Slabs are
the grid ``(P, 1, 1)``. A decomposition gives

    owner(x)             the rank owning each position (wrapped into the box)
    coords(ranks)        the ranks' grid coordinates, rank_at(c) back
    bounds(rank)         ``(lo, hi)``: the rank's brick ``[lo, hi)`` as 3-vectors
    neighbours(rank, d)  the ``(lower, upper)`` ranks along dimension d (-1 at a wall)
    swaps(rank)          the halo's exchanges, dimension by dimension (:class:`Swap`)
    check_width(w)       every brick at least the ghost width; else the grids that fit
    balancer(...)        what moves the cuts with the work
    state() / restore()  the grid and the cuts a checkpoint stores

The halo swaps dimension by dimension, x, then y including the x ghosts, then z
including both (LAMMPS' ``Comm::borders``), so ghosts at edges and corners arrive
without diagonal messages; along a dimension of one brick a swap is the periodic
image of the rank's own rows (or none at a wall).

``grid = "auto"`` (:func:`choose_grid`) takes, among the factorisations
``Px Py Pz = P`` whose bricks are all at least the ghost width w wide, the one of least
ghost volume per brick on a uniform density (LAMMPS' ``procs2box`` minimises the
surface, ``MPI_Dims_create`` the spread of the factors),

    V_g = prod_d (a_d + e_d) - prod_d a_d,   a_d = L_d / P_d,
    e_d = 2 w along a periodic d,   2 w (P_d - 1) / P_d along a walled one,

ties going to the grid cut most along x, then y (a cube on two ranks: ``(2, 1, 1)``).

The cuts move with the work in ``balance.py`` (``Balancer``).
"""
import math
from dataclasses import dataclass

import numpy as np

from .balance import Balancer, widened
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
    :meth:`rank_at`, :meth:`bounds`, :meth:`narrowest`, :meth:`check_width`,
    :meth:`balancer`, :meth:`state` and :meth:`restore`."""

    def __init__(self, box, nranks):
        self.box = box
        self.nranks = nranks

    @property
    def region(self):
        """A rank's region in messages: a slab when only x is cut, else a brick."""
        return "slab" if self.grid[1] == self.grid[2] == 1 else "brick"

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

    def swaps(self, rank, neighbours=None):
        """The halo's exchanges in order: along x, y, z, each to the lower, then to the
        upper neighbour. Rows that cross the box's periodic seam are shifted by its edge.
        ``neighbours(d)``: this rank's ``(lower, upper)`` along d as the communicator
        knows them (default: :meth:`neighbours`)."""
        c = self.coords(np.array([rank]))[0]
        out = []
        for d in range(3):
            lower, upper = neighbours(d) if neighbours else self.neighbours(rank, d)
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
        """The dimensions it cuts, which migration hops and the jump check go along
        (x on one rank too: one rank runs the same code path)."""
        return tuple(d for d in range(3) if self.grid[d] > 1) or (0,)

    @property
    def max_hops(self):
        """Hops that bring any particle to its owner after the cuts moved."""
        return max(self.grid) - 1


class Bricks(Decomposition):
    """The grid ``(Px, Py, Pz)`` of bricks between the planes ``cuts[d]``."""

    def __init__(self, box, grid):
        grid = tuple(int(g) for g in grid)
        super().__init__(box, math.prod(grid))
        self.grid = grid
        self.cuts = [np.linspace(box.lo[d], box.hi[d], grid[d] + 1) for d in range(3)]

    def coords(self, ranks):
        """Grid coordinates ``(n, 3)`` of the ranks, in C order (MPI_Cart_create's)."""
        return np.stack(np.unravel_index(np.asarray(ranks), self.grid), axis=-1)

    def rank_at(self, c):
        return int(np.ravel_multi_index(tuple(int(k) for k in c), self.grid))

    def bounds(self, rank):
        c = self.coords(np.array([rank]))[0]
        lo = np.array([self.cuts[d][c[d]] for d in range(3)])
        hi = np.array([self.cuts[d][c[d] + 1] for d in range(3)])
        return lo, hi

    def owner(self, x):
        """Rank owning each position (already wrapped into the box; a wall particle
        beyond a face belongs to the brick at that face): the grid coordinates in C order,
        looked up along the cut dimensions only (0.3 of the time of all three for slabs)."""
        owner = np.zeros(len(x), dtype=np.int64)
        for d in range(3):
            owner *= self.grid[d]
            if self.grid[d] > 1:
                k = np.searchsorted(self.cuts[d], x[:, d], side="right")
                k -= 1
                owner += np.clip(k, 0, self.grid[d] - 1, out=k)
        return owner

    def owner_from(self, x, rank):
        """:meth:`owner` of positions that are mostly ``rank``'s own (its locals at a
        rebuild): ``rank`` where a position lies inside its brick along every cut
        dimension, looked up for the others alone (the balancer asks for every local at
        each rebuild: 20 against 150 us for the dam break's 15 000 locals)."""
        lo, hi = self.bounds(rank)
        outside = np.zeros(len(x), dtype=bool)
        for d in range(3):
            if self.grid[d] > 1:
                outside |= (x[:, d] < lo[d]) | (x[:, d] >= hi[d])
        owner = np.full(len(x), rank, dtype=np.int64)
        away = np.flatnonzero(outside)
        if len(away):
            owner[away] = self.owner(x[away])
        return owner

    def narrowest(self, d):
        """The narrowest brick along the dimension ``d``."""
        return float(np.min(np.diff(self.cuts[d])))

    def check_width(self, width):
        """Every brick must be at least the ghost width wide along every dimension it
        swaps along (one swap per face); a dimension of one brick with walls has no swap.
        Round-off of the cuts (1e-9 relative) is forgiven: it eats into the skin, never
        into the cutoff. The message names the grids of this rank count that fit."""
        d = _too_narrow(self.box, self.grid, width)
        if d is None:
            return
        edge = self.box.edges[d] / self.grid[d]
        what = (f"slabs of {edge:g} along x" if self.region == "slab" else
                f"bricks of {edge:g} along {'xyz'[d]} (the grid {list(self.grid)})")
        raise UserError(f"{what} are narrower than the ghost width {width:g} (cutoff + skin) "
                        f"on {self.nranks} ranks: {_what_fits(self.box, self.nranks, width)}")

    def balancer(self, cfg, comm, min_width, restored):
        return Balancer(cfg, comm, self, min_width, restored)

    def state(self):
        """What a checkpoint stores: the grid and the cuts."""
        return {"grid": self.grid, "cuts": self.cuts}

    def restore(self, state, min_width):
        """Take a checkpoint's cuts when they are of the same grid (widened: this job's
        ghost width may exceed the one they were cut for); returns whether it did."""
        if state is None or tuple(state["grid"]) != self.grid:
            return False
        self.cuts = [widened(np.array(c, dtype=np.float64), min_width) for c in state["cuts"]]
        return True


class Slabs(Bricks):
    """Slabs along x, ``[cuts[0][r], cuts[0][r + 1])`` of rank r: the grid (P, 1, 1)."""

    def __init__(self, box, nranks):
        super().__init__(box, (nranks, 1, 1))


# ---------------------------------------------------------------------------- grids
def factorisations(n):
    """Every ``(Px, Py, Pz)`` with ``Px Py Pz = n``, x-major descending."""
    out = []
    for px in range(n, 0, -1):
        if n % px:
            continue
        for py in range(n // px, 0, -1):
            if (n // px) % py == 0:
                out.append((px, py, n // px // py))
    return out


def _too_narrow(box, grid, width):
    """The first dimension along which the grid's uniform bricks are narrower than
    ``width`` (and which has swaps), or None."""
    need = width * (1.0 - 1e-9)
    for d in range(3):
        if grid[d] == 1 and not box.periodic[d]:
            continue
        if box.edges[d] / grid[d] < need:
            return d
    return None


def fitting_grids(box, nranks, width):
    """The grids of ``nranks`` bricks at least ``width`` wide, best (least ghost volume)
    first."""
    grids = [g for g in factorisations(nranks) if _too_narrow(box, g, width) is None]
    return sorted(grids, key=lambda g: (round(ghost_volume(box, g, width), 9), [-k for k in g]))


def ghost_volume(box, grid, width):
    """``V_g`` of the module docstring relative to the brick's volume: the ghost layer of
    one brick on average, on a uniform density."""
    a = box.edges / np.asarray(grid)
    e = np.array([2.0 * width if box.periodic[d] else 2.0 * width * (grid[d] - 1) / grid[d]
                  for d in range(3)])
    return float(np.prod(a + e) / np.prod(a) - 1.0)


def most_ranks(box, width, slabs=False):
    """The largest rank count whose bricks (or slabs along x) can all be ``width`` wide."""
    counts = [max(int(box.edges[d] / (width * (1.0 - 1e-9))), 1) for d in range(3)]
    return counts[0] if slabs else math.prod(counts)


def _what_fits(box, nranks, width):
    """Which grids of ``nranks`` fit the box, or which rank counts do."""
    slabs = most_ranks(box, width, slabs=True)
    grids = fitting_grids(box, nranks, width)
    if grids:
        return ("grids of this rank count that fit the box: "
                + ", ".join(str(list(g)) for g in grids[:6])
                + f" (or decomposition.grid = \"auto\"); slabs allow at most {slabs} ranks")
    most = most_ranks(box, width)
    if nranks > most:
        return f"this box allows at most {most} ranks (slabs along x: at most {slabs})"
    fewer = next((n for n in range(min(nranks - 1, most), 0, -1)
                  if fitting_grids(box, n, width)), 1)
    more = next((n for n in range(nranks + 1, min(most, 2 * nranks) + 1)
                 if fitting_grids(box, n, width)), None)
    return (f"no grid of {nranks} ranks fits this box; {fewer}" + (f" or {more}" if more else "")
            + f" ranks do, at most {most} (slabs along x: at most {slabs})")


def _matches(pattern, grid):
    """Whether ``grid`` has the counts of ``pattern`` (``"*"``: any)."""
    return all(c in ("*", k) for c, k in zip(pattern, grid))


def _toml_grid(grid):
    """A grid as the job file writes it: ``["*", 1, 1]``."""
    return "[" + ", ".join(f'"{c}"' if isinstance(c, str) else str(c) for c in grid) + "]"


def choose_grid(box, nranks, width, grid="auto"):
    """The decomposition of a job: ``grid`` as given (checked), or with ``"auto"`` the
    fitting grid of least ghost volume, or of a grid with counts ``"*"`` the fitting grid
    of least ghost volume with its other counts (LAMMPS' ``processors * 1 1``). Raises
    :class:`UserError` naming the grids that would fit."""
    if grid == "auto" or "*" in grid:
        pattern = ("*", "*", "*") if grid == "auto" else grid
        grids = [g for g in fitting_grids(box, nranks, width) if _matches(pattern, g)]
        if not grids:
            wide = f"at least the ghost width {width:g} (cutoff + skin) wide"
            ranks = f"{nranks} rank{'s' if nranks > 1 else ''}"
            if grid == "auto":
                what = f"bricks must be {wide}"
            elif any(_matches(pattern, g) for g in factorisations(nranks)):
                what = (f"decomposition.grid = {_toml_grid(grid)}: no grid of {ranks} with these "
                        f"counts has bricks {wide}")
            else:
                what = f"decomposition.grid = {_toml_grid(grid)}: no grid of {ranks} has these counts"
            raise UserError(f"{what}: {_what_fits(box, nranks, width)}")
        return Bricks(box, grids[0])
    if math.prod(grid) != nranks:
        raise UserError(f"decomposition.grid = {list(grid)} makes {math.prod(grid)} bricks, but "
                        f"the job runs on {nranks} rank{'s' if nranks > 1 else ''}: "
                        f"{_what_fits(box, nranks, width)}")
    bricks = Bricks(box, grid)
    bricks.check_width(width)
    return bricks
