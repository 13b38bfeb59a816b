"""Point particles of molecular dynamics, the base of the pair-potential models.

The ``[system]`` table places them (a lattice or given positions, Gaussian velocities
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
        """[system] keys that a lattice or explicit particles leave unused."""
        s = cfg.system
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
        if s.lattice == "none":
            return [("explicit", "system.positions", len(s.positions))]
        return [(f"{s.lattice} lattice", f"system.cells = {list(s.cells)}",
                 len(setups.BASES[s.lattice]) * math.prod(s.cells))]

    @classmethod
    def packing_density(cls, cfg):
        return cfg.system.density if cfg.system.lattice != "none" else None

    # ---------------------------------------------------------------- set-up
    def initial(self, cfg):
        s, b = cfg.system, cfg.box
        if s.lattice == "none":
            if b.edges is None:
                raise UserError("box.edges is missing: with explicit system.positions the box "
                                "must be given as box.edges = [Lx, Ly, Lz]")
            box = Box.from_edges(b.edges, b.origin, b.periodic)
            x = np.array(s.positions, dtype=np.float64).reshape(-1, 3)
            setups.check_inside(x, box.lo, box.hi)
            n = len(x)
            types = np.array(s.types if s.types else [0] * n, dtype=np.int32)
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
            n = len(x)
            types = np.zeros(n, dtype=np.int32)
        if types.max(initial=0) >= self.ntypes:
            raise UserError(f"system.types uses type {types.max()} but {self.types_key} only "
                            f"covers types 0..{self.ntypes - 1}")
        if s.velocities:
            v = np.array(s.velocities, dtype=np.float64).reshape(-1, 3)
        else:
            v = setups.gaussian_velocities(s.seed, np.arange(n), np.full(n, s.mass), s.temperature)
        return Initial(box, box, x, v, np.full(n, s.mass), types, {})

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
        if not restarted and not self.cfg.system.velocities:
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
