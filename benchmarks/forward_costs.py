"""What one halo forward costs on warm and on cold caches:
``mpiexec -n 2 python benchmarks/forward_costs.py [JOB.toml] [--warm 300] [--calls 400]
[--fields rho,p] [--set KEY=VALUE ...]``.

Builds the job (default: the dam break; no files), runs ``--warm`` steps, then times
``--calls`` calls of each of: the forward of ``--fields`` as the step makes it
(``HaloPlan.forward``, from Python), the same messages and scatter from one compiled call
(``comm.replay`` with the plan's copies within the rank left out), and the bare exchange
of its message buffers (``Comm.exchange``, mpi4py). Each call starts after a barrier,
either straight after the last (warm) or after a sum over 16 MB of other memory (cold:
the caches as the step's pair passes leave them). A call's cost is the time from the
last rank's start to this rank's end (one clock on one machine); the medians per rank
are printed, in microseconds.
"""
import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import numpy as np  # noqa: E402

from dd_sph import config  # noqa: E402
from dd_sph.bench import NO_FILES  # noqa: E402
from dd_sph.comm import WHOLE, replay  # noqa: E402
from dd_sph.simulation import Simulation  # noqa: E402


def costs(comm, call, calls, sweep):
    """Median over ``calls`` of (this rank's end - the last rank's start), in us."""
    starts, ends = np.empty(calls), np.empty(calls)
    for k in range(calls):
        comm.mpi.Barrier()
        if sweep is not None:
            sweep.sum()
        starts[k] = time.perf_counter()
        call()
        ends[k] = time.perf_counter()
    last = np.max(comm.mpi.allgather(starts), axis=0)
    return 1e6 * float(np.median(ends - last))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("job", nargs="?", default=str(ROOT / "jobs" / "dam_break.toml"))
    ap.add_argument("--warm", type=int, default=300)
    ap.add_argument("--calls", type=int, default=400)
    ap.add_argument("--fields", default="rho,p")
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    sim = Simulation(config.load(args.job, NO_FILES + ["run.time=0.0"] + args.set), out=None)
    sim.run(args.warm)
    halo, p, comm = sim.halo, sim.p, sim.comm
    fields = tuple(args.fields.split(","))
    arrays, xslot, plan, mpi = halo.compiled_plan(p, fields)
    none = np.zeros(0, dtype=np.int64)
    # the plan's messages alone: its copies within the rank (the images) left out
    messages = (none, np.zeros_like(plan[1]), plan[2], np.zeros((0, 3)), none,
                np.zeros_like(plan[5])) + plan[6:]
    swaps = [s for stage in halo.stages for s in stage.remote]
    width = sum(a.shape[1] for a in arrays)  # (doubles a row of the message)
    buffers = [(np.zeros((len(s.src), width)), np.zeros((s.count, width)), s) for s in swaps]
    calls = {
        "HaloPlan.forward (Python)": lambda: sim.ghosts.forward(fields),  # (the step's)
        "comm.replay, messages only (compiled)":
            lambda: replay(arrays, xslot, messages, mpi, WHOLE),
        "Comm.exchange of the buffers (mpi4py)":
            lambda: halo.comm.exchange([(o, s.dest, s.tag) for o, _, s in buffers if len(o)],
                                       [(i, s.source, s.tag) for _, i, s in buffers if len(i)]),
    }
    sweep = np.random.default_rng(0).random(2_000_000)
    rows = []
    for label, call in calls.items():
        rows.append((label, costs(comm, call, args.calls, None),
                     costs(comm, call, args.calls, sweep)))
    sent = sum(len(s.src) for s in swaps)
    got = sum(s.count for s in swaps)
    report = comm.gather((rows, sent, got))
    if comm.rank == 0:
        print(f"{comm.size} ranks, forward of {','.join(fields)} ({width} doubles a row) after "
              f"{args.warm} steps; rows sent/received per rank: "
              + ", ".join(f"{s}/{g}" for _, s, g in report))
        print(f"  {'median cost, us':40s}" + "".join(f"  rank {r}: warm   cold"
                                                   for r in range(comm.size)))
        for k, (label, _, _) in enumerate(report[0][0]):
            print(f"  {label:40s}" + "".join(f"       {rows[k][1]:6.1f} {rows[k][2]:6.1f}"
                                             for rows, _, _ in report))


if __name__ == "__main__":
    main()
