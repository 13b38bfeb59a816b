"""Point particles of molecular dynamics, the base of the pair-potential models.

The ``[system]`` table places them (a lattice, given positions, or a file read by
``io/readers.py``; a mass for all or one per type; unless given, Gaussian velocities
made exactly the temperature, as LAMMPS' ``velocity create``); velocity Verlet with
an optional Bussi thermostat moves them; the thermo row is LAMMPS' (energies per
particle, ``thermo_modify norm yes``). A subclass adds its own table, its pair force
(:meth:`compute` returning the potential energy and virial in ``sums``) and, where
it has them, the long-range corrections (:meth:`tail`).
"""
import math

import numpy as np

from .. import setups
from ..config import SystemConfig
from ..domain import Box
from ..errors import UserError
from ..integrate import BussiThermostat, kinetic_energy, momentum
from ..integrators import VelocityVerlet
from ..io import readers
from .base import Column, Initial, Model, Observable


class PointParticles(Model):
    """MD particles of ``ntypes`` types in reduced units (a subclass sets ``ntypes``)."""

    tables = {"system": SystemConfig}
    job = "MD"
    title = "Lennard-Jones"
    si = False
    thermostat = True
    owned_keys = {f"thermostat.{k}": "MD jobs (the Bussi thermostat)"
                  for k in ("temperature", "tau", "seed")}
    forward = ("x",)  # pair forces read the ghosts' positions only (LAMMPS forward_comm)
    columns = (Column("temp", "Temp", ".8g"), Column("epair", "E_pair", ".8g"),
               Column("ke", "KinEng", ".8g"), Column("etotal", "TotEng", ".8g"),
               Column("press", "Press", ".8g"))
    observables = (Observable("kinetic_energy", "ke"), Observable("potential_energy", "epair"),
                   Observable("total_energy", "etotal"), Observable("temperature", "temp"),
                   Observable("pressure", "press"))
    default_dt = 0.005
    default_skin = 0.3
    setup_bytes_per_particle = 250
    run_bytes_per_particle = 360
    bytes_per_pair = 5

    def __init__(self, cfg):
        self.cfg = cfg

    @property
    def types_key(self):
        """The key whose entries give the particle types (in messages)."""
        return f"{self.name}.pairs"

    # ---------------------------------------------------------------- the job's tables
    @classmethod
    def idle(cls, cfg, add):
        """[system] keys that a lattice, explicit particles or a file leave unused."""
        s = cfg.system
        if s.read:
            add("system", ("lattice", "density", "cells", "positions", "velocities", "types"),
                f"has no effect: system.read = {s.read!r} places the particles; leave it out")
            add("box", ("edges", "origin"),
                f"has no effect: the box comes from system.read = {s.read!r}; leave it out")
            fmt = readers.format_of(s.read, s.format)
            if fmt in readers.MULTI_FRAME:
                add("box", ("periodic",), f"has no effect: a {fmt} file says which axes are "
                    "periodic (extxyz: pbc, H5MD: the box's boundary); leave it out")
            else:
                add("system", ("frame",), "has no effect: a LAMMPS data file holds one "
                    "configuration; leave it out")
            return
        add("system", ("format", "frame"), "has no effect without system.read; leave it out")
        if s.lattice != "none":
            add("system", ("positions", "velocities", "types"),
                f'has no effect: system.lattice = {s.lattice!r} places the particles; set '
                'system.lattice = "none" to give them')
            return
        add("system", ("density", "cells"),
            'has no effect with system.lattice = "none" (the particles are system.positions): '
            "leave it out")
        if s.velocities:
            add("system", ("temperature", "seed"),
                "has no effect: the given system.velocities are used as they are; leave it out")

    @classmethod
    def parts(cls, cfg):
        s = cfg.system
        if s.read:
            return [("read", f"system.read = {s.read!r}", len(_snapshot(s).x))]
        if s.lattice == "none":
            return [("explicit", "system.positions", len(s.positions))]
        return [(f"{s.lattice} lattice", f"system.cells = {list(s.cells)}",
                 len(setups.BASES[s.lattice]) * math.prod(s.cells))]

    @classmethod
    def packing_density(cls, cfg):
        s = cfg.system
        if s.read:
            snap = _snapshot(s)
            return len(snap.x) / float(np.prod(snap.hi - snap.lo))
        return s.density if s.lattice != "none" else None

    # ---------------------------------------------------------------- set-up
    def initial(self, cfg):
        s, b = cfg.system, cfg.box
        v = mass = image = None
        step, time = 0, 0.0
        if s.read:
            box, x, image, v, mass, types, step, time = _from_file(s, b)
            source = f"{s.read}"
        elif s.lattice == "none":
            if b.edges is None:
                raise UserError("box.edges is missing: with explicit system.positions the box "
                                "must be given as box.edges = [Lx, Ly, Lz]")
            box = Box.from_edges(b.edges, b.origin, b.periodic)
            x = np.array(s.positions, dtype=np.float64).reshape(-1, 3)
            setups.check_inside(x, box.lo, box.hi)
            n = len(x)
            types = np.array(s.types if s.types else [0] * n, dtype=np.int32)
            if s.velocities:
                v = np.array(s.velocities, dtype=np.float64).reshape(-1, 3)
            source = "system.types"
        else:
            x, a = setups.lattice(s.lattice, s.density, s.cells, b.origin)
            need = np.array(s.cells) * a
            edges = need if b.edges is None else np.array(b.edges)
            if np.any(need > edges * (1 + 1e-12)):
                raise UserError(
                    f"system.cells = {list(s.cells)} of a {s.lattice} lattice at density "
                    f"{s.density:g} needs a box of {need.round(6).tolist()}, more than fits in "
                    f"box.edges = {list(b.edges)}")
            box = Box.from_edges(edges, b.origin, b.periodic)
            types = np.zeros(len(x), dtype=np.int32)
            source = "the lattice"
        n = len(x)
        if types.max(initial=0) >= self.ntypes:
            raise UserError(f"{source} uses type {types.max()} but {self.types_key} only "
                            f"covers types 0..{self.ntypes - 1}")
        if mass is None:
            mass = type_masses(s, types)
        self.generated_velocities = v is None
        if v is None:
            v = setups.gaussian_velocities(s.seed, np.arange(n), mass, s.temperature)
        return Initial(box, box, x, v, mass, types, {} if image is None else {"image": image},
                       step, time)

    def check_restart(self, arrays, path):
        types = arrays["type"]
        if len(types) and (types.min() < 0 or types.max() >= self.ntypes):
            raise UserError(f"checkpoint {path} holds particle types {int(types.min())}.."
                            f"{int(types.max())} but {self.types_key} only covers types 0.."
                            f"{self.ntypes - 1}: restart with the job that wrote it")

    def integrator(self, cfg, comm):
        t = cfg.thermostat
        bussi = BussiThermostat(t.temperature, t.tau, t.seed) if t.kind == "bussi" else None
        return VelocityVerlet(comm, thermostat=bussi, ndof=self.ndof)

    def start(self, sim, restarted):
        """Particles per type, for the tail corrections (types never change); generated
        velocities made exactly the temperature."""
        p, n = sim.p, sim.p.n_local
        self.natoms = sim.natoms
        self.type_counts = sim.comm.sum_array(
            np.bincount(p.type[:n], minlength=self.ntypes).astype(np.float64))
        if not restarted and self.generated_velocities:
            thermalise(sim.comm, p, self.ndof, self.cfg.system.temperature)

    @property
    def ndof(self):
        """Degrees of freedom, 3N - 3: the total momentum is conserved."""
        return max(3 * self.natoms - 3, 1)

    # ---------------------------------------------------------------- observables
    def tail(self, counts, volume):
        """``(E_tail, W_tail)`` for ``counts[a]`` particles of type ``a`` in ``volume``:
        the pairs beyond the cutoff (none here)."""
        return 0.0, 0.0

    def observe(self, sim):
        """Energies per particle (LAMMPS ``thermo_modify norm yes``), T = 2 K / N_f with
        N_f = 3N - 3 (momentum conserved) and the virial pressure P = (N_f T + W) / (3 V),
        W = sum_pairs r_ij . F_ij, the tail corrections included; the total momentum."""
        p, n, r = sim.p, sim.p.n_local, sim.result
        local = np.concatenate([[kinetic_energy(p.v, p.mass, n), r.sums["epot"], r.sums["virial"]],
                                momentum(p.v, p.mass, n)])
        s = sim.comm.sum_array(local)
        volume = sim.box.volume
        etail, wtail = self.tail(self.type_counts, volume)
        ke, epot, virial = s[0], s[1] + etail, s[2] + wtail
        ndof = self.ndof
        temp = 2.0 * ke / ndof
        natoms = max(self.natoms, 1)
        return {"temp": temp, "epair": epot / natoms, "ke": ke / natoms,
                "etotal": (epot + ke) / natoms, "press": (ndof * temp + virial) / (3.0 * volume),
                "momentum": tuple(s[3:])}


def _snapshot(s):
    """The particles of ``[system] read`` (read once: ``readers.read`` keeps the last)."""
    return readers.read(s.read, s.format, s.frame)


def _from_file(s, b):
    """``(box, x, image, v or None, mass or None, types, step, time)`` of ``[system] read``:
    the positions wrapped into the file's box along its periodic axes (the job's
    ``box.periodic`` where the file does not say), the images crossed added to the file's
    image flags, a particle outside it along another axis refused; the masses the file
    gives, where ``system.mass`` gives none."""
    snap = _snapshot(s)
    box = Box(snap.lo.copy(), snap.hi.copy(),
              tuple(snap.periodic) if snap.periodic is not None else tuple(b.periodic))
    x, image, out = snap.wrapped(box)
    if len(out):
        k = out[0]
        raise UserError(f"{snap.where(k)}: the particle at {snap.x[k].tolist()} is outside the "
                        f"box [{box.lo.tolist()}, {box.hi.tolist()}) along a non-periodic axis "
                        f"(box.periodic = {[bool(p) for p in box.periodic]}; {len(out)} "
                        "particles outside in all)")
    if snap.mass is not None and s.mass is not None:
        raise UserError(f"system.mass is given, but {snap.path} gives the masses too: leave "
                        "system.mass out")
    return box, x, image, snap.v, snap.mass, snap.types, snap.step, snap.time


def type_masses(s, types):
    """The mass of each particle of ``types`` from ``system.mass``: one for all, or one
    per type (default 1)."""
    if not isinstance(s.mass, tuple):
        return np.full(len(types), 1.0 if s.mass is None else s.mass)
    top = int(types.max(initial=0))
    if top >= len(s.mass):
        raise UserError(f"system.mass = {list(s.mass)} gives {len(s.mass)} "
                        f"mass{'es' * (len(s.mass) != 1)} but the particles have types 0..{top}: "
                        "give one per type")
    return np.asarray(s.mass, dtype=np.float64)[types]


def thermalise(comm, p, ndof, temperature):
    """Zero the total momentum, then scale to exactly ``temperature`` (LAMMPS
    ``velocity create``; collective)."""
    n = p.n_local
    mom = comm.sum_array(momentum(p.v, p.mass, n))
    mtot = comm.sum(float(p.mass[:n].sum()))
    p.v[:n] -= mom / mtot
    ke = comm.sum(kinetic_energy(p.v, p.mass, n))
    if not np.isfinite(ke):
        raise UserError(f"system.temperature = {temperature:g} gives velocities whose "
                        "kinetic energy overflows a double: give a physical temperature")
    if ke > 0 and temperature > 0:
        p.v[:n] *= np.sqrt(temperature / (2.0 * ke / ndof))
