"""``NeighborList``: the half Verlet list of a rank and the state of its builds.

At a build the locals are put in (cell, id) order, the halo is planned, and the list
of every pair within ``r_list = r_c + skin`` is made from a cell list of locals and
ghosts over the rank's region widened by ``r_list`` (kernels/cells.py,
kernels/verlet.py). Between builds the list stays valid while no particle has moved
``skin / 2`` (Verlet 1967); the positions at the build are kept to tell, as LAMMPS'
``neigh_modify every N check yes/no`` does.
"""
import math

import numpy as np

from .errors import UserError
from .kernels.cells import (CELL_INT, cell_id_order, cell_index, grid_shape, linked_cells,
                             sorted_cells)
from .kernels.verlet import MAX_PAIRS, single_precision_slack, verlet_list

CELL_REACH = 2  # cells of half the list range: 1.7 times fewer candidate pairs than 27 full cells
CELLS_PER_PARTICLE = 8  # at most this many cells per local particle (a sparse box: coarser)


class NeighborList:
    """The list (``nbr``, ``first``: the neighbours of local ``i`` are
    ``nbr[first[i]:first[i + 1]]``) and its build state; ``settings`` is the job's
    ``[neighbor]`` table, ``newton`` the model's (each local-ghost pair once over all
    ranks)."""

    def __init__(self, comm, settings, rlist, skin, box, newton):
        self.comm = comm
        self.settings = settings
        self.rlist = rlist
        self.skin = skin
        self.newton = newton
        self.nbr = None  # the flat half list, reused across builds
        self.first = None
        self.x_built = None  # positions at the last build, in single precision
        self.built_step = 0
        self.builds = 0  # builds since the last reset (one run)
        self.dangerous = 0  # builds that came after a particle had moved skin/2
        self._moved_before = False
        self._maxn = 64  # width of the build scratch (grows)
        self.most_locals = 0  # the most locals on a rank at the last build
        # the single-precision positions' rounding comes off the skin (one figure on every
        # rank: they lie in the box)
        self._slack = single_precision_slack(np.abs(np.concatenate([box.lo, box.hi])).max())

    # ---------------------------------------------------------------- build
    def grid(self, lo, hi, n_local):
        """Cells over the region ``lo``..``hi`` (a rank's part of the box widened by the
        list range): their number per axis and widths."""
        return grid_shape(lo, hi, self.rlist, CELL_REACH,
                          max_cells=CELLS_PER_PARTICLE * max(n_local, 512))

    def release(self):
        """Drop the last list's offsets and build positions before a build: peak memory
        is then the build's alone."""
        self.first = self.x_built = None

    def order_locals(self, p, lo, width, nc):
        """Locals in (cell, id) order (``neighbor.sort``), else in id order: a function of
        positions and ids alone, so a restart rebuilds exactly the lists an uninterrupted
        run has after the same rebuild. The order is one compiled counting sort by cell with
        each cell's few locals put in id order (``kernels.cells.cell_id_order``): the
        locals come in the order of the last build but for the few that crossed a cell or
        arrived."""
        n, ncells = p.n_local, int(np.prod(nc))
        if not _indexable(n, ncells):  # (the build that follows stops every rank)
            return
        if not self.settings.sort:
            p.permute_locals(np.argsort(p.id[:n], kind="stable"))
            return
        cell = np.empty(n, dtype=CELL_INT)
        cell_index(p.x, n, lo, width, nc, cell)
        start = np.empty(ncells + 1, dtype=CELL_INT)
        order = np.empty(n, dtype=CELL_INT)
        cell_id_order(cell, p.id, n, ncells, start, order)
        del cell, start  # (freed before the fields are gathered)
        p.permute_locals(order)

    def build(self, p, lo, width, nc, step, hidden=None):
        """Cell list of locals and ghosts, then the half Verlet list from it (the cell
        arrays are dropped at the end: between builds only the list is kept). ``hidden``:
        the ghost rows a ``newton`` list leaves out of the cell list (``HaloPlan.mirrored``:
        their pairs are found from their mirror images). Collective: one MAX reduction
        after it stops every rank where any rank's rows or cells pass the cell list's
        32-bit indices (checked before
        its kernels, which are then skipped, as :meth:`order_locals` skips its sort) or
        its pairs the list's offsets, and gives :attr:`most_locals`."""
        n, nt, ncells = p.n_local, p.n_total, int(np.prod(nc))
        indexable = _indexable(nt, ncells + 1)  # (a cell more: the hidden ghosts')
        if indexable:
            self._build_list(p, lo, width, nc, hidden)
        # one MAX reduction stops every rank alike and tells the most locals on a rank
        worst = self.comm.max_array(np.array(
            [not indexable, indexable and self.nbr is None, n, nt, ncells], dtype=np.int64))
        bad_index, bad_pairs, self.most_locals, rows, cells = (int(k) for k in worst)
        if bad_index:
            raise UserError(f"a rank holds more than {np.iinfo(CELL_INT).max} particles or cells "
                            f"(the most: {rows} rows, {cells} cells): more than the cell "
                            "list's 32-bit indices hold; use more ranks")
        if bad_pairs:
            raise UserError(f"more than {MAX_PAIRS} neighbour pairs on a rank: more than the "
                            "list's 32-bit offsets hold; use more ranks")
        self.x_built = p.x[:n].astype(np.float32)
        self.built_step = step
        self.dangerous += self._moved_before
        self._moved_before = False
        self.builds += 1

    def _build_list(self, p, lo, width, nc, hidden):
        """The cell list and the Verlet list from it (:meth:`build`). The ``hidden`` ghosts
        go to a cell of their own past the grid's, which no stencil reaches."""
        n, nt, ncells = p.n_local, p.n_total, int(np.prod(nc))
        cell = np.empty(nt, dtype=CELL_INT)
        cell_index(p.x, nt, lo, width, nc, cell)
        cells = ncells  # (the ghosts' cells)
        if hidden is not None and len(hidden):
            cell[hidden] = ncells
            cells = ncells + 1
        linked = self.settings.cell_list == "linked"
        empty = np.empty(1, dtype=CELL_INT)  # the other layout's arrays are not needed
        head = np.empty(cells, dtype=CELL_INT) if linked else empty
        nxt = np.empty(nt, dtype=CELL_INT) if linked else empty
        start, gstart = ((empty, empty) if linked else
                         (np.empty(ncells + 1, dtype=CELL_INT),
                          np.empty(cells + 1, dtype=CELL_INT)))
        order, gorder = ((empty, empty) if linked else
                         (np.empty(n, dtype=CELL_INT), np.empty(nt - n, dtype=CELL_INT)))
        if linked:
            linked_cells(cell, nt, cells, head, nxt)
        else:  # the locals' list and the ghosts' (the locals' is in index order: sorted)
            sorted_cells(cell, 0, n, ncells, start, order)
            sorted_cells(cell, n, nt, cells, gstart, gorder)
        self.nbr, self.first, self._maxn = verlet_list(
            p.x, n, cell, nc, CELL_REACH, linked, head, nxt, start, order, gstart, gorder,
            self.rlist ** 2, self._maxn, self.nbr)

    # ---------------------------------------------------------------- between builds
    def moved(self, d2):
        """Whether the largest squared displacement over ranks ``d2`` reaches skin/2."""
        return math.sqrt(d2) > 0.5 * self.skin - self._slack

    def within(self, d2, distance):
        """Whether the largest squared displacement ``d2`` shows that no local has moved
        ``distance`` since the build (the rounding of the float32 build positions taken
        off, twice over)."""
        return math.sqrt(d2) + 2.0 * self._slack < distance

    def limits(self, distance):
        """:meth:`moved` and :meth:`within` ``distance`` as a compiled loop tests them:
        ``(skin/2 less the slack, twice the slack, distance)``; sqrt(d2) beyond the first,
        or sqrt(d2) + the second not below the third, leaves the step to the engine."""
        return 0.5 * self.skin - self._slack, 2.0 * self._slack, distance

    def certain(self, step):
        """Whether ``step`` rebuilds whatever the particles did (``neighbor.check = false``,
        ``neighbor.every`` steps since the build)."""
        return not self.settings.check and step - self.built_step >= self.settings.every

    def due(self, moved, step):
        """Rebuild at ``step`` (LAMMPS' neigh_modify every N check yes/no)? A step that
        keeps a list after a particle ``moved`` skin/2 makes the next build dangerous
        (pairs may have been missed), which is counted."""
        nb = self.settings
        if step - self.built_step >= nb.every and (moved or not nb.check):
            return True
        self._moved_before = self._moved_before or moved
        return False

    def reset_counts(self):
        self.builds = self.dangerous = 0


def _indexable(rows, ncells):
    """Whether ``rows`` particles in ``ncells`` cells fit the cell list's 32-bit indices."""
    return max(rows, ncells + 1) <= np.iinfo(CELL_INT).max
