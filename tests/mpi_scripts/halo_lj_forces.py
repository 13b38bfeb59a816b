"""Lennard-Jones forces of a small periodic system, on however many ranks mpiexec gives,
against a numpy brute force over all pairs (minimum image) of the same positions.

usage: halo_lj_forces.py OUT.json
Checked at set-up (ghosts just built) and after each of a few steps (ghosts refreshed by
the halo's forward, or rebuilt); rank 0 writes the largest force error of each check, the
steps at which the ghosts were last built, and the number of pairs across the periodic
faces.
"""
import json
import sys

import numpy as np

from dd_sph import config
from dd_sph.simulation import Simulation

RC = 2.5
TABLES = {"system": {"lattice": "fcc", "density": 0.8442, "cells": [7, 4, 4],
                     "temperature": 0.3, "seed": 4},
          "lj": {"pairs": [{"types": [0, 0], "cutoff": RC}]},
          "neighbor": {"skin": 0.3}, "run": {"thermo_every": 0, "threads": 1}}


def brute_forces(x, edges):
    """F_i = sum_j 24 (2 r^-12 - r^-6) / r^2 (x_i - x_j) over j with r < RC (minimum image)."""
    d = x[:, None, :] - x[None, :, :]
    d -= np.round(d / edges) * edges
    r2 = (d ** 2).sum(-1)
    np.fill_diagonal(r2, np.inf)
    inv6 = np.where(r2 < RC * RC, r2 ** -3, 0.0)
    across = int(np.count_nonzero((r2 < RC * RC)
                                  & (np.abs(x[:, None, :] - x[None, :, :]) > edges / 2).any(-1)))
    return ((24.0 * (2.0 * inv6 * inv6 - inv6) / r2)[..., None] * d).sum(1), across // 2


def main(out):
    sim = Simulation(config.from_dict(TABLES), out=None)
    sim.setup()
    report = {"errors": [], "built": [], "steps": [], "across": 0, "fmax": 0.0}

    def check():
        g = sim.gather()
        if sim.comm.rank == 0:
            f, across = brute_forces(g["x"], sim.box.edges)
            report["errors"].append(float(np.abs(g["f"] - f).max()))
            report["fmax"] = max(report["fmax"], float(np.abs(f).max()))
            report["across"] = max(report["across"], across)
            report["built"].append(sim.neighbors.built_step)
            report["steps"].append(sim.step)

    check()
    for _ in range(4):
        sim.run(2)
        check()
    if sim.comm.rank == 0:
        report["ranks"] = sim.comm.size
        json.dump(report, open(out, "w"))


if __name__ == "__main__":
    main(sys.argv[1])
