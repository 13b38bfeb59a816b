"""One job on many grids of bricks at once, each on its own sub-communicator of the
ranks mpiexec gives (8: the grids run in phases that fit).

usage: grids.py CASE.json OUTDIR

CASE: ``{"raw": {...}}`` (a job as a dict) or ``{"job": PATH, "set": [...]}``, with
``"steps"``, optionally ``"restart"`` (a checkpoint every grid starts from),
``"grids"`` (default: GRIDS) and ``"restarts"`` (pairs ``[written on, restarted on]``
of grids among them: the checkpoint a grid wrote at the end of its run, continued for
``"more"`` steps on the other grid).

Writes, per grid, ``OUTDIR/<px>x<py>x<pz>.npz`` (from the grid's first rank): ids,
forces at the start, positions, velocities and forces at the end, the builds, the
migrated count and the thermo rows' energies; per restart pair
``OUTDIR/<from>-to-<to>.npz``. At every rebuild each grid checks that every id is held
exactly once and every local lies in its rank's brick.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from dd_sph import config
from dd_sph.simulation import Simulation

GRIDS = [(1, 1, 1), (2, 1, 1), (1, 2, 1), (1, 1, 2), (2, 2, 1), (2, 1, 2), (3, 2, 1), (2, 2, 2)]


def name(grid):
    return "x".join(map(str, grid))


def phases(runs, size):
    """Runs ``(grid, ...)`` packed in order into phases of at most ``size`` ranks."""
    out, now, used = [], [], 0
    for run in runs:
        n = int(np.prod(run[0]))
        if used + n > size:
            out.append(now)
            now, used = [], 0
        now.append(run)
        used += n
    return out + [now] if now else out


def idle_wait(world):
    """A rank with no grid in this phase waits without spinning on a core."""
    request = world.Ibarrier()
    while not request.Test():
        time.sleep(0.005)


def make_config(case, grid, folder):
    sets = [f"decomposition.grid={list(grid)}", f"output.dir=\"{folder}\"", "output.every=0",
            "run.thermo_every=0", "run.threads=1"]
    if "raw" in case:
        raw = json.loads(json.dumps(case["raw"]))
        for s in sets:
            key, value = s.split("=", 1)
            table, field = key.split(".")
            raw.setdefault(table, {})[field] = json.loads(value)
        return config.from_dict(raw)
    return config.load(case["job"], [*case.get("set", []), *sets])


def check_ids(s):
    """Every id exactly once over the grid's ranks, each local in its rank's brick."""
    n = s.p.n_local
    mine = s.decomposition.owner(s.p.x[:n]) == s.comm.rank
    assert mine.all(), f"rank {s.comm.rank} holds a particle outside its brick at step {s.step}"
    ids = s.comm.gather(s.p.id[:n].copy())
    if s.comm.rank == 0:
        ids = np.sort(np.concatenate(ids))
        assert np.array_equal(ids, np.arange(s.natoms)), f"id set broken at step {s.step}"


def run_one(comm, grid, folder, restart, steps, out, case):
    sim = Simulation(make_config(case, grid, folder), comm=comm, out=None, restart=restart)
    assert sim.decomposition.grid == tuple(grid)
    sim.on_rebuild.append(check_ids)
    sim.setup()
    first = sim.gather()
    sim.run(steps)
    last = sim.gather()
    sim.close()  # (the checkpoint at the end, which a restart case reads)
    sent = sim.comm.sum(sim.migration.sent)
    if sim.comm.rank == 0:
        np.savez(out, id=first["id"], f0=first["f"], x=last["x"], v=last["v"], f=last["f"],
                 builds=sim.neighbors.builds, sent=sent, natoms=sim.natoms,
                 edges=sim.box.edges, grid=sim.decomposition.grid,
                 energy=np.array([t.values.get("epair", t.ke) for t in sim.history]))


def play(world, runs, action):
    """Each phase: its runs on consecutive ranks, each ``action(sub-communicator, *run)``
    (a run's first element is its grid), the other ranks idle."""
    for phase in phases(runs, world.size):
        start, color = 0, MPI.UNDEFINED
        for k, run in enumerate(phase):
            n = int(np.prod(run[0]))
            if start <= world.rank < start + n:
                color = k
            start += n
        sub = world.Split(color, world.rank)
        if sub != MPI.COMM_NULL:
            action(sub, *phase[color])
        idle_wait(world)


def main():
    case = json.load(open(sys.argv[1]))
    outdir = Path(sys.argv[2])
    world = MPI.COMM_WORLD
    grids = [tuple(g) for g in case.get("grids", GRIDS)]
    steps = case["steps"]
    runs = [(g, outdir / name(g), case.get("restart"), steps, outdir / f"{name(g)}.npz", case)
            for g in grids]
    play(world, runs, run_one)
    again = [(tuple(b), outdir / f"{name(a)}-to-{name(b)}",
              outdir / name(a) / "checkpoint.h5", case["more"],
              outdir / f"{name(a)}-to-{name(b)}.npz", case) for a, b in case.get("restarts", [])]
    play(world, again, run_one)


if __name__ == "__main__":
    main()
