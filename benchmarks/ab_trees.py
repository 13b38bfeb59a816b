"""Loop time of the same jobs under two code trees, alternated: ``python
benchmarks/ab_trees.py OLD_TREE NEW_TREE [--repeats 3]`` runs each case with the old
tree's dd_sph, then the new one's, ``--repeats`` times, and prints the median loop
time of each and their ratio (new / old): a change's cost measured in one run, on the
same machine state, as the harness' rows are. With the same tree twice and ``--old-set``
/ ``--new-set``, two settings are compared instead (``--ranks 2
--old-set 'decomposition.grid=[2, 1, 1]' --new-set 'decomposition.grid=[1, 2, 1]'``).
"""
import argparse
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

# (name, ranks, job, overrides): short runs of the jobs' hot paths, no files
CASES = [
    ("lj_melt 32000", 1, "jobs/lj_melt.toml", ["run.steps=200"]),
    ("lj_melt 32000", 2, "jobs/lj_melt.toml", ["run.steps=200"]),
    ("dam_break", 2, "jobs/dam_break.toml", ["run.time=0", "run.steps=300"]),
    ("granular_column", 2, "jobs/granular_column.toml", ["run.time=0", "run.steps=3000"]),
]
NO_FILES = ["output.dir=\"\"", "output.every=0", "checkpoint.every=0"]
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1"}


def loop_time(tree, ranks, job, overrides, extra=()):
    sets = [a for o in [*NO_FILES, *extra, *overrides] for a in ("--set", o)]
    cmd = ["mpiexec.openmpi", "-n", str(ranks), sys.executable, "-m", "dd_sph", "run",
           str(Path(tree) / job), "--threads", "1", *sets]
    env = dict(os.environ, **MPI_ENV, PYTHONPATH=str(tree))
    r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=True)
    return float(re.search(r"Loop time of ([0-9.eE+-]+)", r.stdout).group(1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--old-set", action="append", default=[], metavar="KEY=VALUE",
                    help="an override for the old tree only (a key its version spells otherwise)")
    ap.add_argument("--new-set", action="append", default=[], metavar="KEY=VALUE",
                    help="an override for the new tree only")
    ap.add_argument("--ranks", type=int, help="only the cases on this many ranks")
    ap.add_argument("--only", help="only the cases whose name starts with this")
    args = ap.parse_args()
    print(f"{'case':<18}{'ranks':>6}{'old s':>10}{'new s':>10}{'new/old':>9}  (medians of "
          f"{args.repeats} alternated runs, spread min..max of the ratios)")
    for name, ranks, job, overrides in CASES:
        if (args.ranks is not None and ranks != args.ranks
                or args.only is not None and not name.startswith(args.only)):
            continue
        for tree, extra in ((args.old, args.old_set), (args.new, args.new_set)):  # compile
            loop_time(tree, ranks, job, ["run.steps=2", "run.time=0"], extra)
        old, new = [], []
        for _ in range(args.repeats):
            old.append(loop_time(args.old, ranks, job, overrides, args.old_set))
            new.append(loop_time(args.new, ranks, job, overrides, args.new_set))
        ratios = [b / a for a, b in zip(old, new)]
        print(f"{name:<18}{ranks:>6}{statistics.median(old):10.3f}{statistics.median(new):10.3f}"
              f"{statistics.median(new) / statistics.median(old):9.3f}  "
              f"({min(ratios):.3f}..{max(ratios):.3f})", flush=True)


if __name__ == "__main__":
    main()
