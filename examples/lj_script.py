"""dd_sph as a library: runs as `python examples/lj_script.py` and under `mpirun -n 2`."""
from dd_sph import config
from dd_sph.simulation import Simulation

cfg = config.from_dict({
    "system": {"lattice": "fcc", "density": 0.8442, "cells": [8, 8, 8], "temperature": 1.44},
    "lj": {"pairs": [{"types": [0, 0], "epsilon": 1.0, "sigma": 1.0, "cutoff": 2.5}]},
    "thermostat": {"kind": "bussi", "temperature": 1.44, "tau": 0.5},
    "run": {"thermo_every": 100},
})
sim = Simulation(cfg)
sim.run(200)
last = sim.history[-1]                 # Thermo rows (global, the same on every rank)
particles = sim.gather()               # all particles sorted by id on rank 0, None elsewhere
if particles is not None:
    print(f"T = {last.temp:.12f}, E_pair/N = {last.epair:.12f}, P = {last.press:.12f}")
    print("first particle:", particles["id"][0], particles["x"][0])
