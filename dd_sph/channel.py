"""Flow between two plates at y = 0 and y = L along a periodic x, from rest, against the
series solutions of Morris, Fox & Zhu (1997), eqs. (21) and (22):

    Poiseuille (body force F along x, both plates at rest)
        u(y, t) = F / (2 nu) y (L - y)
                  - sum_{n >= 0} 4 F L^2 / (nu pi^3 (2n+1)^3) sin((2n+1) pi y / L)
                    exp(-(2n+1)^2 pi^2 nu t / L^2)
    Couette (the plate at y = L moving at U from t = 0)
        u(y, t) = U y / L + sum_{n >= 1} 2 U / (n pi) (-1)^n sin(n pi y / L)
                  exp(-n^2 pi^2 nu t / L^2)

The run's profile is the mean x velocity of each lattice layer of fluid (the particles
of a laminar channel flow stay in their layer), compared at each trajectory frame; the
error is the largest deviation over the layers in units of the steady maximum
(F L^2 / (8 nu), or U).
"""
from pathlib import Path

import numpy as np

FLOWS = ("poiseuille", "couette")


def poiseuille(y, t, F, nu, L, terms=200):
    if t <= 0:  # at rest (where the truncated series oscillates about zero)
        return np.zeros_like(y)
    u = F / (2.0 * nu) * y * (L - y)
    for n in range(terms):
        m = 2 * n + 1
        u = u - (4.0 * F * L * L / (nu * np.pi ** 3 * m ** 3) * np.sin(m * np.pi * y / L)
                 * np.exp(-m * m * np.pi ** 2 * nu * t / (L * L)))
    return u


def couette(y, t, U, nu, L, terms=400):
    if t <= 0:
        return np.zeros_like(y)
    u = U * y / L
    for n in range(1, terms):
        u = u + (2.0 * U / (n * np.pi) * (-1) ** n * np.sin(n * np.pi * y / L)
                 * np.exp(-n * n * np.pi ** 2 * nu * t / (L * L)))
    return u


def steady_maximum(flow, drive, nu, L):
    """F L^2 / (8 nu) for Poiseuille, U for Couette: the unit of the errors."""
    return drive * L * L / (8.0 * nu) if flow == "poiseuille" else drive


def exact(flow, y, t, drive, nu, L):
    return (poiseuille if flow == "poiseuille" else couette)(y, t, drive, nu, L)


def layer_profile(y, u, dx):
    """The layers' heights (k + 1/2) dx and mean velocities of a lattice's fluid."""
    layer = np.round(y / dx - 0.5).astype(np.int64)
    count = np.bincount(layer)
    full = count > 0
    mean = np.bincount(layer, u)[full] / count[full]
    return (np.flatnonzero(full) + 0.5) * dx, mean


def compare(flow, y, u, t, drive, nu, L, dx):
    """``(heights, simulated, exact, error, centre)``: the layer profile against the series
    at time ``t``, its largest deviation over the steady maximum, and the simulated over
    the exact velocity of the middle layers (Poiseuille) or the top one (Couette)."""
    yc, um = layer_profile(y, u, dx)
    ue = exact(flow, yc, t, drive, nu, L)
    err = float(np.abs(um - ue).max() / steady_maximum(flow, drive, nu, L))
    mid = slice(len(um) // 2 - 1, len(um) // 2 + 1) if flow == "poiseuille" else slice(-1, None)
    return yc, um, ue, err, float(um[mid].mean() / ue[mid].mean()) if t > 0 else 1.0


def report_channel(out, folder, flow, drive, nu, L, y0, dx):
    """Every trajectory frame of ``folder`` against the series: profile.csv there (time,
    y, u, u_exact) and, printed to ``out``, the error and centre ratio of up to ten
    frames (the last among them). ``y0`` is the lower plate's height."""
    from .plot import Trajectory

    traj = Trajectory(folder)
    rows, table = [], []
    for k, t in enumerate(traj.times):
        frame = traj.frame(k)
        fluid = frame["species"] == 0
        y = frame["position"][fluid, 1] - y0
        yc, um, ue, err, centre = compare(flow, y, frame["velocity"][fluid, 0], t, drive, nu,
                                          L, dx)
        rows += [(t, a, b, c) for a, b, c in zip(yc, um, ue)]
        table.append((t, err, centre))
    np.savetxt(Path(folder) / "profile.csv", np.array(rows), delimiter=",",
               header="t,y,u,u_exact", comments="")
    if out:
        where = "centre line" if flow == "poiseuille" else "top layer"
        print(f"{flow.capitalize()} flow against Morris et al. (1997):  t   max error / u_max   "
              f"{where} / exact", file=out)
        pick = np.unique(np.r_[np.linspace(0, len(table) - 1, min(len(table), 10)).round(),
                               len(table) - 1]).astype(int)
        for t, err, centre in (table[k] for k in pick):
            print(f"{'':44}{t:8.4g}   {100 * err:6.2f} %   {centre:.4f}", file=out)
        print(f"wrote {folder}/profile.csv", file=out)
        out.flush()
    return table
