"""The granular column restarted from a checkpoint on the ranks mpiexec gives, its steps
made one by one and then in compiled calls of many steps (``Model.fused_steps``, which
replay the halo and reduce over ranks themselves).

usage: fused_or_not.py CHECKPOINT OUT.npz STEPS GRID [SET ...]

Writes, on rank 0, for each way (``one_`` and ``many_``): x, v, vt and f by id, the
thermo rows (step, time, ke, pe, contacts, overlap), the callback's (step, ke) every 333
steps, the rebuilds, the last step and the time in compiled calls (summed over ranks).
"""
import sys
from pathlib import Path

import numpy as np

from dd_sph import config
from dd_sph.simulation import Simulation

ckpt, out, steps, grid = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
sets = sys.argv[5:]
JOB = Path(__file__).resolve().parents[2] / "jobs" / "granular_column.toml"


def run(fuses):
    cfg = config.load(JOB, ["run.time=0.0", "run.thermo_every=170", "output.dir=\"\"",
                            "output.every=0", "checkpoint.every=0",
                            f"decomposition.grid={grid}", *sets])
    sim = Simulation(cfg, out=None, restart=ckpt)
    sim.model.fuses = fuses
    called = []
    sim.add_callback(lambda s, p, row: called.append((s.step, row.values["ke"])), every=333,
                     particles=None)
    sim.run(steps)
    state = sim.gather()
    fused = sim.comm.sum(sim.timers.t["fused"])
    rows = [(t.step, t.time, t.values["ke"], t.values["pe"], t.values["contacts"],
             t.values["overlap"]) for t in sim.history]
    if sim.comm.rank != 0:
        return {}
    kept = {k: state[k] for k in ("id", "x", "v", "vt", "f")}
    kept.update(rows=np.array(rows), called=np.array(called), builds=sim.builds_total,
                step=sim.step, fused=fused)
    return kept


one, many = run(False), run(True)
if one:
    np.savez(out, **{f"one_{k}": a for k, a in one.items()},
             **{f"many_{k}": a for k, a in many.items()})
