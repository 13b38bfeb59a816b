"""The faults a step can meet, found where they happen and reported on every rank.

Every step scans the locals in the integrator's pass that moves them (the ``initial``
half, :func:`dd_sph.integrate.verlet_first_half`) and makes one MAX reduction of four
numbers: the largest displacement since the list build (for
the rebuild decision), the id of a particle with a non-finite force (from the last force
computation), the id of one with a non-finite position, and whether a particle escaped
(left the box, crossed a wall, entered an obstacle, as the model says). A fault raises a
:class:`UserError` naming the particle and the step on every rank at once, so the run
ends in order instead of one rank hanging.

A particle that escapes moves at least as far as it was from the interior's faces at
the last list build: until the displacement shows a local that far
(``Model.escape_margin``, the nearest one's distance), the model is not asked. A model
with escapes of its own (SPH's obstacles) is asked at every step.
"""
import numpy as np

from .errors import UserError
from .kernels.verlet import first_nonfinite

BLEW_UP = "(the run blew up: reduce integrator.dt or check for overlapping particles)"


def nonfinite_force(p):
    """The id of this rank's first local with a non-finite force, as a float (-1: none)."""
    k = first_nonfinite(p.f, p.n_local)
    return float(p.id[k]) if k >= 0 else -1.0


def raise_nonfinite(bad_f, force_step, bad_x, step):
    if bad_f >= 0:
        raise UserError(f"non-finite force on particle {int(bad_f)} at step {force_step} {BLEW_UP}")
    if bad_x >= 0:
        raise UserError(f"non-finite position of particle {int(bad_x)} at step {step} {BLEW_UP}")


def check_escape(sim, local=None):
    """Collective: stop every rank with the smallest id that escaped anywhere (``local``:
    this rank's record, when already found)."""
    if local is None:
        local = sim.model.escaped(sim.p, sim.p.n_local, sim.interior)
    bad = sim.comm.first_error(local)
    if bad is not None:
        raise UserError(f"particle {bad[0]} {bad[2]} at step {sim.step} (position {bad[1]})")


def step_reduction(sim, scan, meanwhile=None):
    """The step's one MAX reduction (the module's four numbers; none on one rank) of this
    rank's ``scan`` (the integrator's: the first local with a non-finite force and
    position, -1 for none, the largest squared displacement since the build); raises on a
    fault, else returns the largest squared displacement over ranks. ``meanwhile()`` (the
    halo's forward) is called while the reduction travels."""
    p, n = sim.p, sim.p.n_local
    k_f, k_x, d2 = scan
    escaped = None
    if k_x >= 0:  # (a non-finite position: no displacement or escape to speak of)
        d2 = np.inf
    elif not sim.neighbors.within(d2, sim.escape_margin):
        escaped = sim.model.escaped(p, n, sim.interior)
    bad_f = float(p.id[k_f]) if k_f >= 0 else -1.0
    bad_x = float(p.id[k_x]) if k_x >= 0 else -1.0
    any_escaped = escaped is not None
    if sim.comm.size > 1:
        with sim.timers.section("comm"):
            d2, bad_f, bad_x, any_escaped = sim.comm.max_array_while(
                np.array([d2, bad_f, bad_x, float(any_escaped)]), meanwhile or _nothing)
    elif meanwhile is not None:
        meanwhile()
    raise_nonfinite(bad_f, sim.force_step, bad_x, sim.step)
    if any_escaped:
        check_escape(sim, escaped)
    return d2


def _nothing():
    pass


def raise_stranded(sim, bad):
    """Stop on the record ``(id, x, owner)`` of a particle that a migration could not hand
    on (its owner is not a neighbour), if there is one."""
    if bad is not None:
        raise UserError(f"particle {bad[0]} at {bad[1]} would have to cross more than one "
                        f"{sim.decomposition.region} to reach rank {bad[2]} at step "
                        f"{sim.step}: reduce integrator.dt or use fewer ranks")


def check_jumps(sim, d2=None):
    """A particle that moved farther along a split dimension than the narrowest region
    since the last build could skip a rank: stop with its id instead of losing it.
    Collective. ``d2``: the largest squared displacement since the build over all ranks
    (the step's reduction), where known; when it shows that no particle moved the
    narrowest region of any split dimension, none can have, and the check's reductions
    (one per split dimension) are left out."""
    dec, nl = sim.decomposition, sim.neighbors
    if d2 is not None and all(nl.within(d2, dec.narrowest(d)) for d in dec.split):
        return
    bad = sim.migration.jumped(sim.p, nl.x_built)
    if bad is not None:
        pid, x, d, limit = bad
        raise UserError(f"particle {pid} moved farther than one {sim.decomposition.region} "
                        f"({limit:g}) along {'xyz'[d]} within "
                        f"{sim.step - sim.neighbors.built_step} steps, to {x}, at step "
                        f"{sim.step}: reduce integrator.dt")
