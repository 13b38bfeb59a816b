"""Force laws: one file per family, each a parameter set, its cutoff and its kernels.

A law class has ``cutoff``, ``default_skin``, ``integrator`` (``verlet`` or
``euler``), ``default_dt``, ``extra_fields`` (per-particle arrays it needs), ``forward_fields``
(what the halo refreshes every step), ``velocity_dependent`` (the step then
predicts the velocities ``vt`` the forces see) and ``compute(p, nbr, first, ghosts, t, dt, energy)``
(the half list in CSR: the neighbours of local ``i`` are ``nbr[first[i]:first[i + 1]]``;
``ghosts.forward(fields)`` refreshes the ghosts' fields, ``ghosts.reverse(arrays)`` adds
the ghost rows of per-row sums to their owners).
A law may also have ``rebuilt(p, nbr, first, ghosts)``, called after every list build with
the new list (SPH sums the pairs of two fixed particles there, once per build), and
``newton = True``: its list then holds each local-ghost pair once over all ranks (in the
row of the smaller id, as LAMMPS' ``newton_pair on``) and the law adds what it scattered
to ghost rows back with ``ghosts.reverse``.
Adding a law is its own file and one line here.
"""
from .granular import Granular
from .lj import LJ
from .sph import SPH

REGISTRY = {"lj": LJ, "sph": SPH, "granular": Granular}


def make_law(cfg):
    return REGISTRY[cfg.law](cfg)
