"""Initial conditions that do not depend on the number of ranks.

Lattices are generated whole (ids in lattice order) and each rank keeps what its
brick owns. Velocities come from a counter-based hash of (seed, particle id), so a
particle starts with the same velocity on any number of ranks.
"""
import math

import numpy as np

from .errors import UserError

BASES = {
    "sc": np.array([[0.0, 0.0, 0.0]]),
    "bcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]]),
    "fcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]]),
}


def lattice_constant(kind, density):
    """Cubic cell edge ``a = (n_basis / rho)^(1/3)`` for a reduced number density."""
    return (len(BASES[kind]) / density) ** (1.0 / 3.0)


def lattice(kind, density, cells, origin=(0.0, 0.0, 0.0)):
    """Positions of a ``cells[0] x cells[1] x cells[2]`` lattice of unit cells, and ``a``.

    Ordered by (ix, iy, iz, basis site), which is also the id order.
    """
    a = lattice_constant(kind, density)
    basis = BASES[kind]
    grid = np.stack(np.meshgrid(*[np.arange(c) for c in cells], indexing="ij"), axis=-1)
    x = (grid.reshape(-1, 1, 3) + basis[None, :, :]).reshape(-1, 3) * a
    return x + np.asarray(origin, dtype=np.float64), a


def check_inside(x, lo, hi):
    """Refuse initial positions outside ``[lo, hi)``, naming the first offender."""
    bad = np.flatnonzero(~np.all((x >= lo) & (x < hi), axis=1))  # NaN is outside too
    if len(bad):
        i = bad[0]
        raise UserError(f"particle {i} at {x[i].tolist()} is outside the box "
                        f"[{lo.tolist()}, {hi.tolist()}) ({len(bad)} particles outside in all)")


def _splitmix64(z):
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def hashed_uniform(seed, ids, stream):
    """Uniform numbers in (0, 1), one per id, from splitmix64 of (seed, id, stream)."""
    key = _splitmix64(np.full(1, seed, dtype=np.uint64))[0]
    z = _splitmix64(key ^ _splitmix64(np.asarray(ids, dtype=np.uint64) * np.uint64(64)
                                      + np.uint64(stream)))
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0 ** -53


def gaussian_velocities(seed, ids, mass, temperature):
    """Maxwell-Boltzmann velocities ``N(0, T/m)`` per component, by Box-Muller of hashed uniforms."""
    v = np.empty((len(ids), 3))
    for d in range(3):
        u1 = hashed_uniform(seed, ids, 2 * d)
        u2 = hashed_uniform(seed, ids, 2 * d + 1)
        v[:, d] = np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
    return v * np.sqrt(temperature / np.asarray(mass, dtype=np.float64))[:, None]


def block_shape(lo, hi, dx):
    """Sites along x, y, z of :func:`cubic_block`: the whole spacings that fit in each edge,
    less a rounding slack of 1e-9 dx. Python ints, so a count of any size is exact; counting
    a job's particles before making them (:mod:`dd_sph.sizes`) uses this too, so the count
    is the length of what the generators make."""
    return tuple(max(math.floor((b - a) / dx + 1e-9), 0) for a, b in zip(lo, hi))


def site(a, i, dx):
    """Coordinate of site ``i`` (an int or an array of them) of a lattice row starting at
    ``a``, the first site dx/2 inside: one formula for the sites made and the sites counted."""
    return a + (i + 0.5) * dx


def cubic_block(lo, hi, dx):
    """Simple-cubic lattice of spacing ``dx`` filling ``[lo, hi)``, first layer dx/2 inside."""
    axes = [site(a, np.arange(n), dx) for a, n in zip(lo, block_shape(lo, hi, dx))]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([c.ravel() for c in g], axis=1)


def _wall_frame(lo, hi, periodic, open_faces, layers, dx):
    """The tank ``[lo, hi)`` and the box of its walls, ``layers * dx`` wider at every closed
    face (neither periodic nor open), as float arrays."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    closed = [[not periodic[d] and f"{'xyz'[d]}{s}" not in open_faces for s in "-+"]
              for d in range(3)]
    outer_lo = lo - np.array([layers * dx if closed[d][0] else 0.0 for d in range(3)])
    outer_hi = hi + np.array([layers * dx if closed[d][1] else 0.0 for d in range(3)])
    return lo, hi, outer_lo, outer_hi


def wall_layers(lo, hi, periodic, open_faces, layers, dx):
    """Fixed particles in ``layers`` lattice layers outside every closed non-periodic face of
    the tank ``[lo, hi)``, on the same lattice as :func:`cubic_block` (so a wall sits dx from
    the first fluid layer), corners and edges filled. Returns positions and the outer box."""
    lo, hi, outer_lo, outer_hi = _wall_frame(lo, hi, periodic, open_faces, layers, dx)
    x = cubic_block(outer_lo, outer_hi, dx)
    inside = np.all((x > lo) & (x < hi), axis=1)
    return x[~inside], outer_lo, outer_hi


def wall_count(lo, hi, periodic, open_faces, layers, dx):
    """``len(wall_layers(...)[0])`` without making them: the sites of the outer box less those
    strictly inside the tank. The outer lattice is a product of rows, so its inside is too;
    along each row the sites inside are found by bisection over :func:`site`, the very
    coordinates :func:`wall_layers` compares, so rounding cannot make the two differ."""
    lo, hi, outer_lo, outer_hi = _wall_frame(lo, hi, periodic, open_faces, layers, dx)
    shape = block_shape(outer_lo, outer_hi, dx)
    inside = 1
    for a, n, low, high in zip(outer_lo, shape, lo, hi):
        first = _first(n, lambda i: site(a, i, dx) > low)
        end = _first(n, lambda i: site(a, i, dx) >= high)
        inside *= max(end - first, 0)
    return math.prod(shape) - inside


def _first(n, reached):
    """The smallest ``i`` in ``0..n`` where ``reached(i)`` (false, then true along ``i``;
    ``n`` when never), by bisection over Python ints: a row of any length."""
    low, high = 0, n
    while low < high:
        mid = (low + high) // 2
        if reached(mid):
            high = mid
        else:
            low = mid + 1
    return low


def wall_lattice_sites(lo, hi, periodic, open_faces, layers, dx):
    """Sites of the lattice :func:`wall_layers` makes whole before it keeps the walls: the
    outer box's, the tank's inside included (what its set-up costs for a moment)."""
    _, _, outer_lo, outer_hi = _wall_frame(lo, hi, periodic, open_faces, layers, dx)
    return math.prod(block_shape(outer_lo, outer_hi, dx))


def check_outside_blocks(x, blocks, what):
    """Refuse particles inside any of ``blocks`` (e.g. fluid placed in an obstacle)."""
    for k, b in enumerate(blocks):
        inside = np.flatnonzero(np.all((x > np.array(b.lo)) & (x < np.array(b.hi)), axis=1))
        if len(inside):
            i = inside[0]
            raise UserError(f"{what} particle {i} at {x[i].tolist()} lies inside obstacle {k} "
                            f"{list(b.lo)}..{list(b.hi)}: move the fluid block or the obstacle")


def grain_blocks(blocks, spacing, jitter, r_min, r_max, seed):
    """Grains on simple-cubic lattices of ``spacing`` filling ``blocks`` (first layer spacing/2
    inside), each site offset by up to ``jitter`` times half the free gap ``spacing - 2 r_max``
    along every axis, radii uniform in [r_min, r_max]: hashed from (seed, id), so no two
    grains overlap and nothing depends on the rank count. Returns positions and radii."""
    x = np.vstack([cubic_block(b.lo, b.hi, spacing) for b in blocks]) if blocks else np.zeros((0, 3))
    ids = np.arange(len(x))
    gap = spacing - 2.0 * r_max
    for d in range(3):
        x[:, d] += (hashed_uniform(seed, ids, 10 + d) - 0.5) * jitter * gap
    radius = r_min + (r_max - r_min) * hashed_uniform(seed, ids, 13)
    return x, radius


def check_grains(x, radius, lo, hi, periodic, first_checked=0):
    """Refuse grains that start overlapping a wall (a non-periodic face) or, for the grains
    from ``first_checked`` on (the explicit ones), any other grain."""
    for d in range(3):
        if periodic[d]:
            continue
        for side, gap in (("-", x[:, d] - lo[d]), ("+", hi[d] - x[:, d])):
            bad = np.flatnonzero(gap < radius)
            if len(bad):
                i = bad[0]
                raise UserError(f"grain {i} at {x[i].tolist()} with radius {radius[i]:g} overlaps "
                                f"the wall at {'xyz'[d]}{side}: move it at least one radius inside")
    edges = np.asarray(hi) - np.asarray(lo)
    for i in range(first_checked, len(x)):
        d = x - x[i]
        for a in range(3):
            if periodic[a]:
                d[:, a] -= np.round(d[:, a] / edges[a]) * edges[a]
        r = np.sqrt((d * d).sum(axis=1))
        r[i] = np.inf
        j = int(np.argmin(r - radius))
        if r[j] < radius[i] + radius[j]:
            raise UserError(f"grain {i} at {x[i].tolist()} overlaps grain {j} at {x[j].tolist()} "
                            f"(distance {r[j]:g} < {radius[i] + radius[j]:g}): grains must start apart")
