"""A fault met inside the compiled calls of many steps on several ranks: the granular
column restarted from a checkpoint, grain 5's velocity made NaN (on the rank that holds
it) by a callback every 400 steps, its steps one by one and then in compiled calls.

usage: fused_fault.py CHECKPOINT OUT.json GRID

Writes, on rank 0, per way: the error's message, the step every rank stopped at, and
whether compiled calls ran.
"""
import json
import sys
from pathlib import Path

import numpy as np

from dd_sph import config
from dd_sph.errors import UserError
from dd_sph.simulation import Simulation

ckpt, out, grid = sys.argv[1:4]
JOB = Path(__file__).resolve().parents[2] / "jobs" / "granular_column.toml"


def spoil(sim, particles, row):
    rows = np.flatnonzero(sim.p.id[:sim.p.n_local] == 5)
    if len(rows):
        sim.p.v[rows[0]] = np.nan


def run(fuses):
    cfg = config.load(JOB, ["run.time=0.0", "output.dir=\"\"", "output.every=0",
                            "checkpoint.every=0", f"decomposition.grid={grid}"])
    sim = Simulation(cfg, out=None, restart=ckpt)
    sim.model.fuses = fuses
    sim.add_callback(spoil, every=400, particles=None)
    try:
        sim.run(1000)
        message = None
    except UserError as e:
        message = str(e)
    steps = sim.comm.gather(sim.step)
    return {"message": message, "steps": steps, "fused": sim.comm.sum(sim.timers.t["fused"]) > 0}


done = [run(False), run(True)]
if done[0]["steps"] is not None:
    Path(out).write_text(json.dumps(done))
