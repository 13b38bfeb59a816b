"""Where a job's communication time goes, call by call, on every rank:
``mpiexec -n 2 python benchmarks/comm_calls.py JOB.toml STEPS [--set KEY=VALUE ...]``.

Wraps the calls of ``dd_sph.comm`` (the halo's build, forward, reverse and keys, the
forward's messages and row kernels, the migration and the reductions) with wall-clock
timers, runs 200 steps to warm up, then ``STEPS`` steps, and prints per rank the loop's
sections (``Simulation.timers``) and every call's total, count and time per call. A
reduction's time includes the wait for the slowest rank; nested calls (the forward inside
the step's reduction, the kernels inside the forward) are counted in both.
"""
import argparse
import collections
import sys
import time
from pathlib import Path

from call_timers import timed, wrapped

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import dd_sph.comm as comm  # noqa: E402
from dd_sph import config  # noqa: E402
from dd_sph.errors import UserError  # noqa: E402
from dd_sph.simulation import Simulation  # noqa: E402

TOTAL = collections.defaultdict(float)
CALLS = collections.Counter()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("job")
    ap.add_argument("steps", type=int)
    ap.add_argument("--set", action="append", default=[], dest="sets")
    args = ap.parse_args()
    no_files = ['output.dir=""', "output.every=0", "checkpoint.every=0", "run.thermo_every=0"]
    try:
        sim = Simulation(config.load(args.job, no_files + args.sets), out=None)
    except UserError as e:
        sys.exit(f"ERROR: {e}")
    sim.run(200)
    # (wrapped after the warm-up, once the compiled steps that call the row kernels, such
    # as comm.replay, are compiled: a kernel wrapped before would be a Python function to
    # them)
    for name in ("build", "forward", "reverse", "mirrored", "_forward_remote"):
        timed(comm.HaloPlan, name, f"halo.{name}", TOTAL, CALLS)
    timed(comm.Migration, "exchange", "migration.exchange", TOTAL, CALLS)
    for name in ("exchange", "max_array_while", "max_array", "max", "sum", "sum_array"):
        timed(comm.Comm, name, f"comm.{name}", TOTAL, CALLS)
    for name in ("gather_rows", "scatter_rows"):
        timed(comm, name, f"kernel {name}", TOTAL, CALLS)
    for name in ("COPY_ROWS", "ADD_OWN_ROWS"):  # (serial, threaded: kernels/loops.py)
        setattr(comm, name, tuple(wrapped(f, f"kernel {name.lower()} ({kind})", TOTAL, CALLS)
                                  for f, kind in zip(getattr(comm, name), ("serial", "threaded"))))
    t0 = time.perf_counter()
    sim.run(args.steps)
    loop = time.perf_counter() - t0
    lines = [f"rank {sim.comm.rank}: {args.steps} steps in {loop:.2f} s, {sim.p.n_local} locals, "
             f"{sim.p.n_ghost} ghosts, {sim.neighbors.builds} list builds",
             "  sections (s): " + ", ".join(f"{k} {v:.2f}"
                                            for k, v in sim.timers.breakdown().items())]
    for label in sorted(TOTAL, key=lambda k: -TOTAL[k]):
        lines.append(f"  {label:28s} {TOTAL[label]:8.3f} s {CALLS[label]:8d} calls "
                     f"{1e6 * TOTAL[label] / CALLS[label]:9.1f} us a call")
    for rank in range(sim.comm.size):  # (rank by rank, in order)
        sim.comm.barrier()
        if rank == sim.comm.rank:
            print("\n".join(lines), flush=True)
    sim.close()


if __name__ == "__main__":
    main()
