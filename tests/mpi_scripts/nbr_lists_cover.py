"""After every step of a run, the Verlet lists of all ranks against a brute force.

usage: nbr_lists_cover.py SPEC.json STEPS OUT.json
SPEC: {"job": a job file or null, "set": [overrides], "tables": {...}} (tables are used
when there is no job file). Rank 0 writes OUT.json: the report of :func:`run`.

Checked at set-up and after the neighbour stage of every step (the positions the forces
of that step see), by particle id over all ranks:
- every pair closer than the interaction range (``law.cutoff``), minimum image along the
  periodic axes, is in a list: each direction in the row of its particle (or as a local
  pair j > i, which serves both), or, for a ``newton`` law (SPH), in either row (a pair
  with a periodic image of the rank's own particle once, one across ranks in both);
- no particle has moved more than skin/2 since the last build (positions recorded at
  every build, in double precision), the condition that makes the list exact.
"""
import json
import sys

import numpy as np

from dd_sph import config
from dd_sph.simulation import Simulation


def listed_pairs(sim):
    """(from, to) ids of every pair this rank's list serves (local pairs both ways)."""
    p, n = sim.p, sim.p.n_local
    first = sim.neighbors.first[:n + 1].astype(np.int64)
    rows = np.repeat(np.arange(n), np.diff(first))
    cols = sim.neighbors.nbr[:first[n]].astype(np.int64)
    a, b = p.id[rows].astype(np.int64), p.id[cols].astype(np.int64)
    local = cols < n
    return np.concatenate([a, b[local]]), np.concatenate([b, a[local]])


def minimum_image(d, box):
    per = np.array(box.periodic)
    d[..., per] -= np.round(d[..., per] / box.edges[per]) * box.edges[per]
    return d


def brute_pairs(x, box, r):
    """Directed (i, j), i != j, with minimum-image |x_i - x_j| < r (rows in chunks)."""
    out_i, out_j = [], []
    for i0 in range(0, len(x), 512):
        d = minimum_image(x[i0:i0 + 512, None, :] - x[None, :, :], box)
        i, j = np.nonzero((d ** 2).sum(-1) < r * r)
        keep = (i + i0) != j
        out_i.append(i[keep] + i0)
        out_j.append(j[keep])
    return np.concatenate(out_i), np.concatenate(out_j)


class Checker:
    def __init__(self, sim):
        self.sim = sim
        self.steps = self.builds = 0
        self.missing = []  # (step, number of pairs within range not in any list)
        self.example = None
        self.worst_move = 0.0  # largest displacement since a build, over skin/2
        self.x_built = None
        self.build_steps = []
        sim.on_rebuild.append(self.rebuilt)

    def rebuilt(self, sim):
        g = sim.gather()
        self.builds += 1
        self.build_steps.append(sim.step)
        if sim.comm.rank == 0:
            self.x_built = g["x"].copy()

    def check(self):
        sim = self.sim
        src, dst = listed_pairs(sim)
        parts = sim.comm.gather((src, dst))
        g = sim.gather()
        if sim.comm.rank != 0:
            return
        n = len(g["id"])
        assert np.array_equal(g["id"], np.arange(n))
        src = np.concatenate([s for s, _ in parts])
        dst = np.concatenate([d for _, d in parts])
        i, j = brute_pairs(g["x"], sim.box, sim.model.cutoff)
        if sim.model.newton:  # in either row (across ranks: in both)
            have = np.minimum(src, dst) * n + np.maximum(src, dst)
            need = np.minimum(i, j) * n + np.maximum(i, j)
        else:
            have, need = src * n + dst, i * n + j
        lost = np.setdiff1d(need, have)
        if len(lost):
            self.missing.append((sim.step, len(lost)))
            if self.example is None:
                a, b = divmod(int(lost[0]), n)
                r = np.linalg.norm(minimum_image(g["x"][a] - g["x"][b], sim.box))
                self.example = (sim.step, a, b, float(r))
        move = np.linalg.norm(minimum_image(g["x"] - self.x_built, sim.box), axis=1).max()
        self.worst_move = max(self.worst_move, float(move) / (0.5 * sim.skin))
        self.steps += 1


def run(cfg, steps):
    """Run ``steps`` steps of ``cfg``, checking as the module says; the report on rank 0."""
    sim = Simulation(cfg, out=None)
    # every step is looked at, so the steps are made one by one (a granular run on one rank
    # would make most in compiled calls of many, which tests/test_granular.py compares
    # with these to the bit)
    sim.model.fuses = False
    checker = Checker(sim)
    sim.setup()
    checker.check()
    forces = sim._forces  # (called right after the lists are rebuilt or kept)

    def check_then_forces(*args, **kwargs):
        checker.check()
        forces(*args, **kwargs)

    sim._forces = check_then_forces
    sim.run(steps)
    return {"checks": checker.steps, "builds": checker.builds, "missing": checker.missing,
            "example": checker.example, "worst_move": checker.worst_move,
            "build_steps": checker.build_steps, "natoms": sim.natoms, "ranks": sim.comm.size,
            "newton": bool(sim.model.newton)}


def load(spec):
    if spec.get("job"):
        return config.load(spec["job"], spec.get("set", []))
    return config.from_dict(spec["tables"])


if __name__ == "__main__":
    spec = json.load(open(sys.argv[1]))
    report = run(load(spec), int(sys.argv[2]))
    from mpi4py import MPI
    if MPI.COMM_WORLD.Get_rank() == 0:
        json.dump(report, open(sys.argv[3], "w"))
