"""A model defined outside the package: the screened Coulomb (Yukawa) pair potential of
LAMMPS' ``pair_style yukawa``, over the MD particles of ``[system]``,

    U(r) = A exp(-kappa r) / r - U(r_c),   F(r) = A exp(-kappa r) (1 + kappa r) / r^2,

for r < r_c, one particle type. Importing this module registers it: a job with a
``[yukawa]`` table then runs it, with nothing in dd_sph changed.
"""
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from dd_sph.errors import ConfigError
from dd_sph.models import register
from dd_sph.models.base import ForceResult
from dd_sph.models.md import PointParticles


def _option(default, doc):
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class YukawaConfig:
    """Screened Coulomb pair potential A exp(-kappa r) / r, shifted to zero at the cutoff."""

    A: float = _option(50.0, "prefactor A (energy times length)")
    kappa: float = _option(2.0, "inverse screening length")
    cutoff: float = _option(2.5, "truncation radius r_c")

    def validate(self):
        for key in ("A", "kappa", "cutoff"):
            value = getattr(self, key)
            if not value > 0:
                raise ConfigError(f"yukawa.{key} = {value!r}: must be > 0")


@njit(cache=True)
def yukawa_forces(x, nlocal, nbr, first, A, kappa, rc2, offset, f):
    """Forces on the first ``nlocal`` particles from a half list; (U, W) of this rank's
    share (a local-ghost pair counts half: the ghost's owner holds the other half)."""
    epot = 0.0
    vir = 0.0
    f[:nlocal] = 0.0
    for i in range(nlocal):
        for k in range(first[i], first[i + 1]):
            j = nbr[k]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= rc2:
                continue
            r = math.sqrt(r2)
            screened = A * math.exp(-kappa * r) / r
            fpair = screened * (1.0 + kappa * r) / r2  # F(r) / r
            f[i, 0] += fpair * dx
            f[i, 1] += fpair * dy
            f[i, 2] += fpair * dz
            share = 0.5
            if j < nlocal:
                f[j, 0] -= fpair * dx
                f[j, 1] -= fpair * dy
                f[j, 2] -= fpair * dz
                share = 1.0
            epot += share * (screened - offset)
            vir += share * fpair * r2
    return epot, vir


@register
class Yukawa(PointParticles):
    name = "yukawa"
    tables = {"yukawa": YukawaConfig, **PointParticles.tables}
    types_key = "yukawa"
    ntypes = 1

    def __init__(self, cfg):
        super().__init__(cfg)
        y = cfg.yukawa
        self.A, self.kappa, self.cutoff = y.A, y.kappa, y.cutoff
        self.offset = y.A * math.exp(-y.kappa * y.cutoff) / y.cutoff

    def compute(self, p, nbr, first, ghosts, t, dt, energy=True):
        epot, virial = yukawa_forces(p.x, p.n_local, nbr, first, self.A, self.kappa,
                                     self.cutoff ** 2, self.offset, p.f)
        return ForceResult(sums={"epot": epot, "virial": virial})


def brute_force(x, edges, A, kappa, cutoff):
    """Forces and energy by the minimum-image sum over all pairs (a reference)."""
    d = x[:, None, :] - x[None, :, :]
    d -= np.round(d / edges) * edges
    r = np.sqrt((d ** 2).sum(-1))
    np.fill_diagonal(r, 2.0 * cutoff)  # (no self pair)
    inside = r < cutoff
    u = np.where(inside, A * np.exp(-kappa * r) / r - A * math.exp(-kappa * cutoff) / cutoff, 0.0)
    fr = np.where(inside, A * np.exp(-kappa * r) * (1.0 + kappa * r) / r ** 3, 0.0)
    return (fr[:, :, None] * d).sum(axis=1), 0.5 * u.sum()
