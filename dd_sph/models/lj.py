"""Truncated Lennard-Jones pair force, as LAMMPS' ``pair_style lj/cut``.

    U(r) = 4 eps [(sigma/r)^12 - (sigma/r)^6] - U_shift,   r < r_c
    F(r) = 24 eps (sigma/r)^6 [2 (sigma/r)^6 - 1] r_vec / r^2

per type pair (eps, sigma, r_c); pairs not given are mixed geometrically from
the like pairs (``pair_modify mix geometric``, LAMMPS' default for lj/cut);
``U_shift = U(r_c)`` when shifting is on (``pair_modify shift yes``), else 0.

With ``tail`` on (``pair_modify tail yes``), the energy and virial of the pairs beyond
r_c are added for a fluid with g(r) = 1 there (Allen & Tildesley 2017, sec. 2.8):

    E_tail = (2 pi / V) sum_ab N_a N_b int_rc^inf u(r) r^2 dr
           = (2 pi / V) sum_ab N_a N_b 4 eps sigma^3 [s^9 / 9 - s^3 / 3]
    W_tail = -(2 pi / V) sum_ab N_a N_b int_rc^inf u'(r) r^3 dr
           = (2 pi / V) sum_ab N_a N_b 4 eps sigma^3 [4 s^9 / 3 - 2 s^3],   s = sigma / r_c

(one type: E_tail / N = (8/3) pi rho eps sigma^3 [s^9/3 - s^3] and
P_tail = W_tail / 3V = (16/3) pi rho^2 eps sigma^3 [2 s^9/3 - s^3]).
"""
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..config import LJConfig
from ..threads import ChunkBuffers
from .base import ForceResult
from .md import PointParticles


@dataclass(frozen=True)
class LJTables:
    """Per type-pair constants, precomputed once (LAMMPS' lj1..lj4, cutsq, offset)."""

    lj1: np.ndarray  # 48 eps sigma^12
    lj2: np.ndarray  # 24 eps sigma^6
    lj3: np.ndarray  # 4 eps sigma^12
    lj4: np.ndarray  # 4 eps sigma^6
    cutsq: np.ndarray
    offset: np.ndarray
    etail: np.ndarray  # 2 pi 4 eps sigma^3 [s^9/9 - s^3/3]: E_tail = N_a etail_ab N_b / V
    wtail: np.ndarray  # 2 pi 4 eps sigma^3 [4 s^9/3 - 2 s^3]: W_tail = N_a wtail_ab N_b / V
    cutoff: float  # the largest r_c: the neighbour lists' interaction range

    @classmethod
    def from_config(cls, cfg):
        """Tables from an :class:`dd_sph.config.LJConfig` (already validated)."""
        nt = 1 + max(max(p.types) for p in cfg.pairs)
        eps = np.full((nt, nt), np.nan)
        sig = np.full((nt, nt), np.nan)
        rc = np.full((nt, nt), np.nan)
        for p in cfg.pairs:
            a, b = p.types
            eps[a, b] = eps[b, a] = p.epsilon
            sig[a, b] = sig[b, a] = p.sigma
            rc[a, b] = rc[b, a] = p.cutoff
        for a in range(nt):
            for b in range(nt):
                if np.isnan(eps[a, b]):
                    eps[a, b] = np.sqrt(eps[a, a] * eps[b, b])
                    sig[a, b] = np.sqrt(sig[a, a] * sig[b, b])
                    rc[a, b] = np.sqrt(rc[a, a] * rc[b, b])
        s6 = sig ** 6
        offset = 4.0 * eps * ((sig / rc) ** 12 - (sig / rc) ** 6) if cfg.shift else np.zeros_like(eps)
        s3 = (sig / rc) ** 3
        c = 8.0 * np.pi * eps * sig ** 3
        return cls(48.0 * eps * s6 * s6, 24.0 * eps * s6, 4.0 * eps * s6 * s6, 4.0 * eps * s6,
                   rc * rc, offset, c * (s3 ** 3 / 9.0 - s3 / 3.0),
                   c * (4.0 * s3 ** 3 / 3.0 - 2.0 * s3), float(rc.max()))


@njit(parallel=True, cache=True, error_model="numpy")
def lj_forces(x, typ, nlocal, ntotal, nbr, first, lj1, lj2, lj3, lj4, cutsq, offset, energy,
              bounds, fbuf, f):
    """Forces on the first ``nlocal`` of the ``ntotal`` particles (locals, then ghosts)
    from a half Verlet list.

    Local pairs (``j < nlocal``) act on both particles; a local-ghost pair acts
    on the local only and counts half of its energy and virial, its other half
    belonging to the ghost's owner. Returns ``(U, W)``: potential energy and
    virial ``sum_pairs r_ij . F_ij`` of this rank's share, or zeros unless
    ``energy`` (the forces are the same either way).

    The pair loop has no branch: every listed pair is evaluated and its force
    multiplied by ``r2 < r_c^2`` (a select), and the reaction is written to row
    ``j`` whether ``j`` is a local or a ghost. A fifth to a third of a Verlet list's
    pairs lie in its skin, in no order a branch predictor can follow; evaluating
    them costs less than the mispredictions (in.lj 32 000 atoms, one thread: 13.2 ->
    7.3 ms a force pass, the same bits). The ghost rows are zeroed and then hold the
    reactions on the ghosts, which their owners compute themselves: nothing reads them.

    The rows are cut into ``len(bounds) - 1`` chunks, one per thread; each chunk adds
    its forces into its own ``fbuf[c]`` (Newton's third law writes to rows of other
    chunks), and the buffers are summed in chunk order: the result depends on the
    number of chunks, never on the scheduling. One chunk writes ``f`` directly.
    """
    nchunks = len(bounds) - 1
    eparts = np.zeros(nchunks)
    wparts = np.zeros(nchunks)
    # one type (in.lj): coefficients in registers, no type loads; the branch on the
    # loop-invariant `multi` is hoisted out of the pair loop by the compiler
    multi = cutsq.shape[0] > 1
    rc2, a1, a2, a3, a4, u0 = cutsq[0, 0], lj1[0, 0], lj2[0, 0], lj3[0, 0], lj4[0, 0], offset[0, 0]
    for c in prange(nchunks):
        out = f if nchunks == 1 else fbuf[c]
        out[:ntotal] = 0.0
        epot = 0.0
        vir = 0.0
        for i in range(bounds[c], bounds[c + 1]):
            ti = typ[i] if multi else 0
            xi = x[i, 0]
            yi = x[i, 1]
            zi = x[i, 2]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for k in range(first[i], first[i + 1]):
                j = nbr[k]
                # written out: an inline helper (xi, yi, zi, x, j) -> (dx, dy, dz, r2)
                # measured 23 % slower on in.lj; forces/sph.py writes it out likewise
                dx = xi - x[j, 0]
                dy = yi - x[j, 1]
                dz = zi - x[j, 2]
                r2 = dx * dx + dy * dy + dz * dz
                if multi:
                    tj = typ[j]
                    rc2, a1, a2 = cutsq[ti, tj], lj1[ti, tj], lj2[ti, tj]
                r2inv = 1.0 / r2
                r6inv = r2inv * r2inv * r2inv
                fpair = r6inv * (a1 * r6inv - a2) * r2inv if r2 < rc2 else 0.0
                fx += dx * fpair
                fy += dy * fpair
                fz += dz * fpair
                out[j, 0] -= dx * fpair
                out[j, 1] -= dy * fpair
                out[j, 2] -= dz * fpair
                if energy:
                    if multi:
                        a3, a4, u0 = lj3[ti, tj], lj4[ti, tj], offset[ti, tj]
                    share = (1.0 if j < nlocal else 0.5) if r2 < rc2 else 0.0
                    e = r6inv * (a3 * r6inv - a4) - u0
                    epot += share * e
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


class LJ(PointParticles):
    """Lennard-Jones particles: the ``[lj]`` table's pair coefficients over the MD
    particles of ``[system]`` (a job with ``[system]`` alone is one)."""

    name = "lj"
    tables = {"lj": LJConfig, **PointParticles.tables}
    implied_by = ("system",)

    def __init__(self, cfg):
        super().__init__(cfg)
        self.coeffs = LJTables.from_config(cfg.lj)
        self.buffers = ChunkBuffers()
        self.cutoff = self.coeffs.cutoff
        self.ntypes = cfg.lj.ntypes
        self.with_tail = cfg.lj.tail

    def tail(self, counts, volume):
        """``(E_tail, W_tail)`` for ``counts[a]`` particles of type ``a`` in ``volume``
        (zeros unless ``lj.tail``): constants of the run, added to the reduced sums."""
        if not self.with_tail:
            return 0.0, 0.0
        n = np.asarray(counts, dtype=np.float64)
        tb = self.coeffs
        return float(n @ tb.etail @ n) / volume, float(n @ tb.wtail @ n) / volume

    def compute(self, p, nbr, first, ghosts, t, dt, energy=True):
        """Forces on the locals; with ``energy``, this rank's potential energy and virial
        too (they cost a tenth of the pair loop and most steps print nothing)."""
        tb = self.coeffs
        bounds, fbuf = self.buffers.chunks(p, first)
        epot, virial = lj_forces(p.x, p.type, p.n_local, p.n_total, nbr, first, tb.lj1, tb.lj2,
                                 tb.lj3, tb.lj4, tb.cutsq, tb.offset, energy, bounds, fbuf, p.f)
        return ForceResult(sums={"epot": epot, "virial": virial}, energy=energy)
