"""The SPH passes on one and two threads, call by call in one process:
``python benchmarks/sph_threads.py [JOB.toml] [--calls 300] [--set KEY=VALUE ...]``.

Builds the job (default: the dam break, no files), runs 5 steps, then calls the model's
force computation ``--calls`` times in each of three settings, taken in turn call after
call so that a slow spell of the machine falls on all three alike:

- one thread (one row chunk);
- two threads, each chunk's buffer zeroed and summed in the blocks of rows it writes
  (``touched_blocks``, what the code does);
- two threads, each buffer zeroed and summed from its chunk's first row on (every block
  from there flagged).

Prints per pass the median time of each setting, the median over calls of the two-thread
efficiency t(1) / (2 t(2)), and of the ratio of the two ways of zeroing and summing.
"""
import argparse
import collections
import os
import statistics
import sys
import time
from pathlib import Path

from call_timers import timed

os.environ.setdefault("NUMBA_NUM_THREADS", "2")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import numba  # noqa: E402
import numpy as np  # noqa: E402

import dd_sph.models.sph as sph  # noqa: E402
from dd_sph import config  # noqa: E402
from dd_sph.bench import NO_FILES  # noqa: E402
from dd_sph.kernels.chunks import BLOCK, row_chunks, touched_blocks  # noqa: E402
from dd_sph.simulation import Simulation  # noqa: E402

PASSES = ("sph_density", "sph_wall_sums", "sph_correction_sums", "sph_density_gradient_sums",
          "sph_forces", "sph_speeds")
SPENT = collections.defaultdict(float)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("job", nargs="?", default=str(ROOT / "jobs" / "dam_break.toml"))
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--set", action="append", default=[], dest="sets")
    args = ap.parse_args()
    for name in PASSES:
        timed(sph, name, name, SPENT)
    sim = Simulation(config.load(args.job, NO_FILES + ["run.time=0.0"] + args.sets), out=None,
                     threads=2)
    sim.run(5)
    m, p, nl = sim.model, sim.p, sim.neighbors
    n, nt = p.n_local, p.n_total
    bounds, blocks = m._chunks
    if len(bounds) != 3:
        sys.exit("needs two Numba threads (NUMBA_NUM_THREADS=2)")
    from_first = np.zeros_like(blocks)
    for c in range(2):
        from_first[c, bounds[c] // BLOCK:] = 1
    one = row_chunks(m._first, n, 1)
    settings = {"1 thread": (1, (one, touched_blocks(m._nbr, m._first, m._owner, one, nt))),
                "2 threads": (2, (bounds, blocks)),
                "2, from first row": (2, (bounds, from_first))}
    times = {k: collections.defaultdict(list) for k in settings}
    for _ in range(args.calls):
        for key, (threads, chunks) in settings.items():
            numba.set_num_threads(threads)
            m._chunks = chunks
            SPENT.clear()
            t = time.perf_counter()
            m.compute(p, nl.nbr, nl.first, sim.ghosts, sim.time, sim.dt)
            times[key]["compute"].append(time.perf_counter() - t)
            for name in PASSES:
                times[key][name].append(SPENT[name])
    m._chunks = (bounds, blocks)
    print(f"{n} locals, {nt - n} ghosts; rows the chunks' buffers zero and sum: "
          f"{(blocks.sum(axis=1) * BLOCK).tolist()} (from the first row: "
          f"{(from_first.sum(axis=1) * BLOCK).tolist()}); {args.calls} calls each, alternated")
    print(f"{'pass':26s} {'1 thread':>9s} {'2 threads':>10s} {'eff':>5s} "
          f"{'2, from first row':>18s} {'blocks/first':>13s}   (ms, medians)")
    for name in ("compute",) + PASSES:
        t1, t2, tf = (np.array(times[k][name]) for k in settings)
        if not t1.any():
            continue
        print(f"{name:26s} {1e3 * np.median(t1):9.3f} {1e3 * np.median(t2):10.3f} "
              f"{statistics.median(t1 / (2 * t2)):5.2f} {1e3 * np.median(tf):18.3f} "
              f"{statistics.median(t2 / tf):13.3f}")


if __name__ == "__main__":
    main()
