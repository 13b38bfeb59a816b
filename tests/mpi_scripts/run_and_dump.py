"""Run a job on however many ranks mpiexec gives, checking the id set at every rebuild.

usage: run_and_dump.py CONFIG.json OUT.npz STEPS [raise-on-rank R | record-cuts]
Writes, on rank 0: ids, forces at step 0, positions and velocities after STEPS,
the number of rebuilds and of migrated particles, density and pressure (SPH), the load imbalance of every thermo
row, the rebalances done and the final x cuts and the grid. With ``record-cuts``, also ``rlist``
and per rebuild (after its migration, which moves no particle): ``cut_x`` (all x of the
rebuild, concatenated; ``cut_n`` per rebuild), ``cut_bounds`` (the x cuts) and
``cut_moved`` (whether that rebuild rebalanced).
"""
import json
import sys

import numpy as np

from dd_sph import config
from dd_sph.simulation import Simulation

cfg = config.from_dict(json.load(open(sys.argv[1])))
out, steps = sys.argv[2], int(sys.argv[3])
option = sys.argv[4] if len(sys.argv) > 4 else None
sim = Simulation(cfg, out=None)
if option == "raise-on-rank" and sim.comm.rank == int(sys.argv[5]):
    raise RuntimeError(f"deliberate failure on rank {sim.comm.rank}")
records = []  # (x of every particle, the bounds, rebalanced) per rebuild, with record-cuts
count = [0]


def check_ids(s):
    """Every id exactly once over all ranks, each local inside its own slab."""
    n = s.p.n_local
    x = s.p.x[:n]
    lo, hi = s.decomposition.bounds(s.comm.rank)
    assert np.all((x >= lo) & (x < hi)), f"rank {s.comm.rank} holds a particle outside its region"
    recording = option == "record-cuts"
    parts = s.comm.gather((s.p.id[:n].copy(), x[:, 0].copy() if recording else None))
    now = s.balancer.count if s.balancer is not None else 0
    if s.comm.rank == 0:
        ids = np.sort(np.concatenate([p[0] for p in parts]))
        assert np.array_equal(ids, np.arange(s.natoms)), f"id set broken at step {s.step}"
        if recording:
            records.append((np.concatenate([p[1] for p in parts]),
                            s.decomposition.cuts[0].copy(), now > count[0]))
    count[0] = now


sim.on_rebuild.append(check_ids)
sim.setup()
first = sim.gather()
sim.run(steps)
last = sim.gather()
sent = sim.comm.sum(sim.migration.sent)
if sim.comm.rank == 0:
    cuts = {}
    if option == "record-cuts":
        cuts = dict(rlist=sim.rlist, cut_x=np.concatenate([r[0] for r in records]),
                    cut_n=np.array([len(r[0]) for r in records]),
                    cut_bounds=np.array([r[1] for r in records]),
                    cut_moved=np.array([r[2] for r in records]))
    np.savez(out, id=first["id"], f0=first["f"], x=last["x"], v=last["v"], f=last["f"],
             builds=sim.neighbors.builds, sent=sent, natoms=sim.natoms,
             edges=sim.box.edges,
             epair=np.array([t.values.get("epair", t.ke) for t in sim.history]),
             imbalance=np.array([t.imbalance for t in sim.history]),
             rebalances=sim.balancer.count if sim.balancer is not None else 0,
             bounds=sim.decomposition.cuts[0], grid=sim.decomposition.grid, **cuts,
             **{k: last[k] for k in ("rho", "p") if k in last})
