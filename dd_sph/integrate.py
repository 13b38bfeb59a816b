"""Time integration: velocity Verlet and the Bussi-Donadio-Parrinello thermostat.

Velocity Verlet (Swope et al. 1982), split around the force computation:

    v(t + dt/2) = v(t) + dt/2 F(t)/m ;  x(t + dt) = x(t) + dt v(t + dt/2)   (verlet_first_half)
    v(t + dt)   = v(t + dt/2) + dt/2 F(t + dt)/m                             (half_kick)

is exact to second order only for forces of the positions alone (Allen & Tildesley
2017, sec. 3.2). A dashpot needs v(t + dt) to compute F(t + dt), so granular steps
give the forces the predicted velocity (verlet_first_half with ``predict``)

    vt(t + dt)  = v(t + dt/2) + dt/2 F(t)/m = v(t) + dt F(t)/m,

an O(dt^2) estimate, and F(t + dt) = F(x(t + dt), vt(t + dt)) is then O(dt^2) off,
which the last half-kick multiplies by dt/2: the step stays O(dt^3) locally and the
scheme second order overall. Plain velocity Verlet hands the dashpots the half-step
velocity v(t + dt/2), which is O(dt) off, and is first order in the damping;
tests/test_granular.py measures the error of both against the analytic collisions.

The first half updates each particle's v, x (and vt) in one pass, and makes the step's
scan in it (the finite forces and positions and the displacement since the list build,
dd_sph/checks.py); every component is the same arithmetic as in separate loops, so the
results are the same to the bit.
"""
import math

import numpy as np
from numba import njit, prange

from .kernels.loops import pick, serial_and_threaded


def _first_half(x, v, vt, f, mass, x0, n, dt, predict):
    bad_f = n
    bad_x = n
    most = 0.0
    for i in prange(n):
        s = 0.5 * dt / mass[i]
        finite_f = True
        finite_x = True
        d2 = 0.0
        for d in range(3):
            fd = f[i, d]
            vd = v[i, d] + s * fd
            xd = x[i, d] + dt * vd
            v[i, d] = vd
            x[i, d] = xd
            if predict:
                vt[i, d] = vd + s * fd
            finite_f = finite_f and np.isfinite(fd)
            finite_x = finite_x and np.isfinite(xd)
            d2 += (xd - x0[i, d]) ** 2
        if not finite_f:
            bad_f = min(bad_f, i)
        if not finite_x:
            bad_x = min(bad_x, i)
        most = max(most, d2)
    return bad_f, bad_x, most


def _kick(v, f, mass, n, dt):
    for i in prange(n):
        s = 0.5 * dt / mass[i]
        for d in range(3):
            v[i, d] += s * f[i, d]


def _euler(x, v, f, mass, fixed, x0, n, dt):
    bad_f = n
    bad_x = n
    most = 0.0
    for i in prange(n):
        s = dt / mass[i]
        moves = not fixed[i]
        finite_f = True
        finite_x = True
        d2 = 0.0
        for d in range(3):
            fd = f[i, d]
            xd = x[i, d]
            if moves:
                vd = v[i, d] + s * fd
                xd = xd + dt * vd
                v[i, d] = vd
                x[i, d] = xd
            finite_f = finite_f and np.isfinite(fd)
            finite_x = finite_x and np.isfinite(xd)
            d2 += (xd - x0[i, d]) ** 2
        if not finite_f:
            bad_f = min(bad_f, i)
        if not finite_x:
            bad_x = min(bad_x, i)
        most = max(most, d2)
    return bad_f, bad_x, most


_FIRST_HALF, _KICK, _EULER = (serial_and_threaded(k) for k in (_first_half, _kick, _euler))
# the serial kernels, which the compiled multi-step loops of small systems call
# (``Model.fused_steps``): the rows below ``THREADED_ROWS`` that a step runs them on
first_half_rows, kick_rows = _FIRST_HALF[0], _KICK[0]


def scan_of(found, n):
    """The step's scan from a first half's ``(first bad force row, first bad position
    row, largest squared displacement)``, ``n`` meaning none: -1 where there is none."""
    bad_f, bad_x, most = found
    return (bad_f if bad_f < n else -1), (bad_x if bad_x < n else -1), most


def verlet_first_half(x, v, vt, f, mass, x0, n, dt, predict):
    """The first half of a velocity Verlet step for the first ``n`` particles, in one
    pass: ``v += dt/2 f / m`` (half-kick), ``x += dt v`` (drift) and, with ``predict``,
    ``vt = v + dt/2 f / m`` (the predicted velocity; ``vt`` is not touched without it).

    The same pass makes the step's scan (dd_sph/checks.py) and returns it: ``(the first
    row with a non-finite force f, the first with a non-finite new position, the largest
    squared displacement |x - x0|^2 since the positions x0)``, -1 where there is no such
    row (a max and two min reductions: nothing is allocated per step)."""
    return scan_of(pick(_FIRST_HALF, n)(x, v, vt, f, mass, x0, n, dt, predict), n)


def half_kick(v, f, mass, n, dt):
    """``v += dt/2 * f / m`` for the first ``n`` particles."""
    pick(_KICK, n)(v, f, mass, n, dt)


def euler_step(x, v, f, mass, fixed, x0, n, dt):
    """Symplectic Euler: ``v += dt f / m`` then ``x += dt v``, skipping fixed particles;
    returns the step's scan of every row as :func:`verlet_first_half` does."""
    return scan_of(pick(_EULER, n)(x, v, f, mass, fixed, x0, n, dt), n)


@njit(parallel=True, cache=True, error_model="numpy")
def kinetic_energy(v, mass, n):
    """``sum_i m_i |v_i|^2 / 2`` over the first ``n`` particles."""
    ke = 0.0
    for i in prange(n):
        ke += 0.5 * mass[i] * (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
    return ke


@njit(parallel=True, cache=True, error_model="numpy")
def momentum(v, mass, n):
    """``sum_i m_i v_i`` over the first ``n`` particles (no n x 3 temporary)."""
    px = 0.0
    py = 0.0
    pz = 0.0
    for i in prange(n):
        px += mass[i] * v[i, 0]
        py += mass[i] * v[i, 1]
        pz += mass[i] * v[i, 2]
    return np.array([px, py, pz])


class BussiThermostat:
    """Canonical sampling through velocity rescaling (Bussi, Donadio, Parrinello,
    J. Chem. Phys. 126, 014101 (2007), eq. (A7)).

    Each step the kinetic energy K is replaced by

        K' = K + (1 - c)(K_t (R_1^2 + S) / N_f - K) + 2 R_1 sqrt(c (1 - c) K K_t / N_f),

    ``c = exp(-dt / tau)``, ``K_t = N_f T / 2``, ``R_1`` standard normal and ``S``
    chi-squared with ``N_f - 1`` degrees of freedom; velocities are scaled by
    ``alpha = sqrt(K'/K)`` with the sign of ``R_1 + sqrt(c N_f K / ((1 - c) K_t))``.
    Every rank holds the same generator state, so every rank draws the same alpha.
    """

    def __init__(self, temperature, tau, seed):
        self.temperature = temperature
        self.tau = tau
        self.rng = np.random.default_rng(seed)

    def scale(self, ke, ndof, dt):
        """The factor alpha for kinetic energy ``ke`` of ``ndof`` degrees of freedom."""
        if ke <= 0.0 or ndof < 1:
            return 1.0
        c = math.exp(-dt / self.tau)
        if c >= 1.0:  # tau so long that the thermostat does nothing within a step
            return 1.0
        kt = 0.5 * ndof * self.temperature
        r1 = self.rng.standard_normal()
        s = self.rng.chisquare(ndof - 1) if ndof > 1 else 0.0
        alpha2 = (c + (1.0 - c) * (s + r1 * r1) * kt / (ndof * ke)
                  + 2.0 * r1 * math.sqrt(c * (1.0 - c) * kt / (ndof * ke)))
        sign = -1.0 if r1 + math.sqrt(c * ndof * ke / ((1.0 - c) * kt)) < 0.0 else 1.0
        return sign * math.sqrt(alpha2)
