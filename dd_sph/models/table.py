"""Tabulated pair potential, as LAMMPS' ``pair_style table linear|spline N``.

Each type pair reads a section of a table file (``table_file.py``: r_k, E_k, F_k, k = 1..n)
and is truncated at its r_c (default: the section's last r, never beyond it). As in
LAMMPS, the file's points are first splined in r (E with end slopes -F_1, -F_n; F with
``FPRIME`` or, where the file gives none, the slope of the cubic through the four end
points), then sampled at N points evenly spaced in s = r^2,

    s_i = r_1^2 + i D,   D = (r_c^2 - r_1^2) / (N - 1),   i = 0 .. N - 1,

giving E_i = E(r_i) and G_i = F(r_i) / r_i (so that the force on particle i from j is
G (x_i - x_j), no square root per pair). A pair at s looks up t = (s - s_0) / D,
i = floor(t), b = t - i, a = 1 - b, and

    linear:  Y(s) = Y_i + b (Y_{i+1} - Y_i)
    spline:  Y(s) = a Y_i + b Y_{i+1} + [(a^3 - a) Y''_i + (b^3 - b) Y''_{i+1}] D^2 / 6

for Y = E and Y = G, Y'' the clamped spline's second derivatives in s (end slopes
dE/ds = -F / 2r and dG/ds = (F'/r - F/r^2) / 2r from the splines in r). The energy comes
from the energy column and the force from the force column, as in LAMMPS, so the two
need not be consistent; nothing is shifted. Linear interpolation errs by at most
D^2/8 max|Y''(s)|; the spline by O(D^4).

A pair closer than the section's first r gets a NaN force and energy (LAMMPS stops with
"Pair distance < table inner cutoff"): the step's check then stops the run naming the
particle. Unlike pairs are not mixed: every pair of types needs its section.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit, prange

from ..errors import ConfigError
from ..config import TableConfig
from .base import ForceResult
from .pairwise import ThreadedPairs, type_matrix
from .table_file import read_section, spline, splint


@dataclass(frozen=True)
class Lookup:
    """The N-point lookup tables of every type pair, (ntypes, ntypes, N) each, and per pair
    s_0 = r_1^2, 1/D, D^2/6 and r_c^2."""

    e: np.ndarray
    g: np.ndarray
    e2: np.ndarray
    g2: np.ndarray
    s0: np.ndarray
    invdelta: np.ndarray
    deltasq6: np.ndarray
    cutsq: np.ndarray
    cutoff: float  # the largest r_c

    @classmethod
    def from_config(cls, cfg):
        """Read every pair's section and sample it (``cfg`` a validated TableConfig)."""
        nt, n = cfg.ntypes, cfg.n
        sampled = {}
        for k, p in enumerate(cfg.pairs):
            key = f"table.pairs[{k}]"  # (relative paths: from the current directory)
            sampled[p.types] = sample(read_section(Path(p.file), p.keyword, key), p.cutoff, n, key)
        got = {name: type_matrix(cfg.pairs, nt, lambda p, name=name: sampled[p.types][name],
                                 shape=() if name in SCALARS else (n,))
               for name in SAMPLED}
        return cls(**got, cutoff=float(np.sqrt(got["cutsq"].max())))


SAMPLED = ("e", "g", "e2", "g2", "s0", "invdelta", "deltasq6", "cutsq")
SCALARS = ("s0", "invdelta", "deltasq6", "cutsq")


def sample(section, rc, n, key):
    """The lookup table of one section up to ``rc`` (None: its last r); ``key`` names the
    job's entry in messages."""
    r, e, f = section.r, section.e, section.f
    where = f"table file {section.path} section {section.keyword}"
    if rc is None:
        rc = float(r[-1])
    if rc > r[-1] * (1.0 + 1e-12):
        raise ConfigError(f"{key}.cutoff = {rc:g} is beyond the last r = {r[-1]:g} of {where}: "
                          "give a cutoff inside the table")
    if rc <= r[0]:
        raise ConfigError(f"{key}.cutoff = {rc:g} is not beyond the first r = {r[0]:g} of "
                          f"{where}: the table would hold no distance")
    rc = min(rc, float(r[-1]))
    fplo = section.fplo if section.fplo is not None else end_slope(r[:4], f[:4])
    fphi = section.fphi if section.fphi is not None else end_slope(r[-4:][::-1], f[-4:][::-1])
    e_m = spline(r, e, -f[0], -f[-1])
    f_m = spline(r, f, fplo, fphi)
    s = np.linspace(r[0] ** 2, rc * rc, n)
    ri = np.sqrt(s)
    ri[0], ri[-1] = r[0], rc  # (exact ends: the splines stay inside their range)
    ei = splint(r, e, e_m, ri)
    fi = splint(r, f, f_m, ri)
    gi = fi / ri
    ends, fends = ri[[0, -1]], fi[[0, -1]]
    dfends = splint(r, f, f_m, ends, derivative=True)
    de = -fends / (2.0 * ends)  # dE/ds = -F / 2r
    dg = (dfends / ends - fends / ends ** 2) / (2.0 * ends)  # dG/ds = (F'/r - F/r^2) / 2r
    delta = (s[-1] - s[0]) / (n - 1)
    return {"e": ei, "g": gi, "e2": spline(s, ei, de[0], de[1]), "g2": spline(s, gi, dg[0], dg[1]),
            "s0": s[0], "invdelta": 1.0 / delta, "deltasq6": delta * delta / 6.0,
            "cutsq": rc * rc}


def end_slope(x, y):
    """dy/dx at x[0] of the polynomial through the (up to four) points: the slope of a
    table's F at an end the file gives no FPRIME for (LAMMPS takes the secant, whose
    O(h) error the spline carries a few points into the table)."""
    return float(np.polyder(np.polyfit(x - x[0], y, len(x) - 1))[-1])


@njit(cache=True, error_model="numpy")
def interpolate(y, y2, ti, tj, i, b, splined, dsq6):
    """Y(s) between the points i and i + 1 of the pair (ti, tj) at the fraction ``b``."""
    if splined:
        a = 1.0 - b
        return (a * y[ti, tj, i] + b * y[ti, tj, i + 1]
                + ((a * a * a - a) * y2[ti, tj, i] + (b * b * b - b) * y2[ti, tj, i + 1]) * dsq6)
    return y[ti, tj, i] + b * (y[ti, tj, i + 1] - y[ti, tj, i])


@njit(cache=True, error_model="numpy")
def lookup(r2, ti, tj, e, g, e2, g2, s0, invdelta, deltasq6, splined):
    """``(E, G)`` of the pair (ti, tj) at r^2 = ``r2`` (NaN below the table's first r)."""
    t = (r2 - s0[ti, tj]) * invdelta[ti, tj]
    if t < 0.0:
        return np.nan, np.nan
    i = min(int(t), e.shape[2] - 2)
    b = t - i
    dsq6 = deltasq6[ti, tj]
    return (interpolate(e, e2, ti, tj, i, b, splined, dsq6),
            interpolate(g, g2, ti, tj, i, b, splined, dsq6))


@njit(cache=True, error_model="numpy")
def lookup_many(r2, ti, tj, e, g, e2, g2, s0, invdelta, deltasq6, splined):
    """:func:`lookup` at every r^2 of ``r2``: (E, G) arrays (for checks and plots)."""
    eo = np.empty(len(r2))
    go = np.empty(len(r2))
    for k in range(len(r2)):
        eo[k], go[k] = lookup(r2[k], ti, tj, e, g, e2, g2, s0, invdelta, deltasq6, splined)
    return eo, go


@njit(parallel=True, cache=True, error_model="numpy")
def table_forces(x, typ, nlocal, nbr, first, e, g, e2, g2, s0, invdelta, deltasq6, cutsq,
                 splined, energy, bounds, fbuf, f):
    """Forces on the first ``nlocal`` particles from a half Verlet list, as
    ``lj.lj_forces`` (local pairs act on both, a local-ghost pair on the local with half
    its energy and virial; chunks of rows into their own buffers, summed in chunk order);
    returns ``(U, W)`` of this rank's share, zeros unless ``energy``."""
    nchunks = len(bounds) - 1
    eparts = np.zeros(nchunks)
    wparts = np.zeros(nchunks)
    for c in prange(nchunks):
        out = f if nchunks == 1 else fbuf[c]
        out[:nlocal] = 0.0
        epot = 0.0
        vir = 0.0
        last = e.shape[2] - 2
        for i in range(bounds[c], bounds[c + 1]):
            ti = typ[i]
            xi = x[i, 0]
            yi = x[i, 1]
            zi = x[i, 2]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for k in range(first[i], first[i + 1]):
                j = nbr[k]
                dx = xi - x[j, 0]
                dy = yi - x[j, 1]
                dz = zi - x[j, 2]
                r2 = dx * dx + dy * dy + dz * dz
                tj = typ[j]
                if r2 < cutsq[ti, tj]:
                    # lookup() written out, the energy only where a row wants it
                    t = (r2 - s0[ti, tj]) * invdelta[ti, tj]
                    u = fpair = np.nan  # (below the table's first r)
                    if t >= 0.0:
                        m = min(int(t), last)
                        b = t - m
                        fpair = interpolate(g, g2, ti, tj, m, b, splined, deltasq6[ti, tj])
                        if energy:
                            u = interpolate(e, e2, ti, tj, m, b, splined, deltasq6[ti, tj])
                    fx += dx * fpair
                    fy += dy * fpair
                    fz += dz * fpair
                    share = 0.5
                    if j < nlocal:
                        out[j, 0] -= dx * fpair
                        out[j, 1] -= dy * fpair
                        out[j, 2] -= dz * fpair
                        share = 1.0
                    if energy:
                        epot += share * u
                        vir += share * r2 * fpair
            out[i, 0] += fx
            out[i, 1] += fy
            out[i, 2] += fz
        eparts[c] = epot
        wparts[c] = vir
    if nchunks > 1:
        for i in prange(nlocal):
            for d in range(3):
                acc = 0.0
                for c in range(nchunks):
                    acc += fbuf[c, i, d]
                f[i, d] = acc
    return eparts.sum(), wparts.sum()


class Table(ThreadedPairs):
    """Particles of ``[system]`` under the ``[table]`` table's tabulated pair potentials."""

    name = "table"
    tables = {"table": TableConfig, **ThreadedPairs.tables}
    title = "tabulated pair potential"

    @classmethod
    def validate(cls, cfg):
        """Read and sample every table now: a bad file stops the job before set-up."""
        Lookup.from_config(cfg.table)

    def __init__(self, cfg):
        super().__init__(cfg)
        self.lookup = Lookup.from_config(cfg.table)
        self.splined = cfg.table.style == "spline"
        self.cutoff = self.lookup.cutoff
        self.ntypes = cfg.table.ntypes

    def pair(self, r2, ti=0, tj=0):
        """``(E, F/r)`` of the type pair (ti, tj) at the squared distances ``r2``."""
        tb = self.lookup
        return lookup_many(np.ascontiguousarray(r2, dtype=np.float64), ti, tj, tb.e, tb.g,
                           tb.e2, tb.g2, tb.s0, tb.invdelta, tb.deltasq6, self.splined)

    def compute(self, p, nbr, first, ghosts, t, dt, energy=True):
        tb = self.lookup
        bounds, fbuf = self.chunks(p, first)
        epot, virial = table_forces(p.x, p.type, p.n_local, nbr, first, tb.e, tb.g, tb.e2,
                                    tb.g2, tb.s0, tb.invdelta, tb.deltasq6, tb.cutsq,
                                    self.splined, energy, bounds, fbuf, p.f)
        return ForceResult(sums={"epot": epot, "virial": virial}, energy=energy)
