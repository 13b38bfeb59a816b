"""The cost of a user pair potential against the built-in ``[lj]``: the in.lj melt (fcc at
rho* = 0.8442, T* = 1.44, r_c = 2.5) with Lennard-Jones as ``[lj]``, as a Numba-compiled
Python function (``[pair]``) and as a LAMMPS table (``[table]``, linear, N = 1000),
one rank, one thread. Each repeat runs the three in turn (alternated, so the host's
drifts hit all three alike); the table gives the median seconds per run and the ratios
to ``[lj]`` with their spread.

    python benchmarks/user_potentials.py [--cells 10] [--steps 200] [--repeats 5]
"""
import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dd_sph import config
from dd_sph.simulation import Simulation

LAW = '''
def lj(r2, p):
    s6 = (p[1] * p[1] / r2) ** 3
    return 4.0 * p[0] * s6 * (s6 - 1.0), 24.0 * p[0] * s6 * (2.0 * s6 - 1.0) / r2
'''
RLO, RC = 0.8, 2.5


def write_files(folder):
    law = folder / "law.py"
    law.write_text(LAW)
    r = np.linspace(RLO, RC, 2000)
    inv6 = r ** -6
    e, f = 4.0 * (inv6 * inv6 - inv6), 24.0 * inv6 * (2.0 * inv6 - 1.0) / r
    lines = ["# Lennard-Jones, epsilon = sigma = 1", "", "LJ", f"N {len(r)} R {RLO} {RC}", ""]
    lines += [f"{k + 1} {r[k]:.17g} {e[k]:.17g} {f[k]:.17g}" for k in range(len(r))]
    table = folder / "lj.table"
    table.write_text("\n".join(lines) + "\n")
    return str(law), str(table)


def configs(cells, law, table):
    base = {"system": {"lattice": "fcc", "density": 0.8442, "cells": [cells] * 3,
                       "temperature": 1.44, "seed": 87287},
            "neighbor": {"skin": 0.3}, "integrator": {"dt": 0.005},
            "run": {"thermo_every": 0, "threads": 1}}
    pair = {"types": [0, 0]}
    return {"lj": {**base, "lj": {"pairs": [{**pair, "epsilon": 1.0, "sigma": 1.0, "cutoff": RC}]}},
            "pair": {**base, "pair": {"function": f"{law}:lj",
                                      "pairs": [{**pair, "params": [1.0, 1.0], "cutoff": RC}]}},
            "table": {**base, "table": {"style": "linear", "n": 1000,
                                        "pairs": [{**pair, "file": table, "keyword": "LJ"}]}}}


def timed(raw, steps):
    sim = Simulation(config.from_dict(raw), out=None)
    sim.run(5)  # (compiles, or loads from the cache, everything a step calls)
    t = time.perf_counter()
    sim.run(steps)
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=10)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = configs(args.cells, *write_files(Path(tmp)))
        times = {k: [] for k in runs}
        for _ in range(args.repeats):
            for k, raw in runs.items():
                times[k].append(timed(raw, args.steps))
    n = 4 * args.cells ** 3
    print(f"{n} atoms, {args.steps} steps, 1 rank, 1 thread, {args.repeats} alternated repeats")
    print(f"{'law':>6} {'median s':>9} {'/ [lj]':>7} {'spread of the ratio':>22}")
    for k, ts in times.items():
        ratios = [a / b for a, b in zip(ts, times["lj"])]
        print(f"{k:>6} {statistics.median(ts):9.3f} {statistics.median(ratios):7.3f} "
              f"{min(ratios):10.3f} .. {max(ratios):.3f}")


if __name__ == "__main__":
    main()
