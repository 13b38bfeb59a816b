"""A fluid at rest in a tank against hydrostatics: at depth d below the free surface the
pressure is rho0 g d, and nothing moves.

For every trajectory frame: the fluid's rms and largest speed in units of sqrt(g H)
(H the fluid's depth), the lowest fluid particle's height above the floor (a particle
in the wall would be below zero), and the mean pressure of the bottom layer (heights
below dx) over rho0 g (H_s - y), H_s the free surface: the mean height of the highest
5 % of the fluid plus dx / 2.
"""
from pathlib import Path

import numpy as np

from .errors import output_error

COLUMNS = "t,rms_speed,max_speed,min_height,bottom_pressure"


def frame_row(t, y, v, p, depth, rho0, g, dx):
    """(t, rms |v| / sqrt(g H), max |v| / sqrt(g H), min y, p_bottom / (rho0 g (H_s - y)))
    of one frame: heights ``y`` above the floor, velocities ``v``, pressures ``p``."""
    speed = np.sqrt((v * v).sum(1)) / np.sqrt(g * depth)
    surface = np.sort(y)[-max(len(y) // 20, 1):].mean() + 0.5 * dx
    bottom = y < dx
    ratio = float(p[bottom].mean() / (rho0 * g * (surface - y[bottom])).mean()) if bottom.any() else np.nan
    return (t, float(np.sqrt((speed ** 2).mean())), float(speed.max()), float(y.min()), ratio)


def report_tank(out, folder, depth, rho0, gravity, origin, dx):
    """Every trajectory frame of ``folder`` against hydrostatics: tank.csv there and, printed
    to ``out``, up to ten frames (the last among them). ``gravity`` points along minus
    one axis; the tank's inner face across it, its floor, is at the box ``origin``'s
    coordinate along it."""
    from .plot import Trajectory

    g = float(np.linalg.norm(gravity))
    axis = int(np.argmax(np.abs(gravity)))
    floor = origin[axis]
    traj = Trajectory(folder)
    rows = []
    for k, t in enumerate(traj.times):
        frame = traj.frame(k)
        fluid = frame["species"] == 0
        rows.append(frame_row(t, frame["position"][fluid, axis] - floor, frame["velocity"][fluid],
                              frame["pressure"][fluid], depth, rho0, g, dx))
    path = Path(folder) / "tank.csv"
    try:
        np.savetxt(path, np.array(rows), delimiter=",", header=COLUMNS, comments="")
    except OSError as e:
        raise output_error(path, e) from None
    if out:
        print("Fluid at rest against hydrostatics:   t   rms speed   max speed / sqrt(g H)   "
              "lowest particle / dx   bottom p / (rho0 g d)", file=out)
        pick = np.unique(np.r_[np.linspace(0, len(rows) - 1, min(len(rows), 10)).round(),
                               len(rows) - 1]).astype(int)
        for t, rms, top, low, ratio in (rows[k] for k in pick):
            print(f"{'':36}{t:7.4g}   {rms:9.2e}   {top:9.2e}   {low / dx:9.3f}   {ratio:9.4f}",
                  file=out)
        print(f"wrote {folder}/tank.csv", file=out)
        out.flush()
    return rows
