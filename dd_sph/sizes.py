"""How many particles a job makes and whether they fit in memory, known before one is made.

The counts come from the functions the generators use (:func:`setups.block_shape`,
:func:`setups.wall_count`), as Python ints: a job of 1e15 or 1e30 particles is counted
exactly and at once, so that :func:`check_fits` can refuse it before set-up instead of the
set-up dying of a MemoryError, or the node of its out-of-memory killer.

What a rank holds, in bytes a particle (measured on one rank with tracemalloc and the
resident set, then rounded up by about a tenth):

* set-up: every rank makes the WHOLE system (positions, velocities, masses, the model's
  fields, their temporaries) and keeps its share; about 250 (LJ), 370 (SPH), 330 (grains)
  bytes a particle of the whole system. SPH walls are cut from a lattice filling the whole
  outer box, the tank's inside too, which alone costs about 64 bytes a site of it (a few
  fluid particles in a big tank are cheap, their walls' set-up is not).
* run: each rank holds its share, about N / P particles, with the ghosts at its brick's
  faces and the neighbour list: a base (fields, ghosts, cell list) plus bytes per pair of
  the half list, whose length comes from the model's interaction range and the number
  density: LJ 360 + 5 a pair (about 550 at r_c = 2.5, measured 509), SPH 300 + 24 a pair
  (the model keeps three more lists: about 1000 at h = 2 dx, measured 855), grains 280 + 5
  (about 300). Thin bricks (many ranks on a small box) have more ghosts than this counts,
  but then the set-up, which does not shrink with the rank count, is the larger need.

The whole system's arrays are dropped when the simulation's constructor returns, before
the first neighbour list is built: a rank needs the larger of the two, not their sum.
"""
import math
import os
from decimal import Decimal

from . import setups
from .domain import Box
from .errors import UserError

MAX_PARTICLES = 2 ** 62  # ids and counts are 64-bit integers; leave them headroom


def _model(cfg):
    from .models import REGISTRY  # (the models use this module's counters)
    return REGISTRY[cfg.law]


def parts(cfg):
    """The particles of the validated job ``cfg`` by origin: ``(what, keys that set it,
    count)`` in the order the simulation makes them; a count is ``math.inf`` where a float
    cannot even hold the sites along an edge."""
    return _model(cfg).parts(cfg)


def tank(cfg):
    b = cfg.box
    return Box.from_edges(b.edges, b.origin, b.periodic)


def block_count(block, spacing):
    """The lattice sites of spacing ``spacing`` in ``block`` (as setups.cubic_block makes)."""
    return beyond(lambda: math.prod(setups.block_shape(block.lo, block.hi, spacing)))


def beyond(counter, *args):
    """``counter(*args)``, or ``math.inf`` when an edge over its spacing overflows a float."""
    try:
        return counter(*args)
    except OverflowError:
        return math.inf


def count(cfg):
    """The number of particles the validated job ``cfg`` makes: a Python int (or
    ``math.inf``, see :func:`parts`)."""
    return sum(n for _, _, n in parts(cfg))


def bytes_per_rank(cfg, nranks):
    """``(set-up, run)``: the bytes one rank of ``nranks`` needs while the system is set up
    (the whole system, on every rank) and while it runs (its share), for a job of at most
    :data:`MAX_PARTICLES`; see the module's notes for the figures."""
    n, model = count(cfg), _model(cfg)
    setup = model.setup_bytes(cfg, n)
    per_particle = (model.run_bytes_per_particle
                    + math.ceil(model.bytes_per_pair * _pairs(cfg, n)))
    return setup, per_particle * -(-n // nranks)


def _pairs(cfg, n):
    """Pairs a particle has in the half neighbour list: half the particles within the list
    range r_c + skin at the job's number density, at most ``n``."""
    law = _model(cfg)(cfg)
    skin = cfg.neighbor.skin if cfg.neighbor.skin is not None else law.default_skin
    try:
        pairs = 0.5 * 4.0 / 3.0 * math.pi * (law.cutoff + skin) ** 3 * _density(cfg, n)
    except OverflowError:
        return n
    return pairs if pairs <= n else n  # (also when the product overflowed to inf or nan)


def _density(cfg, n):
    """Particles per unit volume where they are packed: the lattice's, else the box's mean."""
    packed = _model(cfg).packing_density(cfg)
    if packed is not None:
        return packed
    edges = cfg.box.edges
    return n / math.prod(edges) if edges is not None else 0.0


def available_memory():
    """Bytes this node can still give without swapping: MemAvailable of /proc/meminfo,
    else the free physical pages (``os.sysconf``); None when neither says."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def check_fits(cfg, nranks, ranks_on_node, available=None):
    """Refuse, before set-up, a job whose particles are more than can be numbered or would
    not fit in this node's memory (``available`` bytes, default :func:`available_memory`,
    shared by its ``ranks_on_node`` ranks): the message gives the count by origin, with
    the keys that set it, and the bytes."""
    n = count(cfg)
    made = f"the job makes {_sci(n, 2)} particles ({_origins(cfg)})"
    if n > MAX_PARTICLES:
        raise UserError(f"{made}, more than the 2^62 ({_sci(MAX_PARTICLES, 2)}) that particle "
                        f"ids hold, and would need at least {_sci(_model(cfg).setup_bytes_per_particle * n)} "
                        "bytes per rank: make fewer particles")
    setup, run = bytes_per_rank(cfg, nranks)
    rank = max(setup, run)
    if available is None:
        available = available_memory()
    if available is None or rank * ranks_on_node <= available:
        return
    if setup >= run:
        why = (f"every rank makes the whole system at set-up, about "
               f"{_sci(setup // max(n, 1))} bytes a particle")
        hint = "more ranks do not help, as each makes the whole system: make fewer particles"
    else:
        share = -(-n // nranks)
        why = f"{_sci(share)} particles a rank at about {_sci(run // share)} bytes each while it runs"
        hint = "use more nodes, fewer ranks a node, or fewer particles"
    raise UserError(f"{made}, which need about {_sci(rank * ranks_on_node)} bytes on this node "
                    f"({_sci(rank)} per rank: {why}); this node has {_sci(available)} bytes "
                    f"available for its {ranks_on_node} rank{'s' * (ranks_on_node != 1)}: {hint}")


def _origins(cfg):
    return ", ".join(f"{what} {_sci(k)} from {keys}" for what, keys, k in parts(cfg) if k)


def _sci(value, digits=1):
    """An int as it is below a million, else in scientific notation (exact for ints beyond
    any float, 1e400 too; ``math.inf`` is beyond 1e308)."""
    if value == math.inf:
        return "more than 1e+308"
    return str(value) if value < 10 ** 6 else format(Decimal(value), f".{digits}e")
