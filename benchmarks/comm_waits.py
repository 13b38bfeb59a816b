"""Where a multi-rank run's communication goes, point by point:
``mpiexec -n 2 python benchmarks/comm_waits.py [JOB.toml] [--warm 2000] [--steps 1000]
[--set KEY=VALUE ...]``.

Builds the job (default: the dam break; no files, no thermo rows), runs ``--warm`` steps,
then ``--steps`` more with every communication point of the loop wrapped: the halo
forwards the model asks for (by their fields), the step's reduction (with the forward of
``Model.forward`` that travels beside it), the time step's reduction, and the rebuild's
balance, migration and halo build. All ranks read one clock (``time.perf_counter``, the
system's monotonic clock), so for each call the last rank's arrival is known: a rank's
*wait* is the time from its own arrival to the last one (the other ranks' work), its
*cost* the time from there to its leaving (the messages and the copies). Prints the sums
per rank in milliseconds, with the loop time.
"""
import argparse
import collections
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import numpy as np  # noqa: E402

from dd_sph import config  # noqa: E402
from dd_sph.bench import NO_FILES  # noqa: E402
from dd_sph.simulation import Simulation  # noqa: E402

QUIET = NO_FILES + ["run.time=0.0"]


def timed(record, label, fn):
    def call(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            record[label].append((t, time.perf_counter()))
    return call


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("job", nargs="?", default=str(ROOT / "jobs" / "dam_break.toml"))
    ap.add_argument("--warm", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    sim = Simulation(config.load(args.job, QUIET + args.set), out=None)
    sim.run(args.warm)
    record = collections.defaultdict(list)
    forward = sim.ghosts.forward
    sim.ghosts.forward = lambda fields: timed(record, "forward " + ",".join(fields),
                                              forward)(fields)
    for owner, name, label in ((sim.comm, "max_array_while", "step reduction + forward"),
                               (sim.comm, "max_array", "time step reduction"),
                               (sim.balancer, "rebalance", "balance"),
                               (sim.migration, "exchange", "migration"),
                               (sim.halo, "build", "halo build")):
        if owner is not None:
            setattr(owner, name, timed(record, label, getattr(owner, name)))
    t0 = time.perf_counter()
    sim.run(args.steps)
    loop = time.perf_counter() - t0
    records = sim.comm.gather(dict(record))
    if sim.comm.rank != 0:
        return
    print(f"{sim.comm.size} ranks, steps {args.warm} to {args.warm + args.steps}: "
          f"loop {loop:.3f} s on rank 0; per rank, ms: calls, wait (for the last rank), "
          f"cost (after it)")
    total = np.zeros((sim.comm.size, 2))
    for label in records[0]:
        calls = [np.array(r[label]) for r in records]
        last = np.max([c[:, 0] for c in calls], axis=0)
        cells = []
        for r, c in enumerate(calls):
            wait, cost = (last - c[:, 0]).sum(), (c[:, 1] - last).sum()
            total[r] += wait, cost
            cells.append(f"{1e3 * wait:8.1f} {1e3 * cost:8.1f}")
        print(f"  {label:26s} x{len(calls[0]):5d}  " + "   ".join(cells))
    print(f"  {'all':26s}         " + "   ".join(f"{1e3 * w:8.1f} {1e3 * c:8.1f}"
                                                 for w, c in total))


if __name__ == "__main__":
    main()
