"""SPH particles read from files: ``[fluid] read`` and ``[walls] read``, any geometry.

Both files are read with :func:`dd_sph.io.readers.read` (a LAMMPS data file, an
extended or plain XYZ file, a frame of a dd_sph H5MD trajectory or a checkpoint; see
that module for the formats and their references). The job still gives the tank
(``box.edges``, ``box.origin``, ``box.periodic``: its inside, whatever box the file
states) and ``fluid.dx``, from which the mass, h and the wall layers follow as for
blocks; the file's masses are not used.

``fluid.read``
    The particles of species 0 (or named ``fluid``) are fluid, with the file's velocities
    where it has them (else at rest); those of species 1 (or named ``wall``) are fixed
    wall particles, as dd_sph's own SPH trajectories write them. A file without species
    is all fluid. Fluid particles lie inside the tank, ``[box.origin, box.origin +
    box.edges)``, and outside every obstacle.
``walls.read``
    Every particle of the file is a fixed wall particle (an obstacle or a container of
    any shape).

Wall particles from a file lie inside the tank and its wall layers (with ``walls.layers
= 0``, none: the tank is the whole box). Along a periodic axis positions are first
wrapped into the tank. Ids: the fluid in the file's order, then the walls: the layers,
the obstacles, the fluid file's wall particles, the walls file's, so they depend on the
files only, not on the rank count. Two particles closer than dx/2 (a fluid and a wall
particle, two of one file, or one of a file and a generated one) overlap and are refused
(periodic images are not compared).
"""
import numpy as np

from ..errors import UserError
from ..io import readers

FLUID, WALL = 0, 1
NAMES = {"fluid": FLUID, "wall": WALL}


def snapshot(table, cfg_table):
    """The :class:`dd_sph.io.readers.Snapshot` of ``[table] read`` (read once: the readers
    keep the last files)."""
    t = cfg_table
    return readers.read(t.read, t.format, t.frame, key=table, box=False)


def fluid_species(snap):
    """0 (fluid) or 1 (wall) per particle of the fluid file, from its species."""
    if snap.names is not None:
        unknown = [k for k, name in enumerate(snap.names) if name.lower() not in NAMES]
        if unknown:
            row = int(np.argmax(snap.types == unknown[0]))
            raise UserError(f"{snap.where(row)}: species {snap.names[unknown[0]]!r}: a "
                            "fluid.read file's species are fluid (or 0) and wall (or 1)")
        return np.array([NAMES[n.lower()] for n in snap.names], dtype=np.int32)[snap.types]
    bad = np.flatnonzero(snap.types > WALL)
    if len(bad):
        raise UserError(f"{snap.where(bad[0])}: species {int(snap.types[bad[0]])}: a fluid.read "
                        "file's species are 0 (fluid) and 1 (wall)")
    return snap.types


def counts(cfg):
    """``(fluid, wall)`` particles the job's files hold."""
    fluid = walls = 0
    if cfg.fluid.read:
        kind = fluid_species(snapshot("fluid", cfg.fluid))
        fluid, walls = int((kind == FLUID).sum()), int((kind == WALL).sum())
    if cfg.walls.read:
        walls += len(snapshot("walls", cfg.walls).x)
    return fluid, walls


class Part:
    """Particles of one origin: positions ``x``, and how to name particle ``k`` of them."""

    def __init__(self, x, what, snap=None, rows=None):
        self.x, self.what, self.snap, self.rows = x, what, snap, rows

    def name(self, k):
        """The ``what`` particle ``k`` at its position, where it comes from."""
        at = f"the {self.what} particle at {self.x[k].tolist()}"
        if self.snap is not None:
            return f"{at} ({self.snap.where(int(self.rows[k]))})"
        return at


def _placed(table, snap, rows, kind, box, where_to, hint):
    """The positions of ``rows`` of ``snap``, wrapped along the periodic axes of ``box``;
    one outside it is refused naming its line."""
    x, _, out = snap.wrapped(box, rows)
    if len(out):
        k = out[0]
        raise UserError(f"{snap.where(int(rows[k]))}: the {kind} particle at "
                        f"{snap.x[rows[k]].tolist()} is outside {where_to} [{box.lo.tolist()}, "
                        f"{box.hi.tolist()}) ({hint}{len(out)} {kind} particles of {table}.read "
                        "outside in all)")
    return x


def fluid_file(cfg, tank, outer):
    """``(fluid Part, its velocities or None, the file's wall Part or None)`` of
    ``fluid.read``, placed in the tank (the walls in ``outer``, the tank and its layers)."""
    snap = snapshot("fluid", cfg.fluid)
    kind = fluid_species(snap)
    rows = np.flatnonzero(kind == FLUID)
    x = _placed("fluid", snap, rows, "fluid", tank, "the tank", TANK)
    for k, b in enumerate(cfg.walls.obstacles):
        inside = np.flatnonzero(np.all((x > np.array(b.lo)) & (x < np.array(b.hi)), axis=1))
        if len(inside):
            i = inside[0]
            raise UserError(f"{snap.where(int(rows[i]))}: the fluid particle at {x[i].tolist()} "
                            f"lies inside obstacle {k} {list(b.lo)}..{list(b.hi)}")
    fluid = Part(x, "fluid", snap, rows)
    v = None if snap.v is None else snap.v[rows].copy()
    rows = np.flatnonzero(kind == WALL)
    walls = None
    if len(rows):
        walls = Part(_placed("fluid", snap, rows, "wall", outer, *_outer_name(cfg)), "wall",
                     snap, rows)
    return fluid, v, walls


def walls_file(cfg, outer):
    """The wall :class:`Part` of ``walls.read``, placed in ``outer``."""
    snap = snapshot("walls", cfg.walls)
    rows = np.arange(len(snap.x))
    return Part(_placed("walls", snap, rows, "wall", outer, *_outer_name(cfg)), "wall", snap, rows)


TANK = "box.origin to box.origin + box.edges; "


def _outer_name(cfg):
    """Where a file's wall particles may be, and the keys that say so."""
    if cfg.walls.layers:
        return "the tank and its wall layers", f"walls.layers = {cfg.walls.layers}; "
    return "the tank", TANK + "walls.layers = 0; "


def check_overlaps(parts, dx):
    """Refuse two particles of ``parts`` (a list of :class:`Part`) closer than dx/2."""
    x = np.vstack([p.x for p in parts])
    pair = close_pair(x, 0.5 * dx)
    if pair is None:
        return
    starts = np.cumsum([0] + [len(p.x) for p in parts])

    def name(i):
        k = int(np.searchsorted(starts, i, side="right")) - 1
        return parts[k].name(i - starts[k])

    i, j = pair
    d = float(np.linalg.norm(x[i] - x[j]))
    raise UserError(f"{name(i)} is {d / dx:.3g} dx from {name(j)}: particles closer than dx/2 "
                    f"overlap (fluid.dx = {dx:g})")


def close_pair(x, r):
    """A pair ``(i, j)``, i < j, of the points ``x`` closer than ``r`` (the one of the
    smallest i found first), or None: cells of edge r, each point against its own cell
    and the 13 neighbouring cells after it."""
    if len(x) < 2:
        return None
    c = np.floor((x - x.min(axis=0)) / r).astype(np.int64) + 1
    dims = c.max(axis=0) + 2
    key = (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
    order = np.argsort(key, kind="stable")
    held = key[order]
    for ox in (-1, 0, 1):
        for oy in (-1, 0, 1):
            for oz in (-1, 0, 1):
                off = (ox * dims[1] + oy) * dims[2] + oz
                if off < 0:
                    continue
                start = np.searchsorted(held, key + off, "left")
                count = np.searchsorted(held, key + off, "right") - start
                for m in range(int(count.max())):
                    i = np.flatnonzero(count > m)
                    j = order[start[i] + m]
                    keep = (j > i) if off == 0 else (j != i)
                    i, j = i[keep], j[keep]
                    close = np.flatnonzero(((x[i] - x[j]) ** 2).sum(axis=1) < r * r)
                    if len(close):
                        a, b = int(i[close[0]]), int(j[close[0]])
                        return (a, b) if a < b else (b, a)
    return None


def hydrostatic_pressure(x, gravity, rho0, dx):
    """rho0 |g| d, d the depth of each fluid particle below the highest one plus dx/2 (a
    block's top, for a block)."""
    g = float(np.linalg.norm(gravity))
    if g == 0.0 or not len(x):
        return np.zeros(len(x))
    up = -np.asarray(gravity) / g
    height = x @ up
    return rho0 * g * (height.max() + 0.5 * dx - height)

