"""Loop time per step and its breakdown under two code trees, alternated: ``python
benchmarks/ab_breakdown.py OLD_TREE NEW_TREE [--repeats 5] [--cases granular lj sph]``.

Each run is the harness' own (``dd_sph.bench.run_case``: a fresh process, or ``mpiexec``
for 2 ranks, one thread, no files), with the old tree's dd_sph (run from that tree), then
the new one's, case by case, ``--repeats`` times. Prints every run, then per case and
tree the medians of the
loop time per step and of the "other" and "comm" shares (min..max), the median of the
new/old ratios of the alternated pairs, and for the granular column the 2-rank parallel
efficiency t(1) / (2 t(2)) of the medians.
"""
import argparse
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dd_sph.bench import pysph_neighbours, run_case  # noqa: E402

IN_LJ = ["system.cells=[20, 20, 20]"]
CASES = {  # name: [(label, job, overrides, steps, ranks)]
    "granular": [("granular column", "granular_column.toml", ["run.time=0.0"], 5000, 1),
                 ("granular column", "granular_column.toml", ["run.time=0.0"], 5000, 2)],
    "lj": [("in.lj 32000", "lj_melt.toml",
            IN_LJ + ["neighbor.every=20", "neighbor.check=false"], 200, 1),
           ("in.lj check 32000", "lj_melt.toml",
            IN_LJ + ["neighbor.every=1", "neighbor.check=true"], 200, 1)],
    "sph": [("sph dam break", "dam_break.toml", ["run.time=0.0"], 300, 2),
            ("sph h=2.6dx", "dam_break.toml", ["run.time=0.0"] + pysph_neighbours(False), 300, 2)],
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cases", nargs="+", choices=sorted(CASES), default=["granular"])
    args = ap.parse_args()
    cases = [c for name in args.cases for c in CASES[name]]
    trees = (("old", Path(args.old).resolve()), ("new", Path(args.new).resolve()))
    runs = {}
    for r in range(args.repeats):
        for label, job, sets, steps, ranks in cases:
            for tag, tree in trees:  # (resolved once: the loop changes the working folder)
                os.chdir(tree)  # (``python -m`` looks in the working folder first)
                rec = run_case(tree / "jobs" / job, sets, steps, ranks, 1,
                               {"PYTHONPATH": str(tree)})
                runs.setdefault((label, ranks, tag), []).append(rec)
                shares = " ".join(f"{k} {100 * v / rec['loop']:5.1f}%"
                                  for k, v in rec["sections"].items())
                print(f"{r} {label:<18} {ranks} {tag} {1e6 * rec['loop'] / steps:9.1f} us/step"
                      f"  {shares}", flush=True)
    print()
    median = {}
    for label, job, sets, steps, ranks in cases:
        for tag in ("old", "new"):
            recs = runs[(label, ranks, tag)]
            per = [1e6 * rec["loop"] / steps for rec in recs]
            other = [100 * rec["sections"]["other"] / rec["loop"] for rec in recs]
            comm = [100 * rec["sections"]["comm"] / rec["loop"] for rec in recs]
            median[(label, ranks, tag)] = statistics.median(per)
            print(f"{label:<18} {ranks} {tag}: {statistics.median(per):9.1f} us/step "
                  f"({min(per):.1f}..{max(per):.1f}), other {statistics.median(other):4.1f}% "
                  f"({min(other):.1f}..{max(other):.1f}), comm {statistics.median(comm):4.1f}% "
                  f"({min(comm):.1f}..{max(comm):.1f})")
        ratios = [b["loop"] / a["loop"] for a, b in zip(runs[(label, ranks, "old")],
                                                         runs[(label, ranks, "new")])]
        print(f"{label:<18} {ranks} new/old of the pairs: {statistics.median(ratios):.3f} "
              f"({min(ratios):.3f}..{max(ratios):.3f})")
    for tag in ("old", "new"):
        one, two = median.get(("granular column", 1, tag)), median.get(("granular column", 2, tag))
        if one and two:
            print(f"granular column 2-rank efficiency, {tag}: {one / (2 * two):.2f}")


if __name__ == "__main__":
    main()
