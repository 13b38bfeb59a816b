"""Benchmark harness: ``python -m dd_sph.bench [--tiny] [--json FILE] [--lammps LMP]``.

Prints one table and writes it as JSON:

* LAMMPS' ``bench/in.lj`` (fcc rho* = 0.8442, T* = 1.44, r_c = 2.5, skin 0.3, dt 0.005,
  NVE) at 32 000 and 256 000 atoms on 1 rank x 1 thread, 1 rank x 2 threads and
  2 ranks x 1 thread, the last as the grids [2, 1, 1] (slabs) and [1, 2, 1] side by
  side: seconds per atom-step, atom-steps/s, parallel efficiency against
  1 x 1 of the same size, peak resident memory per atom (RSS of all ranks over atoms,
  and the same above a 4 000-atom run, which is the interpreter and the compiled code),
  and the time breakdown;
* the SPH dam break and the granular column on 1 and 2 ranks: particle-steps/s;
* each LJ case twice: as ``in.lj`` is published (``neigh_modify every 20 check no``, in
  dd_sph ``neighbor.every = 20``, ``neighbor.check = false``) and as ``in.lj check`` with
  the displacement check every step (``every 1 check yes``, dd_sph's default);
* with LAMMPS (``--lammps``, ``$DD_SPH_LMP``, ``lmp`` on the PATH, or ``.venv-bench/bin/lmp``
  from ``make bench-setup``), the same LJ run by LAMMPS right after each dd_sph run, and
  the ratio of their seconds per atom-step, pair by pair;
* the JIT compile time: the wall time of a small run with an empty Numba cache, and again
  with the cache it filled.

Every run is its own process (``mpiexec`` for 2 ranks), so memory and threads are its own.
``--tiny`` runs everything at a size that finishes in about a minute (the CI smoke run).
"""
import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .errors import UserError

JOBS = Path(__file__).resolve().parents[1] / "jobs"
NO_FILES = ['output.dir=""', "output.every=0", "checkpoint.every=0", "run.thermo_every=0"]
COARSE_DAM = ["fluid.dx=0.0028575", "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
              "box.edges=[0.28575, 0.142875, 0.0142875]"]  # a / 20, 5 layers deep


def pysph_neighbours(tiny):
    """The dam break with PySPH's neighbour count: its 3D dam break has a Wendland
    support of 2 x 1.3 dx, about 74 neighbours, where dd_sph's h = 2 dx has 34. Seven
    layers deep, so that the periodic depth holds twice the interaction range."""
    dx, z = (0.0028575, 0.0200025) if tiny else (0.00142875, 0.01000125)
    return [f"fluid.dx={dx}", "sph.h_over_dx=2.6", f"fluid.blocks[0].hi=[0.05715, 0.1143, {z}]",
            f"box.edges=[0.28575, 0.142875, {z}]"]

IN_LJ = """\
# LAMMPS bench/in.lj: 3d Lennard-Jones melt
variable        xx index 20
variable        n index 100
variable        every index 20
variable        check index no
variable        px index *
variable        py index *
variable        pz index *
processors      ${px} ${py} ${pz}
units           lj
atom_style      atomic
lattice         fcc 0.8442
region          box block 0 ${xx} 0 ${xx} 0 ${xx}
create_box      1 box
create_atoms    1 box
mass            1 1.0
velocity        all create 1.44 87287 loop geom
pair_style      lj/cut 2.5
pair_coeff      1 1 1.0 1.0 2.5
neighbor        0.3 bin
neigh_modify    delay 0 every ${every} check ${check}
fix             1 all nve
run             $n
"""


# ---------------------------------------------------------------------------- worker
def worker(spec):
    """Run one case in this process (under mpiexec for several ranks); rank 0 prints JSON."""
    from . import config
    from .simulation import Simulation

    cfg = config.load(spec["job"], NO_FILES + spec["overrides"])
    sim = Simulation(cfg, out=None, threads=spec["threads"])
    sim.run(2)  # compiles (or loads from the cache) everything a step calls, untimed
    sim.run(spec["steps"])  # (run() restarts the timers)
    per_rank = sim.comm.gather((sim.timers.breakdown(), sim.timers.loop))
    loop = sim.comm.max(sim.timers.loop)
    rss = sim.comm.gather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    if sim.comm.rank == 0:
        # each rank's shares of its own loop, averaged, in seconds of the slowest loop: the
        # sections add up to the loop even when a rank's loop ended later than another's
        sections = {k: loop * sum(d[k] / max(t, 1e-300) for d, t in per_rank) / len(per_rank)
                    for k in per_rank[0][0]}
        print("BENCH " + json.dumps({"loop": loop, "steps": spec["steps"], "natoms": sim.natoms,
                                     "sections": sections, "rss": sum(rss),
                                     "builds": sim.neighbors.builds,
                                     "grid": list(sim.decomposition.grid)}), flush=True)


def _env(threads):
    return dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
                OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS=str(max(threads, 1)),
                OMP_NUM_THREADS=str(max(threads, 1)))


def _mpiexec():
    for name in (os.environ.get("DD_SPH_MPIEXEC"), "mpiexec.openmpi", "mpiexec"):
        if name and shutil.which(name):
            return shutil.which(name)
    raise SystemExit("no mpiexec found: set DD_SPH_MPIEXEC")


def run_case(job, overrides, steps, ranks, threads, env_extra=None):
    """One dd_sph run in a fresh process; returns the worker's record and the wall time."""
    spec = json.dumps({"job": str(job), "overrides": overrides, "steps": steps,
                       "threads": threads})
    cmd = [sys.executable, "-m", "dd_sph.bench", "--worker", spec]
    if ranks > 1:
        cmd = [_mpiexec(), "-n", str(ranks), "--bind-to", "none"] + cmd
    env = _env(threads)
    env.update(env_extra or {})
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    wall = time.perf_counter() - t0
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("BENCH ")), None)
    if r.returncode != 0 or line is None:
        raise RuntimeError(f"benchmark run failed (exit {r.returncode}: {' '.join(cmd[-4:])}):\n"
                           f"{r.stdout[-1000:]}{r.stderr[-2000:]}")
    return json.loads(line[6:]), wall


# ---------------------------------------------------------------------------- LAMMPS
def find_lammps(given=None):
    """The ``lmp`` to compare with: the one given (which must exist), else the first found."""
    if given:
        if not Path(given).is_file():
            raise UserError(f"--lammps {given}: no such file (omit it to look for lmp on the "
                            "PATH, in $DD_SPH_LMP or in .venv-bench/bin)")
        return Path(given)
    root = Path(__file__).resolve().parents[1]
    for name in (os.environ.get("DD_SPH_LMP"), shutil.which("lmp"),
                 root / ".venv-bench" / "bin" / "lmp"):
        if name and Path(name).is_file():
            return Path(name)
    return None


def run_lammps(lmp, cells, steps, ranks, threads, check, folder, grid=None):
    """Seconds per atom-step of LAMMPS on in.lj (its own mpiexec, from its venv), on the
    processor grid ``grid`` (default: LAMMPS' own choice)."""
    inp = Path(folder) / "in.lj"
    inp.write_text(IN_LJ)
    every, chk = ("1", "yes") if check else ("20", "no")
    cmd = [str(lmp), "-in", str(inp), "-log", "none", "-var", "xx", str(cells),
           "-var", "n", str(steps), "-var", "every", every, "-var", "check", chk]
    for name, p in zip(("px", "py", "pz"), grid or ()):
        cmd += ["-var", name, str(p)]
    if threads > 1:
        cmd += ["-sf", "omp", "-pk", "omp", str(threads)]
    if ranks > 1:
        mpi = lmp.parent / "mpiexec"
        cmd = [str(mpi if mpi.exists() else "mpiexec"), "-n", str(ranks)] + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(threads), timeout=3600,
                       cwd=folder)
    m = re.search(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms",
                  r.stdout)
    if r.returncode != 0 or not m:
        raise RuntimeError(f"LAMMPS failed: {r.stdout[-1000:]}{r.stderr[-1000:]}")
    loop, n, natoms = float(m.group(1)), int(m.group(2)), int(m.group(3))
    return loop / (n * natoms)


# ---------------------------------------------------------------------------- table
def lj_cases(tiny):
    sizes = [(8, 20)] if tiny else [(20, 1000), (40, 100)]  # (cells per edge, steps)
    layouts = [(1, 1, None), (1, 2, None), (2, 1, (2, 1, 1)), (2, 1, (1, 2, 1))]
    return [(c, s, r, t, g) for c, s in sizes for r, t, g in layouts]


def compile_times():
    """Wall time of a small LJ, SPH and granular run each on an empty, then a warm cache."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        for state in ("cold", "warm"):
            t0 = time.perf_counter()
            for job, sets in _small_jobs():
                run_case(job, sets, 2, 1, 1, {"NUMBA_CACHE_DIR": cache})
            out[state] = time.perf_counter() - t0
    return out


def _small_jobs():
    return [(JOBS / "lj_melt.toml", ["system.cells=[4, 4, 4]"]),
            (JOBS / "dam_break.toml", COARSE_DAM + ["run.time=0.0"]),
            (JOBS / "granular_column.toml", ["run.time=0.0"])]


def measure(tiny=False, lammps=None, repeat=1):
    rows = []
    lmp = find_lammps(lammps)
    with tempfile.TemporaryDirectory() as folder:
        for cells, steps, ranks, threads, grid in lj_cases(tiny):
            for check in (False, True):
                sets = [f"system.cells=[{cells}, {cells}, {cells}]",
                        "neighbor.every=1" if check else "neighbor.every=20",
                        f"neighbor.check={'true' if check else 'false'}"]
                sets += [f"decomposition.grid={list(grid)}"] if grid else []
                for _ in range(repeat):
                    rec, _ = run_case(JOBS / "lj_melt.toml", sets, steps, ranks, threads)
                    row = {"case": f"lj in.lj{' check' if check else ''} {rec['natoms']}",
                           "ranks": ranks, "threads": threads, **_rates(rec)}
                    if lmp is not None:  # right after: the same load on the machine
                        row["lammps"] = run_lammps(lmp, cells, steps, ranks, threads, check,
                                                   folder, grid)
                        row["lammps_ratio"] = row["s_per_step"] / row["lammps"]
                    rows.append(row)
        small, _ = run_case(JOBS / "lj_melt.toml", ["system.cells=[10, 10, 10]"], 2, 1, 1)
        base = small["rss"]
        for row in rows:
            row["rss_above_small_per_atom"] = (row["rss"] - base) / row["natoms"]
        if not tiny:
            rec, _ = run_case(JOBS / "lj_melt.toml", ["system.cells=[63, 63, 63]"], 10, 1, 1)
            rows.append({"case": f"lj memory {rec['natoms']}", "ranks": 1, "threads": 1,
                         **_rates(rec), "rss_above_small_per_atom": (rec["rss"] - base) / rec["natoms"]})
        others = [("sph dam break", JOBS / "dam_break.toml",
                   ["run.time=0.0"] + (COARSE_DAM if tiny else []), 20 if tiny else 300),
                  ("sph h=2.6dx", JOBS / "dam_break.toml",
                   ["run.time=0.0"] + pysph_neighbours(tiny), 20 if tiny else 300),
                  ("granular column", JOBS / "granular_column.toml", ["run.time=0.0"],
                   200 if tiny else 5000)]
        for name, job, sets, steps in others:
            for ranks in (1, 2):
                rec, _ = run_case(job, sets, steps, ranks, 1)
                rows.append({"case": f"{name} {rec['natoms']}", "ranks": ranks, "threads": 1,
                             **_rates(rec)})
    _efficiencies(rows)
    return {"rows": rows, "compile": compile_times(), "lammps": str(lmp) if lmp else None,
            "tiny": tiny, "date": time.strftime("%Y-%m-%d %H:%M:%S"),
            "cpus": os.cpu_count()}


def _rates(rec):
    loop, steps, n = rec["loop"], rec["steps"], rec["natoms"]
    per = loop / max(steps * n, 1)
    sec = rec["sections"]
    return {"natoms": n, "steps": steps, "grid": rec["grid"], "loop": loop, "s_per_step": per,
            "steps_per_s": 1.0 / per if per > 0 else 0.0, "rss": rec["rss"],
            "rss_per_atom": rec["rss"] / n, "builds": rec["builds"],
            "breakdown": {k: 100.0 * v / loop if loop > 0 else 0.0 for k, v in sec.items()}}


def _efficiencies(rows):
    """Parallel efficiency t(1 x 1) / (P t(P)) against the 1 x 1 row of the same case."""
    for row in rows:
        ref = next((r for r in rows if r["case"] == row["case"] and r["ranks"] == 1
                    and r["threads"] == 1), None)
        workers = row["ranks"] * row["threads"]
        if ref is not None:
            row["efficiency"] = ref["s_per_step"] / (workers * row["s_per_step"])


def table(result):
    head = (f"{'case':<26}{'PxT':>5}{'grid':>7}{'s/atom-step':>13}{'atom-steps/s':>14}{'eff':>7}"
            f"{'B/atom':>9}{'above':>8}{'pair%':>7}{'neigh%':>7}{'comm%':>7}{'other%':>7}")
    if result["lammps"]:
        head += f"{'LAMMPS':>11}{'ratio':>7}"
    lines = [head]
    for r in result["rows"]:
        b = r["breakdown"]
        eff = f"{100 * r['efficiency']:6.0f}%" if "efficiency" in r else f"{'':>7}"
        above = r.get("rss_above_small_per_atom")
        line = (f"{r['case']:<26}{r['ranks']}x{r['threads']:<3}{','.join(map(str, r['grid'])):>7}"
                f"{r['s_per_step']:13.3e}"
                f"{r['steps_per_s']:14.4g}{eff}{r['rss_per_atom']:9.0f}"
                f"{above if above is not None else float('nan'):8.0f}"
                f"{b['pair']:7.1f}{b['neigh']:7.1f}{b['comm']:7.1f}"
                f"{b['other'] + b['output']:7.1f}")
        if "lammps" in r:
            line += f"{r['lammps']:11.3e}{r['lammps_ratio']:7.2f}"
        lines.append(line)
    c = result["compile"]
    lines.append(f"JIT compile (small LJ + SPH + granular runs, wall): cold cache {c['cold']:.1f} s, "
                 f"warm cache {c['warm']:.1f} s")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m dd_sph.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--tiny", action="store_true", help="smoke-run sizes (about a minute)")
    ap.add_argument("--json", default="bench.json", help="where to write the table as JSON")
    ap.add_argument("--lammps", help="path of the LAMMPS `lmp` binary")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each LJ case")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(json.loads(args.worker))
        return 0
    try:
        if args.repeat < 1:
            raise UserError(f"--repeat {args.repeat}: runs of each case must be >= 1")
        result = measure(args.tiny, args.lammps, args.repeat)
    except UserError as e:
        print(f"ERROR: {e}", file=sys.stderr)
        return 2
    print(table(result))
    Path(args.json).write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
