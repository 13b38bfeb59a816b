"""The interface between the engine and a model: a force law with the particles it acts on.

The engine (``simulation.py``), the halo, the writers and the checkpoint ask the model
for everything that depends on the physics, and never branch on its name. A model
class states

    name          the job table that selects it (``[lj]``, ``[sph]``, ``[granular]``)
    fields        per-particle arrays beyond the base ones (id, type, x, v, f, mass):
                  dtype, trailing shape, H5MD element name and unit (None: not written),
                  whether checkpoints hold it
    forward       the fields the halo refreshes at every step between list builds
                  (at a build every field is copied to the ghosts)
    newton        the list holds a pair of a local and a periodic image of the rank's
                  own particle once, from the row of the particle whose image's shift
                  points up (LAMMPS' ``newton_pair on``; HaloPlan.mirrored), a pair with
                  another rank's particle on both ranks; the model adds what it scattered
                  to ghost rows back to their particles with ``ghosts.reverse``
    by_owner      the model reads its pairs' fields other than x at ``ghosts.owner[j]``
                  and adds its sums there (HaloPlan.owner): a periodic image of the
                  rank's own particle is a position only, the halo's forwards copy the
                  images' x alone and nothing is reversed
    image_fields  with ``by_owner``, the fields a list build copies to such an image
                  (None: every field a ghost carries): those read at the image's own
                  row, x and the id that names it among them
    si            SI units (written into the H5MD file) or reduced units (none written)
    columns       the thermo row as printed and in thermo.csv: key, header, format
    observables   the H5MD observables: name, key of the row, unit

and an instance, made from the validated configuration, has ``cutoff`` (the interaction
range), ``default_skin``, ``default_dt`` and implements the methods below. The thermo
row's values come from :meth:`Model.observe`; the engine adds ``step``, ``time``,
``natoms`` and ``imbalance``.
"""
from dataclasses import dataclass, field

import numpy as np

from ..kernels.verlet import first_outside, nearest_face

ALL = np.ones(0, dtype=np.bool_)  # the mobile mask of a model whose particles all move
# units of the base elements in an SI model (a model in reduced units writes none)
SI_BASE_UNITS = {"position": "m", "velocity": "m s-1", "mass": "kg", "time": "s", "edges": "m",
                 "offset": "m"}


@dataclass(frozen=True)
class Field:
    """A per-particle array: dtype and trailing shape; ``h5md`` names its trajectory
    element (None: kept in checkpoints only), ``unit`` its SI unit. A field that is not
    ``saved`` is left out of checkpoints: the model sets it again at every start."""

    dtype: type
    shape: tuple = ()
    h5md: str | None = None
    unit: str | None = None
    saved: bool = True


@dataclass(frozen=True)
class Column:
    """A thermo column: the row's ``key``, its printed ``header`` and format."""

    key: str
    header: str
    fmt: str


@dataclass(frozen=True)
class Observable:
    """An H5MD observable: its element ``name``, the row's ``key`` and the SI ``unit``."""

    name: str
    key: str
    unit: str | None = None


@dataclass
class ForceResult:
    """What one force computation found on this rank: ``sums`` (energies, virial, contact
    counts: summed over ranks where a row wants them), ``maxima`` (largest overlap,
    acceleration, speed: the maximum over ranks). ``energy`` is False when the sums were
    skipped (the forces are the same either way): a row then has them computed."""

    sums: dict = field(default_factory=dict)
    maxima: dict = field(default_factory=dict)
    energy: bool = True


@dataclass
class Initial:
    """A model's particles before they are distributed: ``box`` is the simulation box
    (SPH: the tank with its walls), ``interior`` the region mobile particles stay in;
    ``step`` and ``time`` those the particles are at (a frame read from a trajectory)."""

    box: object
    interior: object
    x: np.ndarray
    v: np.ndarray
    mass: np.ndarray
    types: np.ndarray
    extra: dict
    step: int = 0
    time: float = 0.0


STEP_COLUMNS = (Column("step", "Step", "d"), Column("time", "Time", ".6g"))
TAIL_COLUMNS = (Column("natoms", "Atoms", "d"), Column("imbalance", "Imbal", ".4f"))


class Model:
    """Base class of the models; the defaults are those of a model without walls,
    fixed particles, ghost sums or per-build work."""

    name = ""
    fields = {}
    forward = ("x",)
    newton = False
    by_owner = False
    image_fields = None
    si = True
    columns = ()
    observables = ()
    # how `dd-sph plot` draws its trajectories: the title, the species drawn as walls
    # (None: none), whether the box's non-periodic faces are walls
    title = ""
    wall_species = None
    face_walls = False
    # the job file (config.py reads and checks it through these)
    tables = {}  # the model's job tables, name -> dataclass with validate(); its own first
    implied_by = ()  # tables that select the model in a job that gives no model table
    needs = {}  # table -> the message when the job leaves it out (the others take defaults)
    job = ""  # what its jobs are called in messages ("MD", "SPH", "granular")
    box_need = None  # the message when box.edges is left out (None: it may be)
    thermostat = False  # whether its jobs may use [thermostat]
    owned_keys = {}  # keys of the engine's tables only its jobs use -> whose and what for
    # the memory a job needs (sizes.py): bytes per particle at set-up (every rank makes the
    # whole system) and while running, and bytes per pair of the half list
    setup_bytes_per_particle = 300
    run_bytes_per_particle = 360
    bytes_per_pair = 5

    # ---------------------------------------------------------------- the job file
    @classmethod
    def validate(cls, cfg):
        """Checks across the job's tables (each table has checked its own keys)."""

    @classmethod
    def idle(cls, cfg, add):
        """``add(table, keys, reason)`` for the keys of its tables that have no effect on
        the job ``cfg`` (config.idle_keys)."""

    @classmethod
    def foreign(cls, table, owner):
        """The message for the table ``table`` of the model class ``owner`` in a job of
        this model."""
        return f"[{table}] belongs to {owner.job} jobs; this job has no [{owner.name}] section"

    @classmethod
    def parts(cls, cfg):
        """The particles the job makes by origin: ``(what, keys that set it, count)``."""
        raise NotImplementedError

    @classmethod
    def packing_density(cls, cfg):
        """Particles per unit volume where they are packed (None: the box's mean)."""
        return None

    @classmethod
    def setup_bytes(cls, cfg, n):
        return cls.setup_bytes_per_particle * n

    # ---------------------------------------------------------------- declared data
    @classmethod
    def extra_fields(cls):
        """``{name: (dtype, trailing shape)}`` of the model's per-particle arrays."""
        return {k: (f.dtype, f.shape) for k, f in cls.fields.items()}

    @classmethod
    def saved_fields(cls):
        """``{name: (dtype, trailing shape)}`` of the model's fields that checkpoints hold."""
        return {k: (f.dtype, f.shape) for k, f in cls.fields.items() if f.saved}

    @classmethod
    def elements(cls):
        """``{field: H5MD element name}`` of the model's written fields."""
        return {k: f.h5md for k, f in cls.fields.items() if f.h5md}

    @classmethod
    def units(cls):
        """``{H5MD element or observable name: unit}`` (empty in reduced units)."""
        if not cls.si:
            return {}
        return {**SI_BASE_UNITS, **{f.h5md: f.unit for f in cls.fields.values() if f.unit},
                **{o.name: o.unit for o in cls.observables if o.unit}}

    @classmethod
    def all_columns(cls):
        return STEP_COLUMNS + cls.columns + TAIL_COLUMNS

    # ---------------------------------------------------------------- set-up
    def initial(self, cfg):
        """The particles the job describes, as an :class:`Initial`."""
        raise NotImplementedError

    def check_restart(self, arrays, path):
        """Refuse a checkpoint's particle ``arrays`` that this job cannot continue."""

    def integrator(self, cfg, comm):
        """The time integrator (``dd_sph.integrators``) of this model's jobs."""
        raise NotImplementedError

    def start(self, sim, restarted):
        """After the particles are distributed, before the first list build (collective):
        constants of the run, generated velocities."""

    # ---------------------------------------------------------------- every step
    def rebuilt(self, p, nbr, first, ghosts):
        """After every list build, with the new half list (in CSR: the neighbours of
        local ``i`` are ``nbr[first[i]:first[i + 1]]``)."""

    def pair_counts(self, n, first):
        """The pairs in each of the ``n`` locals' rows of the lists the force computation
        walks, from the last build (``balance.mode = "cost"``): the half list's rows
        (``first``, its CSR offsets)."""
        return np.diff(first[:n + 1]).astype(np.float64)

    def compute(self, p, nbr, first, ghosts, t, dt, energy=True):
        """Forces ``p.f`` on the locals at time ``t``; returns a :class:`ForceResult`.
        ``ghosts.forward(fields)`` refreshes the ghosts' fields, ``ghosts.reverse(arrays)``
        adds the ghost rows of per-row sums that image this rank's own particles to them
        (a ``newton`` list holds a pair with another rank's particle on both ranks);
        ``ghosts.owner`` is the halo's row owners (``by_owner``), ``ghosts.late`` the first
        ghost row that the halo's last messages write (``HaloPlan.late_rows``)."""
        raise NotImplementedError

    # whether :meth:`fused_steps` runs whole steps in one compiled call
    fuses = False

    def fused_steps(self, p, nbr, first, x0, plan, dt, steps, limits):
        """Optional (``fuses``): up to ``steps`` whole steps of the model's integrator in
        one compiled call on every rank, each the same arithmetic as the engine's step, for
        small systems whose step the Python around its kernels would dominate. ``x0``:
        the build positions; ``plan``: the halo's forward of the forwarded fields
        (``HaloPlan.compiled_plan``, replayed by ``comm.replay``; a call stops on
        every rank at once, ``comm.any_rank``); ``limits``: ``(moved, two_slack,
        margin)``, after whose first half a step is left to the engine (see
        ``granular_steps``). Returns
        ``(steps done, the scan of the step it stopped in after its first half or None,
        the ForceResult of the last force computation or None)``."""
        raise NotImplementedError

    def time_step(self, maxima):
        """The next time step from the maxima over ranks (adaptive integrators only)."""
        raise NotImplementedError

    def observe(self, sim):
        """The values of the model's columns and observables (collective)."""
        raise NotImplementedError

    def end_of_run(self, out, folder, rows):
        """On rank 0 after a run: what the model makes of the whole run, printed to
        ``out`` (or None) and written into ``folder`` (None: no files); ``rows(*keys)``
        gives the thermo rows' columns of the whole job, restarts included."""

    # ---------------------------------------------------------------- escapes
    def walled(self, interior):
        """The faces (``"x-"`` ...) of the interior that are walls."""
        return ()

    def mobile(self, p, n):
        """Mask of the locals that move (None: all of them)."""
        return None

    def escape_margin(self, p, n, interior):
        """How far every local can move from where it is without escaping: after a list
        build the step asks :meth:`escaped` only once a local has moved that far. Here the
        distance of the nearest mobile local to a non-periodic face of the interior, and 0
        (asked every step) for a model with an :meth:`escaped` of its own."""
        if type(self).escaped is not Model.escaped:
            return 0.0
        mobile = self.mobile(p, n)
        return nearest_face(p.x, n, interior.lo, interior.hi, interior.periodic,
                            ALL if mobile is None else mobile, mobile is not None)

    def escaped(self, p, n, interior):
        """This rank's first mobile particle outside the interior as (id, position, what),
        or None. Local: no communication."""
        mobile = self.mobile(p, n)
        k = first_outside(p.x, n, interior.lo, interior.hi, interior.periodic,
                          ALL if mobile is None else mobile, mobile is not None)
        if k < 0:
            return None
        face = face_crossed(interior, p.x[k])
        if face in self.walled(interior):
            what = f"crossed the wall at {face}"
        else:
            what = f"left the non-periodic box through {face}"
        return (int(p.id[k]), p.x[k].tolist(), what)


def face_crossed(box, x):
    """The first non-periodic face of ``box`` that the point ``x`` is beyond."""
    for d in range(3):
        if not box.periodic[d] and not (box.lo[d] <= x[d] < box.hi[d]):
            return f"{'xyz'[d]}{'-' if x[d] < box.lo[d] else '+'}"
    return "?"


def gravitational_energy(mass, x, gravity, box):
    """-sum_i m_i g . (x_i - lo): the potential energy of the body force relative to
    the lower corner of ``box``, with no height along its periodic axes."""
    g = np.where(box.periodic, 0.0, gravity)
    return -float((mass[:, None] * (x - box.lo) * g).sum())
