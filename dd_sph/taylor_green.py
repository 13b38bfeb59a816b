"""The Taylor–Green vortex (Taylor & Green 1937), the decaying periodic solution of the
Navier–Stokes equations in a square of side L, k = 2π / L:

    u =  U sin(kx) cos(ky) e^(-2 nu k^2 t)
    v = -U cos(kx) sin(ky) e^(-2 nu k^2 t)
    p =  rho0 U^2 / 4 (cos 2kx + cos 2ky) e^(-4 nu k^2 t)

so that the kinetic energy decays as e^(-4 nu k^2 t): at the rate 2 nu |k|^2 of the
wave vector (k, k). ``decay_rate`` fits the run's kinetic energy with a straight line
in log KE against t (least squares), as SPH codes validate it (Adami, Hu & Adams 2013;
PySPH's ``taylor_green`` example).
"""
from pathlib import Path

import numpy as np

from .errors import output_error


def initial_field(x, origin, L, U, rho0):
    """The velocities and pressures of the vortex at t = 0 at positions ``x``."""
    k = 2.0 * np.pi / L
    a, b = k * (x[:, 0] - origin[0]), k * (x[:, 1] - origin[1])
    v = np.zeros_like(x)
    v[:, 0] = U * np.sin(a) * np.cos(b)
    v[:, 1] = -U * np.cos(a) * np.sin(b)
    p = 0.25 * rho0 * U * U * (np.cos(2.0 * a) + np.cos(2.0 * b))
    return v, p


def exact_rate(nu, L):
    """The kinetic energy's decay rate 4 nu k^2 = 2 nu |k|^2, k = 2 pi / L."""
    return 4.0 * nu * (2.0 * np.pi / L) ** 2


def decay_rate(times, ke):
    """-d ln KE / dt of a least-squares line through the run's (t, ln KE)."""
    t, e = np.asarray(times, float), np.asarray(ke, float)
    return float(-np.polyfit(t, np.log(e), 1)[0])


def report_decay(out, folder, times, ke, nu, L):
    """The kinetic energy's decay against the exact one: printed to ``out`` and, with a
    ``folder``, decay.csv there (t, ke, ke_exact). Returns (rate, exact rate); the rate
    is NaN, and said so, where the energy is not positive and finite or the run has
    fewer than two rows."""
    t, e = np.asarray(times, float), np.asarray(ke, float)
    bad = np.flatnonzero(~(np.isfinite(e) & (e > 0)))
    fits = len(t) > 1 and len(bad) == 0 and t[-1] > t[0]
    rate, exact = decay_rate(t, e) if fits else float("nan"), exact_rate(nu, L)
    if folder is not None and len(t):
        path = Path(folder) / "decay.csv"
        try:
            np.savetxt(path, np.column_stack([t, e, e[0] * np.exp(-exact * (t - t[0]))]),
                       delimiter=",", header="t,ke,ke_exact", comments="")
        except OSError as err:
            raise output_error(path, err) from None
    if out and not fits:
        why = (f"the kinetic energy is {e[bad[0]]:g} at t = {t[bad[0]]:g} s" if len(bad)
               else "the run has fewer than two thermo rows")
        print(f"Taylor-Green vortex: no decay rate: {why}", file=out)
    elif out:
        print(f"Taylor-Green vortex: kinetic energy decay rate {rate:.6g} 1/s against "
              f"4 nu k^2 = {exact:.6g} 1/s ({100 * (rate / exact - 1):+.2f} %) over "
              f"t = {t[0]:.4g} to {t[-1]:.4g} s", file=out)
        if folder is not None:
            print(f"wrote {folder}/decay.csv", file=out)
    if out:
        out.flush()
    return rate, exact
