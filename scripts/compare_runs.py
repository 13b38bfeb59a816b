"""Record short runs of every job and compare two records bit for bit.

A change to the engine that should change no result is checked by recording the jobs
with the code before it and with the code after it, then comparing the two records:

    python scripts/compare_runs.py record /tmp/old --pythonpath /tmp/old_tree
    python scripts/compare_runs.py record /tmp/new --restart-from /tmp/old
    python scripts/compare_runs.py compare /tmp/old /tmp/new

``record OUTDIR`` runs every ``jobs/*.toml`` of the code's tree for a few hundred steps
(``STEPS``) on each rank count into ``OUTDIR/<job>/<n>ranks/`` (trajectory frames, thermo rows and
the checkpoint at the end), then continues each from its checkpoint (or from the same
run's checkpoint in ``--restart-from REFDIR``: new code restarting old checkpoints) for
half as many steps again into ``OUTDIR/<job>/<n>ranks-restart/``. Every rank runs one
Numba thread (``--threads``), so that the summation order is fixed.

``compare A B`` compares, for every run folder of A or B, each trajectory segment and the
checkpoint (every dataset but the configuration text, per-particle rows sorted by id),
and every number of every CSV file (thermo.csv, front.csv), NaN-aware and bit for bit.
It prints one line per run and exits with 1 when any run differs or is missing.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

REPO = Path(__file__).resolve().parents[1]
# steps of each job (multiples of 4; the grains of the column first touch at step ~3000)
STEPS = {"dam_break": 400, "granular_column": 4000, "hydrostatic_tank": 1000,
         "lj_liquid_nvt": 1000, "lj_melt": 200}
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1"}


def record(args):
    tree = Path(args.pythonpath).resolve() if args.pythonpath else REPO
    env = dict(os.environ, **MPI_ENV, PYTHONPATH=str(tree))
    out = Path(args.outdir).resolve()
    where = subprocess.run([args.python, "-c", "import dd_sph; print(dd_sph.__file__)"],
                           cwd=tree, env=env, capture_output=True, text=True, check=True)
    print(f"dd_sph from {where.stdout.strip()}, one {args.threads}-thread process per rank")
    for job in sorted((tree / "jobs").glob("*.toml")):
        steps = args.steps or STEPS.get(job.stem, 200)
        every = max(steps // 4, 1)
        for n in args.ranks:
            base = out / job.stem / f"{n}ranks"
            ref = (Path(args.restart_from).resolve() / job.stem / f"{n}ranks"
                   if args.restart_from else base)
            for folder, total, restart in ((base, steps, None),
                                           (base.with_name(f"{n}ranks-restart"),
                                            steps + steps // 2, ref / "checkpoint.h5")):
                shutil.rmtree(folder, ignore_errors=True)  # a fresh folder: no earlier rows
                cmd = ["mpiexec.openmpi", "-n", str(n), args.python, "-m", "dd_sph", "run",
                       str(job), "--quiet", "--threads", str(args.threads),
                       "--thermo-every", str(every), "--set", "run.time=0",
                       "--set", f"run.steps={total}", "--set", f"output.every={every}",
                       "--set", f"output.dir={json.dumps(str(folder))}"]
                cmd += ["--restart", str(restart)] if restart else []
                t0 = time.perf_counter()
                done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
                print(f"{folder.relative_to(out)}: steps {steps if restart else 0}.."
                      f"{total}, {time.perf_counter() - t0:.1f} s", flush=True)
                if done.returncode:
                    sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n"
                             f"{done.stdout}{done.stderr}")
    return 0


def datasets(path):
    """{name: array} of an HDF5 file's datasets, without the configuration text."""
    found = {}

    def read(name, obj):  # (visititems stops at a callback that returns something)
        if isinstance(obj, h5py.Dataset) and not name.startswith(("parameters/", "text/")):
            found[name] = obj[()]

    with h5py.File(path, "r") as f:
        f.visititems(read)
    return found


def by_id(data):
    """The datasets with per-particle rows sorted by id, as [frame, particle, ...] (a
    checkpoint's as one frame), and for each a function naming the place of an index."""
    rows, places = {}, {}
    for name, a in data.items():
        parts = name.split("/")
        steps = data.get(name[:-len("value")] + "step")
        frame = (lambda w, s=steps: f"frame {w[0]} (step {s[w[0]]})" if s is not None
                 else f"index {w.tolist()}")
        if parts[0] == "particles" and parts[-1] == "value" and len(parts) == 4:
            ids = data.get(f"particles/{parts[1]}/id/value")  # trajectory: [frame, particle, ...]
            if ids is None:  # (a time-independent id: the same rows in every frame)
                ids = np.broadcast_to(data[f"particles/{parts[1]}/id"], a.shape[:2])
        elif parts[0] == "particles" and len(parts) == 2:
            ids, a = data["particles/id"][None], a[None]  # checkpoint: [particle, ...]
            frame = None
        else:
            rows[name], places[name] = a, frame
            continue
        order = np.argsort(ids, axis=1, kind="stable")
        rows[name] = np.take_along_axis(a, order.reshape(order.shape + (1,) * (a.ndim - 2)), 1)
        ids = np.take_along_axis(ids, order, 1)
        places[name] = lambda w, f=frame, i=ids: (f"{f(w)}, " if f else "") + \
            f"particle id {i[w[0], w[1]]}"
    return rows, places


def first_difference(name, a, b, place):
    """None when ``a`` and ``b`` are equal (NaN equal to NaN), else where they first
    differ (``place`` names an index) and by how much at most."""
    if a.shape != b.shape or a.dtype != b.dtype:
        return f"{name}: shape/type {a.shape} {a.dtype} vs {b.shape} {b.dtype}"
    nan = a.dtype.kind in "fc"
    if np.array_equal(a, b, equal_nan=nan):
        return None
    differ = (a != b) & ~(np.isnan(a) & np.isnan(b)) if nan else a != b
    where = np.argwhere(differ)[0]
    if a.dtype.kind not in "iufb":
        return f"{name}: first at {place(where)}"
    diff = np.abs(a.astype(np.float64) - b.astype(np.float64))[differ]
    return (f"{name}: first at {place(where)}; max |diff| {np.max(diff):.3g} "
            f"({differ.sum()} values differ)")


def csv_numbers(path):
    """The header's columns and the rows as floats."""
    lines = path.read_text().splitlines()
    rows = [ln.split(",") for ln in lines[1:] if ln.strip()]
    return lines[0].split(","), np.array([[float(v) for v in r] for r in rows], dtype=np.float64)


def compare_run(a, b):
    """The first difference between run folders ``a`` and ``b``, or None."""
    names = lambda d: sorted(p.name for p in d.iterdir() if p.suffix in (".h5", ".csv"))
    if names(a) != names(b):
        return f"files {names(a)} vs {names(b)}"
    for name in names(a):
        if name.endswith(".csv"):
            (ha, va), (hb, vb) = csv_numbers(a / name), csv_numbers(b / name)
            row = lambda w: f"row {w[0]} ({ha[0]} {int(va[w[0], 0])}), {ha[w[1]]}"
            found = (f"{name}: columns {ha} vs {hb}" if ha != hb
                     else first_difference(name, va, vb, row))
        else:
            (ra, pa), (rb, _) = by_id(datasets(a / name)), by_id(datasets(b / name))
            found = (f"{name}: datasets {sorted(set(ra) ^ set(rb))} in one only"
                     if sorted(ra) != sorted(rb) else None)
            for key in sorted(ra):
                found = found or first_difference(f"{name} {key}", ra[key], rb[key], pa[key])
        if found:
            return found
    return None


def compare(args):
    a, b = Path(args.a), Path(args.b)
    in_a, in_b = ({str(p.relative_to(top)) for p in top.glob("*/*") if p.is_dir()}
                  for top in (a, b))
    failed = 0
    for run in sorted(in_a | in_b):
        if run not in in_a or run not in in_b:
            line = f"MISSING in {a if run not in in_a else b}"
        else:
            line = compare_run(a / run, b / run)
            line = f"DIFFERS {line}" if line else "OK"
        failed += not line.startswith("OK")
        print(f"{run:32} {line}", flush=True)
    print(f"{failed} run(s) differ" if failed else "all runs equal bit for bit")
    return 1 if failed else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="run every job file, then continue it from its checkpoint")
    rec.add_argument("outdir")
    rec.add_argument("--steps", type=int, default=None,
                     help="steps of every job (default: STEPS, per job)")
    rec.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    rec.add_argument("--threads", type=int, default=1, help="Numba threads per rank")
    rec.add_argument("--python", default=str(REPO / ".venv/bin/python"),
                     help="the Python that runs dd_sph (default: the repository's venv)")
    rec.add_argument("--pythonpath", default=None,
                     help="a checkout whose dd_sph/ and jobs/ are used (default: this one)")
    rec.add_argument("--restart-from", default=None, metavar="REFDIR",
                     help="continue from REFDIR's checkpoints instead of this record's")
    cmp = sub.add_parser("compare", help="compare two records bit for bit")
    cmp.add_argument("a")
    cmp.add_argument("b")
    args = ap.parse_args()
    return record(args) if args.command == "record" else compare(args)


if __name__ == "__main__":
    sys.exit(main())
