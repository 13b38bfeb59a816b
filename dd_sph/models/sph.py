"""Weakly compressible SPH after Müller, Charypar & Gross (2003) and Harada et al. (2007).

Smoothing functions with support h (zero for r >= h):

    poly6        W(r)      = 315 / (64 pi h^9) (h^2 - r^2)^3            (density)
    spiky        grad W(r) = -45 / (pi h^6) (h - r)^2 r_vec / r          (pressure)
    viscosity    lap W(r)  =  45 / (pi h^6) (h - r)                      (viscosity)

Density by summation including the particle itself, rho_i = sum_j m_j W(r_ij);
pressure from the equation of state p = k (rho - rho0) (``eos = "linear"``, c = sqrt(k))
or Tait's p = rho0 c^2 / 7 ((rho / rho0)^7 - 1) (``eos = "tait"``), negative pressure
optionally clamped to zero. Force densities (Müller eqs. 10 and 14; the viscous one
with ``viscosity = "muller"``)

    f_i^p = -sum_j m_j (p_i + p_j) / (2 rho_j) grad W(x_i - x_j)
    f_i^v =  mu sum_j m_j (v_j - v_i) / rho_j lap W(r_ij)

give the acceleration a_i = f_i / rho_i + g. The default viscosity is the laminar
operator of Morris, Fox & Zhu (1997), F_i^v = sum_j m_i m_j (mu_i + mu_j) r_ij . grad
W_ij / (rho_i rho_j (r_ij^2 + 0.01 h_s^2)) v_ij, divided by its lattice factor
(:func:`morris_lattice_factor`): the viscosity Laplacian is inaccurate on a lattice
(a Poiseuille channel runs 7.7 % fast). The kernels return the force
F_i = m_i a_i, whose pair terms m_i m_j (...) / (rho_i rho_j) are antisymmetric,
so each local pair is visited once (Newton's third law) and momentum is conserved.

Müller's arithmetic mean (p_i + p_j) / 2 makes the interior pressure force half of
-grad p: with sum_j V_j grad W_ij = 0 and sum_j V_j p_j grad W_ij = grad p, it is
-(0 + grad p) / 2, so a resting column carries 2 rho0 g depth. The default
(``pressure = "monaghan"``) is therefore Monaghan's (1992) symmetric form
a_i = -sum_j m_j (p_i / rho_i^2 + p_j / rho_j^2) grad W, which equals Müller's
pair term times two at uniform density and gives -grad p / rho; ``"muller"`` keeps
Müller et al.'s (2003) form.

Stabilisation (``alpha``): the spiky gradient is not the gradient of the poly6
kernel that sums the density, so the pressure force is not the gradient of the
fluid's internal energy and it feeds energy into particle-scale noise (a periodic
lattice with 0.2 m/s noise at c = 20 m/s reaches tens of m/s within 0.1 s, while
the same scheme with the poly6 gradient conserves energy to 1e-8). Monaghan's
(1992) artificial viscosity Pi_ij = -alpha c mu_ij / rho_bar_ij,
mu_ij = h_s v_ij . r_ij / (r_ij^2 + 0.01 h_s^2), h_s = h / 2, for approaching pairs,
removes it.
Fixed (wall) particles take part in density and pressure; they feel no gravity and
the integrator does not move them.

Options for viscous flow: ``walls.model = "adami"``, the wall boundary condition of
Adami, Hu & Adams (2012) (:mod:`dd_sph.models.sph_walls`: pressure extrapolated from the
fluid, no-slip or free-slip, moving walls); ``kernel = "wendland_c2"``
(:mod:`dd_sph.kernels.smoothing`); ``density = "continuity"``, the density integrated
with the continuity equation and diffused by δ-SPH (Molteni & Colagrossi 2009; Antuono
et al. 2010), ``delta``;
``background_pressure``, a constant added to the equation of state for flows without a
free surface; ``fluid.hydrostatic``, a start in hydrostatic equilibrium.
"""
import functools
import math

import numba
import numpy as np
from numba import njit, prange, uint64

from .. import setups, sizes
from ..config import (FACES, ChannelConfig, DamBreakConfig, FluidConfig, SPHConfig, TankConfig,
                      TaylorGreenConfig, WallsConfig, check_blocks)
from ..domain import Box
from ..errors import ConfigError, UserError
from ..integrate import kinetic_energy
from ..integrators import SymplecticEuler
from ..io import readers
from ..kernels.chunks import add_chunks, chunk_target, row_chunks, touched_blocks, written_rows
from ..kernels.smoothing import FUSED, density_norm, kernel_value
from ..taylor_green import initial_field
from ..threads import ChunkBuffers
from . import sph_files
from .base import Column, Field, ForceResult, Initial, Model, Observable, gravitational_energy
from .sph_walls import SUMS, eos_density, set_wall_motion, sph_wall_state, sph_wall_sums


EOS_KINDS = ("linear", "tait")


@njit(cache=True, error_model="numpy")
def sph_fixed_pairs(x, mass, fixed, nlocal, nbr, first, owner, h, wendland, nbr_m, owner_m,
                    first_m, keep_mixed, mixed, mixed_first, rho_start):
    """Once per list build: split off the pairs of two fixed particles, whose distance
    never changes. Their density terms are summed here, with each local's own term,
    into ``rho_start`` (rho_start_i = m_i W(0) + sum_{j, i and j fixed} m_j W(r_ij)); the
    other pairs are copied, row by row, to ``nbr_m`` (row i's are
    ``nbr_m[first_m[i]:first_m[i + 1]]``, with each pair's ``owner[j]`` in ``owner_m``:
    read beside the list, it is no load that waits for ``j``), the list the density pass
    of every step walks,
    and with ``keep_mixed`` those of a fixed and a mobile particle also to ``mixed`` (rows
    ``mixed_first``), the pairs the wall boundary condition sums over.
    A wall thus costs its density, forces and gradient sums only where fluid is near
    (the pairs of two fixed particles would only move what never moves).
    ``rho_start`` has a row for every ``j``, and row ``owner[j]`` (``HaloPlan.owner``)
    gathers ``j``'s share: a periodic image of this rank's own particle adds it to that
    particle (the list holds a pair with such an image once), another rank's particle to
    its ghost row, which nothing reads (the pair is held by both ranks)."""
    c = density_norm(h, wendland)
    for i in range(nlocal):
        rho_start[i] = mass[i] * kernel_value(0.0, h, c, wendland)
    for i in range(nlocal, len(rho_start)):
        rho_start[i] = 0.0
    m = uint64(0)  # (unsigned counts: no negative-index test at the stores)
    mm = uint64(0)
    for i in range(nlocal):
        first_m[i] = m
        if keep_mixed:
            mixed_first[i] = mm
        xi, yi, zi, mi, wall = x[i, 0], x[i, 1], x[i, 2], mass[i], fixed[i] != 0
        acc = 0.0
        for k in range(first[i], first[i + 1]):
            j = nbr[k]
            if wall and fixed[j] != 0:
                dx = xi - x[j, 0]
                dy = yi - x[j, 1]
                dz = zi - x[j, 2]
                w = kernel_value(dx * dx + dy * dy + dz * dz, h, c, wendland)
                acc += mass[j] * w
                rho_start[owner[j]] += mi * w
            else:
                nbr_m[m] = j
                owner_m[m] = owner[j]
                m += uint64(1)
                if keep_mixed and (wall or fixed[j] != 0):
                    mixed[mm] = j
                    mm += uint64(1)
        rho_start[i] += acc
    first_m[nlocal] = m
    if keep_mixed:
        mixed_first[nlocal] = mm


def sph_density(x, v, mass, nlocal, nbr, nbr_owner, first, h, wendland, rho_start, rho, near,
                near_owner, near_first, near_end, grad, lap, continuity, drho, bounds, blocks,
                rbuf, dbuf, laplacian=True):
    """rho_i = rho_start_i + sum_j m_j W(r_ij) for the first ``nlocal`` particles (half
    list; from :func:`sph_fixed_pairs`: the list without the pairs of two fixed particles,
    and the start values that hold those and the particle's own term).

    It also writes the pairs with 0 < r_ij < h, row by row, to ``near`` (row i's are
    ``near[near_first[i]:near_end[i]]``), with their gradient factor ``grad``
    (-grad W = grad * (x_i - x_j): spiky, or Wendland C2 with ``wendland``) and Müller's
    viscosity Laplacian ``lap`` (0 for Wendland C2, which has none; written only with
    ``laplacian``, which Morris' viscosity, formed from ``grad``, does not read: 8 bytes
    a pair less to store), so that the later pair loops of the step visit only those (the
    Verlet list also holds the skin's pairs, half of it) and take no square root.
    With ``continuity`` it writes the rate of the continuity equation into ``drho``,
    d rho_i / dt = sum_j m_j (v_i - v_j) . grad W_ij.
    As in every pair loop of the model, a pair's fields other than x are read, and its
    share of the sums added, at ``owner[j]`` (``HaloPlan.owner``; ``nbr_owner`` beside
    ``nbr``, and written with ``near`` to ``near_owner``): a periodic image of this
    rank's own particle is its particle but for the position, another rank's particle
    its ghost row (``rho`` and ``drho`` hold ``len(rho)`` > every j rows; a ghost row's
    partial sum is scratch, as the pair is held by both ranks).

    The rows run in the chunks ``bounds`` (:mod:`dd_sph.kernels.chunks`), a thread each,
    with the buffers ``rbuf`` and ``dbuf`` (of ``rho`` and ``drho``) zeroed and summed in
    the blocks of rows ``blocks`` flags (:func:`touched_blocks`): a chunk keeps its
    pairs within its own stretch of the list, from ``first[bounds[c]]`` on, so rows hold
    their pairs contiguously and a gap of skin pairs lies between chunks.
    The loop has no branch on the distance, which half of the list's pairs would
    mispredict (15 % faster): W takes max(h^2 - r^2, 0), and every pair is written to
    ``near`` at the running count ``m``, which only a kept pair advances (m never passes
    the pair's own place in the list).
    As in every pair loop here, row i's values are read into locals once: the stores
    to row j could alias them, so the compiler would otherwise reload them per pair.

    Each set of the switches ``wendland``, ``continuity`` and ``laplacian`` runs its own
    compiled loop (:func:`density_loop`)."""
    loop = density_loop(bool(wendland), bool(continuity), bool(laplacian))
    loop(x, v, mass, nlocal, nbr, nbr_owner, first, h, rho_start, rho, near, near_owner,
         near_first, near_end, grad, lap, drho, bounds, blocks, rbuf, dbuf)


@functools.cache
def density_loop(wendland, continuity, laplacian):
    """The pair loop of :func:`sph_density` compiled for one set of its switches, held as
    constants of the closure (as :func:`forces_loop`)."""

    @njit(parallel=True, cache=True, error_model="numpy", fastmath=FUSED)
    def loop(x, v, mass, nlocal, nbr, nbr_owner, first, h, rho_start, rho, near, near_owner,
             near_first, near_end, grad, lap, drho, bounds, blocks, rbuf, dbuf):
        h2 = h * h
        c = density_norm(h, wendland)
        cg = 210.0 / (math.pi * h ** 5) if wendland else 45.0 / (math.pi * h ** 6)
        inv_h = 1.0 / h
        nchunks = len(bounds) - 1
        for b in prange(blocks.shape[1]):
            lo, hi = written_rows(blocks, b, len(rho))
            for i in range(lo, hi):
                rho[i] = rho_start[i] if i < nlocal else 0.0
                if continuity:
                    drho[i] = 0.0
        for chunk in prange(nchunks):
            out = chunk_target(rbuf, chunk, bounds, blocks)
            # (unused without continuity)
            rates = chunk_target(dbuf, chunk, bounds if continuity else bounds[:2], blocks)
            m = uint64(first[bounds[chunk]])  # (unsigned: no negative-index test)
            for i in range(bounds[chunk], bounds[chunk + 1]):
                near_first[i] = m
                xi, yi, zi, mi = x[i, 0], x[i, 1], x[i, 2], mass[i]
                ui, vi, wi = v[i, 0], v[i, 1], v[i, 2]
                acc = 0.0
                rate = 0.0
                for k in range(first[i], first[i + 1]):
                    j = nbr[k]
                    o = nbr_owner[k]
                    dx = xi - x[j, 0]
                    dy = yi - x[j, 1]
                    dz = zi - x[j, 2]
                    r2 = dx * dx + dy * dy + dz * dz
                    r = math.sqrt(r2)
                    if wendland:
                        e = max(1.0 - r * inv_h, 0.0)
                        e3 = e * e * e
                        w = c * e3 * e * (1.0 + 4.0 * r * inv_h)
                        s = cg * e3
                        visc = 0.0
                    else:
                        e = max(h2 - r2, 0.0)
                        w = c * e * e * e
                        u = h - r
                        s = cg * u * u / r
                        visc = cg * u
                    acc += mass[o] * w
                    out[o] += mi * w
                    kept = (r2 < h2) & (r2 > 0.0)
                    if continuity:  # (v_i - v_j) . grad W_ij, grad W_ij = -s (x_i - x_j), within h
                        cr = -(s if kept else 0.0) * ((ui - v[o, 0]) * dx + (vi - v[o, 1]) * dy
                                                      + (wi - v[o, 2]) * dz)
                        rate += mass[o] * cr
                        rates[o] += mi * cr
                    near[m] = j
                    near_owner[m] = o
                    grad[m] = s
                    if laplacian:
                        lap[m] = visc
                    m += uint64(kept)
                out[i] += acc
                if continuity:
                    rates[i] += rate
                near_end[i] = m
        add_chunks(rbuf, rho, bounds, blocks)
        if continuity:
            add_chunks(dbuf, drho, bounds, blocks)

    return loop


@njit(parallel=True, cache=True, error_model="numpy")
def sph_density_step(rho, drho, ddelta, fixed, n, dt, delta):
    """rho += dt (d rho/dt + D) for the mobile of the first ``n`` particles: the rate of
    the continuity equation at this step's positions and velocities, and the δ-SPH
    diffusion D of the last force computation (``delta``: whether there is one)."""
    for i in prange(n):
        if not fixed[i]:
            rho[i] += dt * (drho[i] + ddelta[i]) if delta else dt * drho[i]

@njit(parallel=True, cache=True, error_model="numpy")
def sph_pressure(rho, n, rho0, k, tait, clamp, pb, p):
    """Equation of state for the first ``n`` particles: linear k (rho - rho0) or Tait,
    plus the background pressure ``pb``."""
    for i in prange(n):
        if tait:
            val = rho0 * k / 7.0 * ((rho[i] / rho0) ** 7 - 1.0) + pb
        else:
            val = k * (rho[i] - rho0) + pb
        p[i] = max(val, 0.0) if clamp else val


@njit(parallel=True, cache=True, error_model="numpy")
def sph_volumes(mass, rho, p, slip, n, vol, q, vvol):
    """Per particle, so that no pair loop divides by a density: the volume
    V_i = m_i / rho_i, q_i = p_i / rho_i^2 and the volume the viscous term sees, V_i but
    0 for a free-slip wall particle (``slip``), which exerts no shear (Adami, Hu & Adams
    2012), for the first ``n`` rows (ghosts too)."""
    for i in prange(n):
        vol[i] = mass[i] / rho[i]
        q[i] = p[i] / (rho[i] * rho[i])
        vvol[i] = 0.0 if slip[i] else vol[i]


@njit(parallel=True, cache=True, error_model="numpy", fastmath=FUSED)
def sph_correction_sums(x, vol, nlocal, near, near_owner, near_first, near_end, grad, A, bounds,
                        blocks, buf):
    """The matrices of the kernel gradient correction (Bonet & Lok 1999)
    A_i = sum_j V_j (x_j - x_i) (x) grad W_ij, V_j = m_j / rho_j, for every row of ``A``
    (j's fields at ``owner[j]``, and its share added there, as in :func:`sph_density`).
    A_i = sum_j V_j s_ij d (x) d (d = x_i - x_j, grad W = -s d) is symmetric: the six
    components (xx, xy, xz, yy, yz, zz) of s d (x) d are formed once per pair and added
    to row i (in registers) with V_j and to row j with V_i. ``near``, ``grad``: the pairs
    within the support and their s, from :func:`sph_density`; the rows run in the chunks
    ``bounds`` with the buffers ``buf`` in the blocks ``blocks`` (:mod:`dd_sph.kernels.chunks`),
    ``buf[0]`` being ``A`` itself (``ChunkBuffers.outputs``)."""
    nchunks = len(bounds) - 1
    for b in prange(blocks.shape[1]):
        lo, hi = written_rows(blocks, b, len(A))
        for i in range(lo, hi):
            for m in range(6):
                A[i, m] = 0.0
    for chunk in prange(nchunks):
        out = chunk_target(buf, chunk, bounds, blocks, True)
        for i in range(bounds[chunk], bounds[chunk + 1]):
            xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
            vi = vol[i]
            a0 = a1 = a2 = a3 = a4 = a5 = 0.0
            for k in range(uint64(near_first[i]), uint64(near_end[i])):
                j = near[k]
                o = near_owner[k]
                d0 = xi - x[j, 0]
                d1 = yi - x[j, 1]
                d2 = zi - x[j, 2]
                s = grad[k]  # -grad W = s d
                s0, s1, s2 = s * d0, s * d1, s * d2
                t0, t1, t2, t3, t4, t5 = s0 * d0, s0 * d1, s0 * d2, s1 * d1, s1 * d2, s2 * d2
                vj = vol[o]
                a0 += vj * t0
                a1 += vj * t1
                a2 += vj * t2
                a3 += vj * t3
                a4 += vj * t4
                a5 += vj * t5
                out[o, 0] += vi * t0
                out[o, 1] += vi * t1
                out[o, 2] += vi * t2
                out[o, 3] += vi * t3
                out[o, 4] += vi * t4
                out[o, 5] += vi * t5
            out[i, 0] += a0
            out[i, 1] += a1
            out[i, 2] += a2
            out[i, 3] += a3
            out[i, 4] += a4
            out[i, 5] += a5
    add_chunks(buf, A, bounds, blocks, True)


@njit(parallel=True, cache=True, error_model="numpy", fastmath=FUSED)
def sph_density_gradient_sums(x, vol, rho, nlocal, near, near_owner, near_first, near_end, grad,
                              G, bounds, blocks, buf):
    """G_i = sum_j V_j (rho_j - rho_i) grad W_ij for every row of ``G`` (j's at
    ``owner[j]``, as in :func:`sph_density`): with L_i, the renormalized density gradient of
    Antuono et al. (2010), <grad rho>_i = L_i G_i. With grad W_ij = -s d, d = x_i - x_j,
    both rows of a pair get -(rho_j - rho_i) s d times the other's volume. The rows run
    in the chunks ``bounds`` with the buffers ``buf`` in the blocks ``blocks``, ``buf[0]``
    being ``G`` itself (``ChunkBuffers.outputs``)."""
    nchunks = len(bounds) - 1
    for b in prange(blocks.shape[1]):
        lo, hi = written_rows(blocks, b, len(G))
        for i in range(lo, hi):
            for m in range(3):
                G[i, m] = 0.0
    for chunk in prange(nchunks):
        out = chunk_target(buf, chunk, bounds, blocks, True)
        for i in range(bounds[chunk], bounds[chunk + 1]):
            xi, yi, zi, ri, vi = x[i, 0], x[i, 1], x[i, 2], rho[i], vol[i]
            g0 = g1 = g2 = 0.0
            for k in range(uint64(near_first[i]), uint64(near_end[i])):
                j = near[k]
                o = near_owner[k]
                e = (ri - rho[o]) * grad[k]  # -(rho_j - rho_i) s
                t0, t1, t2 = e * (xi - x[j, 0]), e * (yi - x[j, 1]), e * (zi - x[j, 2])
                vj = vol[o]
                g0 += vj * t0
                g1 += vj * t1
                g2 += vj * t2
                out[o, 0] += vi * t0
                out[o, 1] += vi * t1
                out[o, 2] += vi * t2
            out[i, 0] += g0
            out[i, 1] += g1
            out[i, 2] += g2
    add_chunks(buf, G, bounds, blocks, True)


@njit(parallel=True, cache=True, error_model="numpy")
def sph_renormalized_gradient(L, G, nlocal, out):
    """out_i = L_i G_i (L from :func:`sph_correction_inverse`, G from
    :func:`sph_density_gradient_sums`) for the first ``nlocal`` rows."""
    for i in prange(nlocal):
        g0, g1, g2 = G[i, 0], G[i, 1], G[i, 2]
        out[i, 0] = L[i, 0] * g0 + L[i, 1] * g1 + L[i, 2] * g2
        out[i, 1] = L[i, 1] * g0 + L[i, 3] * g1 + L[i, 4] * g2
        out[i, 2] = L[i, 2] * g0 + L[i, 4] * g1 + L[i, 5] * g2


@njit(parallel=True, cache=True, error_model="numpy")
def sph_correction_inverse(A, fixed, nlocal, L):
    """L_i = A_i^-1 (from :func:`sph_correction_sums`), so that
    sum_j V_j (f_j - f_i) L_i grad W_ij is exact for linear f. Where A_i is nearly
    singular (det < 0.1: the free surface) and for fixed particles, L_i = I. L is
    symmetric and kept as A is, six entries: xx, xy, xz, yy, yz, zz."""
    for i in prange(nlocal):
        xx, xy, xz, yy, yz, zz = A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5]
        c0 = yy * zz - yz * yz  # cofactors of the symmetric matrix
        c1 = xz * yz - xy * zz
        c2 = xy * yz - xz * yy
        det = xx * c0 + xy * c1 + xz * c2
        if fixed[i] or det < 0.1:
            L[i, 0] = L[i, 3] = L[i, 5] = 1.0
            L[i, 1] = L[i, 2] = L[i, 4] = 0.0
            continue
        # inverse by cofactors: L = adj(A) / det(A), symmetric
        c4 = xx * zz - xz * xz
        c5 = xy * xz - xx * yz
        c8 = xx * yy - xy * xy
        L[i, 0] = c0 / det
        L[i, 1] = c1 / det
        L[i, 2] = c2 / det
        L[i, 3] = c4 / det
        L[i, 4] = c5 / det
        L[i, 5] = c8 / det


def sph_forces(x, v, vw, mass, rho, p, vol, q, vvol, fixed, nlocal, near, near_owner, near_first,
               near_end, grad, lap, h, mu, morris, gravity, muller, alpha, c, correct, L, f,
               delta, grad_rho, ddelta, wall_velocities, bounds, blocks, fbuf, dbuf):
    """Pressure, viscosity and body forces F_i = m_i a_i on the first ``nlocal`` particles
    (j's fields at ``owner[j]``, and its share of the pair forces added there, as in
    :func:`sph_density`).

    ``muller``: the pair pressure term m_i m_j (p_i + p_j) / (2 rho_i rho_j) of Müller's
    eq. (10); else Monaghan's m_i m_j (p_i / rho_i^2 + p_j / rho_j^2); ``vol`` and ``q``
    from :func:`sph_volumes` (m_i m_j / (rho_i rho_j) = V_i V_j). ``alpha`` > 0 adds Monaghan's
    artificial viscosity m_i m_j Pi_ij to the pair pressure term of approaching pairs.
    ``correct`` applies (L_i + L_j) / 2 to the pressure gradient (antisymmetric, so
    momentum is kept). ``near``, ``grad``, ``lap``: the pairs within the support and
    their kernel factors, from :func:`sph_density`, which leaves out the pairs of two
    fixed particles: a fixed particle's F is the force of the mobile ones on it.
    The viscous term mu V_i V_j lap (v_j - v_i) takes the velocities ``vw`` and volumes
    ``vvol`` (:func:`sph_volumes`): a wall particle shows the fluid the velocity of the
    wall boundary condition (read only with ``wall_velocities``: without, the viscous
    term takes ``v``, and ``vvol`` may be ``vol``). lap is Müller's viscosity
    Laplacian (``lap``), or with ``morris`` the factor of Morris, Fox & Zhu (1997),
    -2 r . grad W / (r^2 + 0.01 h_s^2) = 2 s r^2 / (r^2 + 0.01 h_s^2).

    With ``delta`` > 0 the same pass writes the δ-SPH diffusion of the density (Antuono
    et al. 2010) into ``ddelta`` (ghost rows: their share), between mobile particles,
    D_i = delta h_s c sum_j psi_ij . grad W_ij V_j,
    psi_ij = 2 (rho_j - rho_i) (x_j - x_i) / r^2 - (<grad rho>_i + <grad rho>_j),
    with the renormalized gradients ``grad_rho`` (:func:`sph_renormalized_gradient`): it
    vanishes for a linear density (a hydrostatic column) and keeps the total mass.

    The rows run in the chunks ``bounds`` with the buffers ``fbuf`` and ``dbuf`` (of ``f``
    and ``ddelta``) in the blocks ``blocks`` (:mod:`dd_sph.kernels.chunks`).

    Each set of the switches ``muller``, ``morris``, ``alpha > 0``, ``correct``,
    ``delta > 0`` and ``wall_velocities`` runs its own compiled loop
    (:func:`forces_loop`).
    """
    loop = forces_loop(bool(muller), bool(morris), alpha > 0.0, bool(correct), delta > 0.0,
                       bool(wall_velocities))
    loop(x, v, vw, mass, rho, p, vol, q, vvol, fixed, nlocal, near, near_owner, near_first, near_end,
         grad, lap, h, mu, gravity, alpha, c, L, f, delta, grad_rho, ddelta, bounds, blocks, fbuf,
         dbuf)


@functools.cache
def forces_loop(muller, morris, viscous, correct, diffusive, wall_velocities):
    """The pair loop of :func:`sph_forces` compiled for one set of its switches, held as
    constants of the closure: the compiler leaves the code of the others out of the loop.
    With one loop for all, a branch per switch and pair kept LLVM from scheduling the
    arithmetic: the dam break at h = 2.6 dx (35 252 particles, one thread) took 14.6 ms a
    pass against 10.9 ms."""

    @njit(parallel=True, cache=True, error_model="numpy", fastmath=FUSED)
    def loop(x, v, vw, mass, rho, p, vol, q, vvol, fixed, nlocal, near, near_owner, near_first,
             near_end, grad, lap, h, mu, gravity, alpha, c, L, f, delta, grad_rho,
             ddelta, bounds, blocks, fbuf, dbuf):
        hs = 0.5 * h  # smoothing length: half the support
        eps2 = 0.01 * hs * hs
        avc = 2.0 * alpha * c * hs
        nchunks = len(bounds) - 1
        half = 0.5 if correct else 1.0  # the mean (L_i + L_j) / 2, halved once per pair
        dcoef = delta * hs * c
        for b in prange(blocks.shape[1]):
            lo, hi = written_rows(blocks, b, len(f))
            for i in range(lo, hi):
                for d in range(3):
                    f[i, d] = mass[i] * gravity[d] if i < nlocal and not fixed[i] else 0.0
                if diffusive:
                    ddelta[i] = 0.0
        for chunk in prange(nchunks):
            out = chunk_target(fbuf, chunk, bounds, blocks)
            # (unused without diffusion)
            dout = chunk_target(dbuf, chunk, bounds if diffusive else bounds[:2], blocks)
            l0 = l1 = l2 = l3 = l4 = l5 = 0.0
            for i in range(bounds[chunk], bounds[chunk + 1]):
                xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
                ui, vi, wi = v[i, 0], v[i, 1], v[i, 2]
                mi, ri, pi_, qi = mass[i], rho[i], p[i], q[i]
                mu_vi, hv_i = mu * vvol[i], 0.5 * vol[i]
                ai, bi, ci = vw[i, 0], vw[i, 1], vw[i, 2]
                mobile_i = fixed[i] == 0
                gi0 = gi1 = gi2 = 0.0
                if diffusive:
                    gi0, gi1, gi2 = grad_rho[i, 0], grad_rho[i, 1], grad_rho[i, 2]
                rate = 0.0
                if correct:
                    l0, l1, l2, l3, l4, l5 = L[i, 0], L[i, 1], L[i, 2], L[i, 3], L[i, 4], L[i, 5]
                fx = 0.0
                fy = 0.0
                fz = 0.0
                for k in range(uint64(near_first[i]), uint64(near_end[i])):
                    j = near[k]
                    o = near_owner[k]
                    dx = xi - x[j, 0]
                    dy = yi - x[j, 1]
                    dz = zi - x[j, 2]
                    du = ui - v[o, 0]
                    dv = vi - v[o, 1]
                    dw = wi - v[o, 2]
                    mm = mi * mass[o]
                    if muller:
                        pterm = hv_i * vol[o] * (pi_ + p[o])
                    else:
                        pterm = mm * (qi + q[o])
                    if viscous:
                        # m_i m_j Pi_ij, Pi_ij = -alpha c mu_ij / rho_bar (Monaghan 1992), with
                        # mu_ij = h_s v_ij . x_ij / (r^2 + eps^2) and rho_bar = (rho_i + rho_j) / 2,
                        # in one division; for approaching pairs only: min(vr, 0), not a branch
                        # that half the pairs miss
                        vr = du * dx + dv * dy + dw * dz
                        r2 = dx * dx + dy * dy + dz * dz
                        pterm -= (avc * min(vr, 0.0) * mm) / ((r2 + eps2) * (ri + rho[o]))
                    fp = half * pterm * grad[k]  # along x_i - x_j: -pterm grad W
                    if morris:
                        r2 = dx * dx + dy * dy + dz * dz
                        visc = 2.0 * grad[k] * r2 / (r2 + eps2)
                    else:
                        visc = lap[k]
                    if diffusive and mobile_i and fixed[o] == 0:
                        dd = dcoef * grad[k] * (2.0 * (rho[o] - ri)
                                                + (gi0 + grad_rho[o, 0]) * dx
                                                + (gi1 + grad_rho[o, 1]) * dy
                                                + (gi2 + grad_rho[o, 2]) * dz)
                        rate += dd * vol[o]
                        dout[o] -= dd * vol[i]
                    fv = mu_vi * vvol[o] * visc  # along v_j - v_i (the viscous velocities)
                    ex, ey, ez = dx, dy, dz
                    if correct:  # L_i + L_j, symmetric (xx, xy, xz, yy, yz, zz)
                        sxx, sxy, sxz = l0 + L[o, 0], l1 + L[o, 1], l2 + L[o, 2]
                        syy, syz, szz = l3 + L[o, 3], l4 + L[o, 4], l5 + L[o, 5]
                        ex = sxx * dx + sxy * dy + sxz * dz
                        ey = sxy * dx + syy * dy + syz * dz
                        ez = sxz * dx + syz * dy + szz * dz
                    if wall_velocities:
                        du, dv, dw = ai - vw[o, 0], bi - vw[o, 1], ci - vw[o, 2]
                    gx = fp * ex - fv * du
                    gy = fp * ey - fv * dv
                    gz = fp * ez - fv * dw
                    fx += gx
                    fy += gy
                    fz += gz
                    out[o, 0] -= gx
                    out[o, 1] -= gy
                    out[o, 2] -= gz
                out[i, 0] += fx
                out[i, 1] += fy
                out[i, 2] += fz
                if diffusive:
                    dout[i] += rate
        add_chunks(fbuf, f, bounds, blocks)
        if diffusive:
            add_chunks(dbuf, ddelta, bounds, blocks)

    return loop


@njit(cache=True, error_model="numpy")
def sph_speeds(f, v, mass, fixed, nlocal):
    """The largest |a| = |F| / m and |v| of the mobile locals (for the time step): the
    largest squares, then one root each (the root is monotonic, so the same numbers as
    the largest roots), with the fixed rows' squares selected away rather than branched
    over."""
    a2max = 0.0
    v2max = 0.0
    for i in range(nlocal):
        a2 = (f[i, 0] ** 2 + f[i, 1] ** 2 + f[i, 2] ** 2) / mass[i] ** 2
        v2 = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
        a2max = max(a2max, 0.0 if fixed[i] else a2)
        v2max = max(v2max, 0.0 if fixed[i] else v2)
    return math.sqrt(a2max), math.sqrt(v2max)


def lattice_mass(rho0, dx, h, kernel="poly6_spiky"):
    """Particle mass that makes the summation density of a simple-cubic lattice of
    spacing ``dx`` exactly ``rho0`` (m = rho0 / sum_j W(r_j)); for poly6 at h = 2 dx it
    is 0.99 rho0 dx^3, so the fluid starts at rest instead of 1 % compressed."""
    n = int(np.ceil(h / dx)) + 1
    g = np.arange(-n, n + 1) * dx
    r2 = (g[:, None, None] ** 2 + g[None, :, None] ** 2 + g[None, None, :] ** 2).ravel()
    r2 = r2[r2 < h * h]
    if kernel == "wendland_c2":
        q = np.sqrt(r2) / h
        w = 21.0 / (2.0 * np.pi * h ** 3) * (1.0 - q) ** 4 * (1.0 + 4.0 * q)
    else:
        w = 315.0 / (64.0 * np.pi * h ** 9) * (h * h - r2) ** 3
    return rho0 / float(np.sum(w))


def morris_lattice_factor(h_over_dx, kernel):
    """lambda = sum_j V lap_j y_j^2 / 2 over a simple-cubic lattice at support
    ``h_over_dx`` (V = 1 / sum_j W_j, as :func:`lattice_mass` makes it; in units of the
    spacing, since lambda does not depend on the scale): the Morris operator's
    Laplacian of y^2, whose exact value is 2, over 2. The lattice sum falls short of the
    integral (6 % for poly6/spiky at h = 2 dx, 4 % for Wendland C2 at h = 2.6 dx, the
    0.01 h_s^2 of the denominator included), so the viscous force is divided by lambda,
    as the lattice mass makes the summation density exact on the lattice."""
    h = h_over_dx
    n = int(np.ceil(h)) + 1
    g = np.arange(-n, n + 1, dtype=np.float64)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    r2 = (grid ** 2).sum(axis=1)
    inside = r2 < h * h
    grid, r2 = grid[inside], r2[inside]
    r = np.sqrt(r2)
    if kernel == "wendland_c2":
        w = 21.0 / (2.0 * np.pi * h ** 3) * (1.0 - r / h) ** 4 * (1.0 + 4.0 * r / h)
        s = 210.0 / (np.pi * h ** 5) * (1.0 - r / h) ** 3
    else:
        w = 315.0 / (64.0 * np.pi * h ** 9) * (h * h - r2) ** 3
        s = 45.0 / (np.pi * h ** 6) * (h - r) ** 2 / np.where(r > 0, r, 1.0)
    lap = np.where(r2 > 0, 2.0 * s * r2 / (r2 + 0.0025 * h * h), 0.0)
    return float(np.sum(lap * grid[:, 1] ** 2) / np.sum(w)) / 2.0


@njit(cache=True)
def equation_of_state_density(p, rho0, k, tait):
    """:func:`sph_walls.eos_density` of each pressure in ``p``."""
    rho = np.empty(len(p))
    for i in range(len(p)):
        rho[i] = eos_density(p[i], rho0, k, tait)
    return rho


def hydrostatic_pressure(sites, blocks, gravity, rho0):
    """rho0 |g| d for the sites of each block, d their depth below the block's top
    against the gravity ``g``."""
    g = float(np.linalg.norm(gravity))
    if g == 0.0:
        return np.zeros(sum(len(x) for x in sites))
    up = -np.asarray(gravity) / g
    tops = [sum(max(lo * u, hi * u) for lo, hi, u in zip(blk.lo, blk.hi, up)) for blk in blocks]
    return np.concatenate([rho0 * g * (top - x @ up) for x, top in zip(sites, tops)])


def time_step(h, c, mu, rho0, amax, vmax, cfl, visc, force):
    """dt = min(cfl h / (c + vmax), visc h_s^2 rho0 / mu, force sqrt(h / amax))
    (Monaghan 1992 and Morris et al. 1997), h the support radius and h_s = h / 2 the
    smoothing length of Morris' viscous limit: at visc h^2 rho0 / mu, 4 times longer,
    a Poiseuille flow at h = 2 dx grows a particle-scale oscillation within 100 steps."""
    dt = cfl * h / (c + vmax)
    if mu > 0.0:
        dt = min(dt, visc * 0.25 * h * h * rho0 / mu)
    if amax > 0.0:
        dt = min(dt, force * math.sqrt(h / amax))
    return dt


class SPH(Model):
    """Fluid and wall particles: density (summed, or its rate and step) -> EOS ->
    forward(rho, p) -> [Adami walls: wall sums -> wall state -> forward] -> V = m / rho,
    p / rho^2 -> correction (and δ-SPH gradient) sums -> L = A^-1 -> forward -> pressure,
    viscosity, body forces (and δ-SPH diffusion); symplectic Euler with the adaptive time
    step. The pair loops read and add at the halo's row owners (``by_owner``): a
    periodic image of the rank's own particle is only a position, so no sum is reversed
    and the forwards copy the images' x alone. Walls (``fixed``, species 1) do not move."""

    name = "sph"
    title = "SPH"
    wall_species = 1
    fields = {"rho": Field(np.float64, (), "density", "kg m-3"),
              "p": Field(np.float64, (), "pressure", "Pa"),
              "fixed": Field(np.int8, ()), "L": Field(np.float64, (6,), saved=False),
              # a free-slip wall particle; the velocity a particle shows the viscous term
              "slip": Field(np.int8, (), saved=False), "vw": Field(np.float64, (3,), saved=False),
              # the continuity equation's rate, the δ-SPH diffusion of the last force
              # computation and the renormalized density gradient
              "drho": Field(np.float64, (), saved=False),
              "ddelta": Field(np.float64, (), saved=False),
              "grad_rho": Field(np.float64, (3,), saved=False)}
    forward = ("x", "v")  # the viscous term needs the ghosts' velocities
    newton = True
    by_owner = True
    # (the keys read the ids, sph_fixed_pairs the walls' masses and flags at the row)
    image_fields = ("id", "x", "mass", "fixed")
    columns = (Column("dt", "Dt", ".4g"), Column("ke", "KinEng", ".8g"),
               Column("front", "Front", ".6g"), Column("rho_max", "RhoMax/rho0", ".6g"),
               Column("p_max", "Pmax", ".6g"))
    observables = (Observable("kinetic_energy", "ke", "J"),
                   Observable("potential_energy", "pe", "J"),
                   Observable("total_energy", "etotal", "J"),
                   Observable("pressure", "p_mean", "Pa"), Observable("surge_front", "front", "m"),
                   Observable("density_max", "density_max", "kg m-3"), Observable("pressure_max", "p_max", "Pa"))
    default_dt = 0.0  # adaptive: the first force computation sets dt
    tables = {"sph": SPHConfig, "fluid": FluidConfig, "walls": WallsConfig,
              "dam_break": DamBreakConfig, "channel": ChannelConfig,
              "taylor_green": TaylorGreenConfig, "tank": TankConfig}
    needs = {"fluid": "[sph] needs [fluid] with dx and [[fluid.blocks]]"}
    job = "SPH"
    box_need = "an SPH job needs the tank's inner size"
    setup_bytes_per_particle = 370
    run_bytes_per_particle = 480  # (with the Adami walls' sums and the δ-SPH rows)
    bytes_per_pair = 36  # (it keeps six more lists: about 1500 bytes at h = 2 dx)
    wall_site_bytes = 64  # a site of the outer box while the walls are cut from it

    # ---------------------------------------------------------------- the job file
    @classmethod
    def foreign(cls, table, owner):
        if table in owner.implied_by:
            return (f"[{table}] is for {owner.job} jobs; an SPH job places particles with "
                    "[fluid] and [walls]")
        return super().foreign(table, owner)

    @classmethod
    def validate(cls, cfg):
        """The tank: whole numbers of dx along every edge (the wall and periodic lattices
        need them), obstacles inside it and apart, open faces only where there is a wall."""
        for d, (edge, periodic) in enumerate(zip(cfg.box.edges, cfg.box.periodic)):
            cells = edge / cfg.fluid.dx
            if not math.isfinite(cells):
                raise ConfigError(f"box.edges[{d}] = {edge:g} is more than 1e308 times "
                                  f"fluid.dx = {cfg.fluid.dx:g}: far more particles than "
                                  "can be made; make fluid.dx larger")
            if abs(cells - round(cells)) > 1e-6 * max(cells, 1.0):
                raise ConfigError(f"box.edges[{d}] = {edge:g} is not a whole number of "
                                  f"fluid.dx = {cfg.fluid.dx:g} ({cells:.6g}): the wall and "
                                  "periodic lattices need it")
        f, w, b = cfg.fluid, cfg.walls, cfg.box
        if w.layers == 0 and not (f.read or w.read):
            raise ConfigError("walls.layers = 0 makes no wall layers: the walls must then come "
                              "from a file (walls.read, or wall particles in fluid.read)")
        check_blocks("walls.obstacles", w.obstacles, f.dx, f"fluid.dx = {f.dx:g}",
                     "their wall particles would coincide; make the obstacles touch instead")
        top = [o + e for o, e in zip(b.origin, b.edges)]
        slack = 1e-6 * f.dx  # (origin + edges may round below a corner given as their sum)
        for k, ob in enumerate(w.obstacles):
            if any(low < o - slack or high > t + slack
                   for low, high, o, t in zip(ob.lo, ob.hi, b.origin, top)):
                raise ConfigError(f"walls.obstacles[{k}] = {list(ob.lo)}..{list(ob.hi)} is not "
                                  f"inside the tank {list(b.origin)}..{top} (box.origin to "
                                  "box.origin + box.edges): an obstacle stands in the tank")
        for face in w.open:
            if b.periodic["xyz".index(face[0])]:
                raise ConfigError(f"walls.open = {face!r} has no effect: box.periodic makes "
                                  f"{face[0]} periodic, so there is no wall to open")
        for key, faces in (("walls.free_slip", w.free_slip),
                           ("walls.moving", [m.face for m in w.moving])):
            for face in faces:
                if b.periodic["xyz".index(face[0])]:
                    raise ConfigError(f"{key} names {face!r}, but box.periodic makes {face[0]} "
                                      "periodic: there is no wall at that face")
        cls._validate_channel(cfg)
        cls._validate_taylor_green(cfg)
        g = cfg.sph.gravity
        if cfg.tank.depth > 0 and (sum(c != 0.0 for c in g) != 1 or min(g) >= 0.0):
            raise ConfigError(f"tank.depth = {cfg.tank.depth:g} needs sph.gravity along minus one "
                              f"axis (the floor across it), not {list(g)}")

    @staticmethod
    def _validate_channel(cfg):
        """A channel flow runs along a periodic x between no-slip walls at y- and y+."""
        flow, w, b = cfg.channel.flow, cfg.walls, cfg.box
        if flow == "none":
            return
        need = f"channel.flow = {flow!r} needs"
        if not b.periodic[0] or b.periodic[1]:
            raise ConfigError(f"{need} box.periodic = [true, false, ...]: the flow runs along a "
                              "periodic x between walls at y- and y+")
        for face in ("y-", "y+"):
            if face in w.open or face in w.free_slip:
                raise ConfigError(f"{need} a no-slip wall at {face}")
        moving = {m.face: m.velocity for m in w.moving}
        if flow == "poiseuille" and (moving or cfg.sph.gravity[0] == 0.0
                                     or any(cfg.sph.gravity[1:])):
            raise ConfigError(f"{need} walls at rest and sph.gravity = [F, 0, 0], F != 0 (the "
                              "body force that drives it)")
        if flow == "couette" and (set(moving) != {"y+"} or moving["y+"][0] == 0.0
                                  or moving["y+"][2] != 0.0 or any(cfg.sph.gravity)):
            raise ConfigError(f"{need} one [[walls.moving]] with face = \"y+\" and velocity = "
                              "[U, 0, 0], U != 0, and sph.gravity = [0, 0, 0]")

    @classmethod
    def _validate_taylor_green(cls, cfg):
        """The vortex fills a square periodic in x and y."""
        b = cfg.box
        if cfg.taylor_green.velocity == 0.0:
            return
        need = f"taylor_green.velocity = {cfg.taylor_green.velocity:g} needs"
        if not (b.periodic[0] and b.periodic[1]):
            raise ConfigError(f"{need} box.periodic = [true, true, ...]: the vortex is "
                              "periodic in x and y")
        if abs(b.edges[0] - b.edges[1]) > 1e-9 * b.edges[0]:
            raise ConfigError(f"{need} a square in x-y: box.edges = {list(b.edges)}")
        cells = math.prod(round(e / cfg.fluid.dx) for e in b.edges)
        if cls._fluid_count(cfg) != cells:
            raise ConfigError(f"{need} [[fluid.blocks]] that fill the box ({cells} particles "
                              f"at fluid.dx = {cfg.fluid.dx:g}, not {cls._fluid_count(cfg)})")

    @classmethod
    def idle(cls, cfg, add):
        f, w = cfg.fluid, cfg.walls
        if f.read:
            add("fluid", ("blocks",), f"has no effect: fluid.read = {f.read!r} places the fluid; "
                "leave it out")
        for table, t in (("fluid", f), ("walls", w)):
            if not t.read:
                add(table, ("format", "frame"), f"has no effect without {table}.read; leave it out")
            elif readers.format_of(t.read, t.format) not in readers.MULTI_FRAME:
                add(table, ("frame",), "has no effect: a LAMMPS data file holds one "
                    "configuration; leave it out")
        if cfg.fluid.hydrostatic and cfg.sph.density == "summation":
            add("fluid", ("hydrostatic",), "has no effect: sph.density = \"summation\" sums "
                "the density from the positions (use sph.density = \"continuity\")")
        if cfg.integrator.dt is not None:
            add("sph", ("cfl", "viscous", "force"),
                f"has no effect: integrator.dt = {cfg.integrator.dt:g} fixes the time step "
                "(leave integrator.dt out for the adaptive one)")

    @classmethod
    def parts(cls, cfg):
        """Fluid blocks (or the fluid file's), then walls, obstacles and the files' walls,
        as :meth:`initial` makes them."""
        f, w, tank = cfg.fluid, cfg.walls, sizes.tank(cfg)
        walls = sizes.beyond(setups.wall_count, tank.lo, tank.hi, tank.periodic, w.open,
                             w.layers, f.dx) if w.layers else 0
        read = [(f"{t}.read = {path!r}", path) for t, path in (("fluid", f.read), ("walls", w.read))
                if path]
        return [("fluid", f"fluid.read = {f.read!r}" if f.read else f"fluid.dx = {f.dx:g}",
                 cls._fluid_count(cfg)),
                ("wall", f"walls.layers = {w.layers}", walls),
                ("obstacle", "walls.obstacles",
                 sum(sizes.block_count(b, f.dx) for b in w.obstacles))] + \
            [("read wall", " and ".join(k for k, _ in read), sph_files.counts(cfg)[1])] * bool(read)

    @staticmethod
    def _fluid_count(cfg):
        if cfg.fluid.read:
            return sph_files.counts(cfg)[0]
        return sum(sizes.block_count(b, cfg.fluid.dx) for b in cfg.fluid.blocks)

    @classmethod
    def packing_density(cls, cfg):
        return cfg.fluid.dx ** -3.0

    @classmethod
    def setup_bytes(cls, cfg, n):
        """Walls are cut from a lattice filling the whole outer box, the tank's inside
        too: a few fluid particles in a big tank are cheap, their walls' set-up is not."""
        w, tank = cfg.walls, sizes.tank(cfg)
        sites = setups.wall_lattice_sites(tank.lo, tank.hi, tank.periodic, w.open, w.layers,
                                          cfg.fluid.dx)
        return max(cls.setup_bytes_per_particle * n,
                   cls.wall_site_bytes * sites + 24 * cls._fluid_count(cfg))  # (+ fluid's x)

    def __init__(self, cfg):
        s = cfg.sph
        self.rho0, self.k, self.mu = s.rho0, s.k, s.mu
        self.h = s.h_over_dx * cfg.fluid.dx
        self.cutoff = self.h
        self.default_skin = 0.2 * self.h
        self.c = math.sqrt(s.k)  # dp/drho at rho0 for both equations of state
        self.tait = s.eos == "tait"
        self.clamp = s.clamp_negative
        self.pb = s.background_pressure
        self.muller = s.pressure == "muller"
        self.wendland = s.kernel == "wendland_c2"
        self.morris = s.viscosity == "morris"
        # the viscous force's mu: Morris' operator made exact on the lattice
        self.mu_pairs = (s.mu / morris_lattice_factor(s.h_over_dx, s.kernel)
                         if self.morris else s.mu)
        self.adami = cfg.walls.model == "adami"
        self.continuity = s.density == "continuity"
        self.delta = s.delta if self.continuity else 0.0
        self._advanced_to = None  # the time the integrated density has reached
        self.alpha = s.alpha
        self.correct = s.gradient_correction
        self.gravity_ramp = s.gravity_ramp
        self.gravity = np.array(s.gravity, dtype=np.float64)
        self.dt_factors = (s.cfl, s.viscous, s.force)
        self.column_width = cfg.dam_break.column_width
        self.channel = cfg.channel.flow
        self.vortex = cfg.taylor_green.velocity
        self.depth, self.inside = cfg.tank.depth, cfg.box  # ([box]: the tank's inside)
        self.dx = cfg.fluid.dx
        self.walls = cfg.walls
        # the list without the pairs of two fixed particles and the density's start values
        # (sph_fixed_pairs, at every build); this step's pairs within h and their kernel
        # factors (sph_density)
        self._nbr = np.empty(0, dtype=np.int32)
        self._nbr_owner = np.empty(0, dtype=np.int32)  # owner[j] of each pair (HaloPlan.owner)
        self._first = np.empty(0, dtype=np.int64)
        self._mixed = np.empty(0, dtype=np.int32)  # the pairs of a wall and a fluid particle
        self._mixed_first = np.empty(0, dtype=np.int64)
        self._rho_start = np.empty(0)
        self._near = np.empty(0, dtype=np.int32)
        self._near_owner = np.empty(0, dtype=np.int32)
        self._grad = np.empty(0)
        self._lap = np.empty(0)
        self._near_first = np.empty(0, dtype=np.int64)  # row i's: near_first[i]:near_end[i]
        self._near_end = np.empty(0, dtype=np.int64)
        # the threaded pair loops' per-chunk buffers, and the sums whose start is zero as
        # their chunk 0 (ChunkBuffers.outputs): the walls' S, the correction's matrices A
        # and the δ-SPH density gradient's G, ghosts' rows included
        self.buffers = ChunkBuffers()
        # their row chunks and the blocks of rows each writes (kernels/chunks.py)
        self._chunks = self._wall_chunks = (np.zeros(2, dtype=np.int64),
                                            np.ones((1, 0), dtype=np.uint8))
        self._vol = np.empty(0)  # V = m / rho and p / rho^2 per particle, ghosts included
        self._q = np.empty(0)
        self._vvol = np.empty(0)  # the viscous term's volumes: 0 for free-slip walls
        self._rho_sum = np.empty(0)  # the summed density, with the continuity equation

    def gravity_at(self, t):
        """Body force at time t: ramped up smoothly over ``gravity_ramp`` seconds
        (Adami, Hu & Adams 2012), g (sin((t/t_r - 1/2) pi) + 1) / 2, so a tank settles
        without the shock of switching gravity on at once."""
        tr = self.gravity_ramp
        if tr <= 0.0 or t >= tr:
            return self.gravity
        return self.gravity * 0.5 * (math.sin((t / tr - 0.5) * math.pi) + 1.0)

    def rebuilt(self, p, nbr, first, ghosts):
        """After every list build: the pairs of two fixed particles summed once into the
        density's start values, the others kept as this law's list (:func:`sph_fixed_pairs`)."""
        n, nt = p.n_local, p.n_total
        if len(self._nbr) < len(nbr):  # grown with the Verlet list's storage, never per step
            self._nbr = np.empty(len(nbr), dtype=nbr.dtype)
            self._nbr_owner = np.empty(len(nbr), dtype=nbr.dtype)
            if self.adami:
                self._mixed = np.empty(len(nbr), dtype=nbr.dtype)
            self._near = np.empty(len(nbr) + 1, dtype=nbr.dtype)
            self._near_owner = np.empty(len(nbr) + 1, dtype=nbr.dtype)
            self._grad = np.empty(len(nbr) + 1)
            if not self.morris:  # (Morris' viscosity reads no Laplacian)
                self._lap = np.empty(len(nbr) + 1)
        if len(self._first) < n + 1:
            self._first = np.empty(n + 1, dtype=first.dtype)
            if self.adami:
                self._mixed_first = np.empty(n + 1, dtype=np.int64)
            self._near_first = np.empty(n + 1, dtype=np.int64)
            self._near_end = np.empty(n + 1, dtype=np.int64)
        if len(self._rho_start) < nt:  # rows for the ghosts too, as the particles have
            self._rho_start = np.empty(len(p.x))
            self._vol = np.empty(len(p.x))
            self._q = np.empty(len(p.x))
            self._vvol = np.empty(len(p.x))
            if self.continuity:
                self._rho_sum = np.empty(len(p.x))
        rho_start = self._rho_start[:nt]
        self._owner = owner = ghosts.owner
        sph_fixed_pairs(p.x, p.mass, p.fixed, n, nbr, first, owner, self.h, self.wendland,
                        self._nbr, self._nbr_owner, self._first, self.adami, self._mixed,
                        self._mixed_first, rho_start)
        nchunks = numba.get_num_threads()
        bounds = row_chunks(self._first, n, nchunks)
        self._chunks = (bounds, touched_blocks(self._nbr, self._first, owner, bounds, nt))
        if self.adami:
            bounds = row_chunks(self._mixed_first, n, nchunks)
            self._wall_chunks = (bounds, touched_blocks(self._mixed, self._mixed_first, owner,
                                                        bounds, nt))

    def pair_counts(self, n, first):
        """The rows of this law's list (:meth:`rebuilt`: without the pairs of two fixed
        particles, so a wall deep in the wall layers weighs nothing but itself)."""
        return np.diff(self._first[:n + 1]).astype(np.float64)

    def compute(self, p, nbr, first, ghosts, t, dt, energy=True):
        """The SPH stage sequence, over the list of the last :meth:`rebuilt` (``nbr``,
        ``first`` are the Verlet list it was made from). A pair of a local and an
        image of this rank's own particle is in the list once (``newton``), and the pair
        loops add the image's share (rho, the correction's A, F) to its particle, at
        ``owner[j]``; a pair with another rank's particle is held by both ranks. Returns
        this rank's largest |a| and |v| (mobile particles)."""
        n, nt, owner = p.n_local, p.n_total, self._owner
        pairs = (self._near, self._near_owner, self._near_first, self._near_end, self._grad)
        lap, chunks, nchunks = self._lap, self._chunks, len(self._chunks[0]) - 1
        buffer = self.buffers.buffer
        # the density: summed, or with the continuity equation integrated (walls without
        # Adami's condition keep the summed one)
        rho_sum = self._rho_sum[:nt] if self.continuity else p.rho[:nt]
        sph_density(p.x, p.v, p.mass, n, self._nbr, self._nbr_owner, self._first, self.h,
                    self.wendland, self._rho_start, rho_sum, *pairs[:4], self._grad, lap,
                    self.continuity,
                    p.drho[:nt], *chunks, buffer("rho", nchunks, rho_sum),
                    buffer("drho", nchunks, p.drho[:nt]), laplacian=not self.morris)
        if self.continuity:
            self._advance_density(p, rho_sum, t, dt)
        sph_pressure(p.rho, n, self.rho0, self.k, self.tait, self.clamp, self.pb, p.p)
        ghosts.forward(("rho", "p"))
        gravity = self.gravity_at(t)
        if self.adami:  # the walls' pressure, density and velocity from the fluid near them
            S_buf = self.buffers.outputs("S", nchunks, (nt, SUMS))
            S = S_buf[0]
            sph_wall_sums(p.x, p.v, p.rho, p.p, p.fixed, n, owner, self._mixed,
                          self._mixed_first, self.h, self.wendland, S, *self._wall_chunks,
                          S_buf)
            sph_wall_state(S, p.fixed, p.v, n, gravity, self.rho0, self.k, self.tait,
                           self.clamp, self.pb, p.p, p.rho, p.vw)
            ghosts.forward(("rho", "p", "vw"))
        sph_volumes(p.mass, p.rho, p.p, p.slip, nt, self._vol, self._q, self._vvol)
        if self.correct or self.delta > 0.0:
            A_buf = self.buffers.outputs("A", nchunks, (nt, 6))
            A = A_buf[0]
            sph_correction_sums(p.x, self._vol, n, *pairs, A, *chunks, A_buf)
            if self.delta > 0.0:
                G_buf = self.buffers.outputs("G", nchunks, (nt, 3))
                G = G_buf[0]
                sph_density_gradient_sums(p.x, self._vol, p.rho, n, *pairs, G, *chunks, G_buf)
            sph_correction_inverse(A, p.fixed, n, p.L)
            if self.delta > 0.0:
                sph_renormalized_gradient(p.L, G, n, p.grad_rho)
            ghosts.forward(("L",) * self.correct + ("grad_rho",) * (self.delta > 0.0))
        # (without free-slip walls the viscous volumes are the volumes)
        vvol = self._vvol if self.walls.free_slip else self._vol
        sph_forces(p.x, p.v, p.vw if self.adami else p.v, p.mass, p.rho, p.p, self._vol,
                   self._q, vvol, p.fixed, n, *pairs, lap, self.h, self.mu_pairs, self.morris,
                   gravity, self.muller, self.alpha, self.c, self.correct, p.L, p.f[:nt],
                   self.delta, p.grad_rho, p.ddelta[:nt], self.adami, *chunks,
                   buffer("f", nchunks, p.f[:nt]),
                   buffer("ddelta", nchunks, p.ddelta[:nt]))
        amax, vmax = sph_speeds(p.f, p.v, p.mass, p.fixed, n)
        return ForceResult(maxima={"amax": amax, "vmax": vmax})

    def _advance_density(self, p, rho_sum, t, dt):
        """The continuity equation's step, rho(t) = rho(t - dt) + dt (d rho/dt + D), once
        per step: at the first force computation at a new time, with this step's positions
        and velocities, so that the velocity kick and the density step pair as a symplectic
        Euler step does (with the rate of the step's start it grows every acoustic mode:
        a tank at rest at cfl = 0.25 reached 0.2 m/s in 0.3 s). D, the δ-SPH diffusion,
        is the last force computation's. The set-up's and a checkpoint's force
        computations are at a time already reached and leave rho as it is. Walls without
        Adami's condition take the summed density."""
        n = p.n_local
        if not self.adami:
            walls = p.fixed[:n] != 0
            p.rho[:n][walls] = rho_sum[:n][walls]
        if self._advanced_to is not None and t > self._advanced_to:
            sph_density_step(p.rho, p.drho, p.ddelta, p.fixed, n, dt, self.delta > 0.0)
        self._advanced_to = t

    def time_step(self, maxima):
        return time_step(self.h, self.c, self.mu, self.rho0, maxima["amax"], maxima["vmax"],
                         *self.dt_factors)

    # ---------------------------------------------------------------- set-up
    def initial(self, cfg):
        """Fluid blocks or the fluid file's particles, then wall layers, obstacles and the
        files' wall particles (:mod:`dd_sph.models.sph_files`); ids: fluid first (block or
        file order), then walls in that order."""
        f, w, b = cfg.fluid, cfg.walls, cfg.box
        tank = Box.from_edges(b.edges, b.origin, b.periodic)
        if w.layers:
            layers, lo, hi = setups.wall_layers(tank.lo, tank.hi, tank.periodic, w.open,
                                                w.layers, f.dx)
        else:  # (the walls are read)
            layers, lo, hi = np.zeros((0, 3)), tank.lo.copy(), tank.hi.copy()
        if w.layers and w.layers * f.dx < self.h * (1 - 1e-12):
            raise UserError(f"walls.layers = {w.layers} of spacing {f.dx:g} are thinner than the "
                            f"support h = {self.h:g}: use at least "
                            f"{int(np.ceil(self.h / f.dx - 1e-9))} layers")
        outer = Box(lo, hi, tank.periodic)
        parts = [sph_files.Part(layers, "wall layer")]
        parts += [sph_files.Part(setups.cubic_block(o.lo, o.hi, f.dx), f"walls.obstacles[{k}]")
                  for k, o in enumerate(w.obstacles)]
        fluid_v = None
        if f.read:
            read, fluid_v, read_walls = sph_files.fluid_file(cfg, tank, outer)
            fluid = read.x
            parts = [read] + parts + [read_walls] * (read_walls is not None)
        else:
            blocks = [setups.cubic_block(blk.lo, blk.hi, f.dx) for blk in f.blocks]
            fluid = np.vstack(blocks)
            setups.check_inside(fluid, tank.lo, tank.hi)
            setups.check_outside_blocks(fluid, w.obstacles, "fluid")
            parts = [sph_files.Part(fluid, "fluid")] + parts
        if w.read:
            parts.append(sph_files.walls_file(cfg, outer))
        if f.read or w.read:
            sph_files.check_overlaps(parts, f.dx)
        walls = np.vstack([part.x for part in parts[1:]])
        closed = [face for face in self.walled(tank) if not tank.periodic["xyz".index(face[0])]]
        if not len(walls) and closed:
            raise UserError(f"walls.layers = 0 and the files give no wall particles: nothing "
                            f"closes the faces {', '.join(closed)} (give walls.read, wall "
                            "particles in fluid.read, or walls.layers)")
        x = np.vstack([fluid, walls])
        fixed = np.r_[np.zeros(len(fluid), np.int8), np.ones(len(walls), np.int8)]
        mass = np.full(len(x), lattice_mass(cfg.sph.rho0, f.dx, self.h, cfg.sph.kernel))
        self.n_fluid = len(fluid)
        v, p = np.zeros_like(x), np.zeros(len(x))
        if fluid_v is not None:
            if self.vortex > 0.0:
                raise UserError(f"taylor_green.velocity = {self.vortex:g} sets the fluid's "
                                f"velocities, but {f.read} gives them too: leave one out")
            v[:len(fluid)] = fluid_v
        if self.vortex > 0.0:  # the density that carries the vortex's pressure
            v, p = initial_field(x, b.origin, b.edges[0], self.vortex, self.rho0)
        if f.hydrostatic and f.read:
            p[:len(fluid)] = sph_files.hydrostatic_pressure(fluid, self.gravity, self.rho0, f.dx)
        elif f.hydrostatic:
            p[:len(fluid)] = hydrostatic_pressure(blocks, f.blocks, self.gravity, self.rho0)
        rho = equation_of_state_density(p, self.rho0, self.k, self.tait)
        rho[len(fluid):] = self.rho0
        return Initial(Box(lo, hi, tank.periodic), tank, x, v, mass,
                       fixed.astype(np.int32),  # species: 0 fluid, 1 wall
                       {"fixed": fixed, "rho": rho})

    def start(self, sim, restarted):
        """The walls' prescribed velocities and free-slip flags, from the job file."""
        set_wall_motion(sim.p, sim.p.n_local, sim.interior, self.walls)

    def integrator(self, cfg, comm):
        return SymplecticEuler("fixed", adaptive=cfg.integrator.dt is None)

    # ---------------------------------------------------------------- observables
    def observe(self, sim):
        """Total kinetic and gravitational energy (J, from the tank's lower corner), mean
        and largest pressure (Pa) and largest density (kg m-3, and over rho0) of the
        fluid, the surge front (m: the farthest fluid particle's edge from the tank's x-
        wall), the time step. A fluid has no temperature: it is left out."""
        p, n = sim.p, sim.p.n_local
        mobile = p.fixed[:n] == 0
        xmax = p.x[:n, 0][mobile].max(initial=-np.inf)
        local = np.array([xmax, p.rho[:n][mobile].max(initial=0.0),
                          p.p[:n][mobile].max(initial=0.0)])
        xmax, rho_max, p_max = sim.comm.max_array(local)
        pe_local = gravitational_energy(p.mass[:n][mobile], p.x[:n][mobile], self.gravity,
                                        sim.interior)
        moving = np.ascontiguousarray(p.v[:n][mobile])  # (the walls' motion is prescribed)
        ke_local = kinetic_energy(moving, p.mass[:n][mobile], len(moving))
        ke, pe, psum = sim.comm.sum_array(np.array([ke_local, pe_local,
                                                    float(p.p[:n][mobile].sum())]))
        return {"dt": sim.dt, "ke": ke, "pe": pe, "etotal": ke + pe,
                "p_mean": psum / max(self.n_fluid, 1),
                "front": xmax + 0.5 * self.dx - sim.interior.lo[0],
                "rho_max": rho_max / self.rho0, "density_max": rho_max, "p_max": p_max}

    def end_of_run(self, out, folder, rows):
        """The surge front against Martin & Moyce (1952), with ``dam_break.column_width``;
        a channel flow's profiles against Morris et al. (1997), with ``channel.flow``; a
        tank's frames against hydrostatics, with ``tank.depth``; a Taylor–Green vortex's
        energy decay, with ``taylor_green.velocity``."""
        if self.channel != "none" and folder is not None:
            from ..channel import report_channel
            drive = self.gravity[0] if self.channel == "poiseuille" else self.walls.moving[0].velocity[0]
            report_channel(out, folder, self.channel, drive, self.mu / self.rho0,
                           self.inside.edges[1], self.inside.origin[1], self.dx)
        if self.depth > 0.0 and folder is not None:
            from ..tank import report_tank
            report_tank(out, folder, self.depth, self.rho0, self.gravity, self.inside.origin,
                        self.dx)
        if self.vortex > 0.0:
            from ..taylor_green import report_decay
            t, ke = rows("time", "ke")
            report_decay(out, folder, t, ke, self.mu / self.rho0, self.inside.edges[0])
        if self.column_width > 0:
            from ..dam_break import report_front
            t, x = rows("time", "front")
            report_front(out, folder, t, x, self.column_width,
                         float(np.linalg.norm(self.gravity)))

    # ---------------------------------------------------------------- escapes
    def walled(self, interior):
        return tuple(face for face in FACES if face not in self.walls.open)

    def mobile(self, p, n):
        return p.fixed[:n] == 0

    def escaped(self, p, n, interior):
        """A fluid particle through a wall, out of an open face or into an obstacle."""
        x, mobile = p.x[:n], self.mobile(p, n)
        for k, b in enumerate(self.walls.obstacles):
            inside = np.flatnonzero(mobile & np.all((x > b.lo) & (x < b.hi), axis=1))
            if len(inside):
                return (int(p.id[inside[0]]), x[inside[0]].tolist(), f"entered obstacle {k}")
        return super().escaped(p, n, interior)
