"""Call the Balancer once on every rank with given x and force times; print the bounds.

usage: bal_time_weights.py CASES.json
CASES: a list of {"mode", "box": [lo, hi], "bounds", "min_width", "x": [per rank],
"force_time": [per rank]} and for ``cost`` "pairs": [per rank]. Prints on rank 0 one JSON line: per case the bounds after
the call, whether they moved, and the imbalance the Balancer measured before moving them.
"""
import json
import sys
from types import SimpleNamespace

import numpy as np

from dd_sph.comm import Comm
from dd_sph.balance import Balancer
from dd_sph.decomposition import Slabs
from dd_sph.domain import Box

comm = Comm()
out = []
for case in json.load(open(sys.argv[1])):
    lo, hi = case["box"]
    box = Box.from_edges([hi - lo, 1.0, 1.0], origin=[lo, 0.0, 0.0])
    slabs = Slabs(box, comm.size)
    slabs.cuts[0] = np.array(case["bounds"], dtype=np.float64)
    cfg = SimpleNamespace(mode=case["mode"], threshold=1.0, every=1)  # due at every call
    bal = Balancer(cfg, comm, slabs, case["min_width"])
    x = np.zeros((len(case["x"][comm.rank]), 3))
    x[:, 0] = case["x"][comm.rank]
    pairs = np.array(case["pairs"][comm.rank], dtype=np.float64) if "pairs" in case else None
    moved = bal.rebalance(x, float(case["force_time"][comm.rank]), 1, pairs)
    out.append({"bounds": slabs.cuts[0].tolist(), "moved": bool(moved),
                "imbalance": bal.imbalance})
if comm.rank == 0:
    print("RESULT", json.dumps(out))
