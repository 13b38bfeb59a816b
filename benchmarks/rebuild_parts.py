"""Where a run's neighbour-list rebuilds go, part by part and rank by rank:
``mpiexec -n 2 python benchmarks/rebuild_parts.py [JOB.toml] [--warm 3] [--steps 60000]
[--set KEY=VALUE ...]``.

Builds the job (default: the granular column; no files, no thermo rows), runs ``--warm``
steps, then ``--steps`` more with the rebuild (``Simulation._rebuild``) and its parts
wrapped in wall-clock timers: the jump check, the balance, the migration, the cell grid,
the locals' order, the halo build, the list build (with its Verlet kernel), the model's
own work after a build, and every ``Comm.max``. Prints the loop time, the builds, and
each part's sum in milliseconds on every rank (a part's time holds its waits for the
other ranks). With ``TREE=path`` the code is taken from another checkout (A/B runs).
"""
import argparse
import collections
import os
import sys
import time
from pathlib import Path

from call_timers import timed

ROOT = Path(os.environ.get("TREE", Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(ROOT))
from dd_sph import checks, config, neighbor  # noqa: E402
from dd_sph.bench import NO_FILES  # noqa: E402
from dd_sph.simulation import Simulation  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("job", nargs="?", default=str(ROOT / "jobs" / "granular_column.toml"))
    ap.add_argument("--warm", type=int, default=3)
    ap.add_argument("--steps", type=int, default=60000)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    sim = Simulation(config.load(args.job, NO_FILES + ["run.time=0.0"] + args.set), out=None)
    sim.run(args.warm)
    acc, calls = collections.defaultdict(float), collections.Counter()
    nl = sim.neighbors
    parts = [(sim, "_rebuild", "rebuild"), (checks, "check_jumps", "  jump check"),
             (sim.balancer, "rebalance", "  balance"), (sim.migration, "exchange", "  migration"),
             (nl, "grid", "  cell grid"), (nl, "order_locals", "  locals' order"),
             (sim.halo, "build", "  halo build"), (nl, "build", "  list build"),
             (neighbor, "verlet_list", "    Verlet kernel"),
             (sim.model, "rebuilt", "  model after a build"), (sim.comm, "max", "Comm.max")]
    for owner, name, label in parts:
        if owner is not None:
            timed(owner, name, label, acc, calls)
    t = time.perf_counter()
    sim.run(args.steps)
    t = time.perf_counter() - t
    per_rank = sim.comm.gather(dict(acc))
    if sim.comm.rank == 0:
        print(f"{sim.comm.size} ranks: loop {t:.3f} s, {calls['rebuild']} builds; "
              "ms per rank:")
        for _, _, label in parts:
            if label in acc:
                print(f"  {label:24s}" + "".join(f"{r.get(label, 0.0) * 1e3:9.1f}"
                                             for r in per_rank))


if __name__ == "__main__":
    main()
