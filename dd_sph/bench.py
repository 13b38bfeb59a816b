"""Benchmark harness: ``python -m dd_sph.bench [--tiny] [--repeats N] [--only PATTERNS]
[--save] [--json FILE] [--lammps LMP] [--pysph PYTHON]``.

Prints one table and writes it as JSON. The cases:

* LAMMPS' ``bench/in.lj`` (fcc rho* = 0.8442, T* = 1.44, r_c = 2.5, skin 0.3, dt 0.005,
  NVE) at 32 000 and 256 000 atoms on 1 rank x 1 thread, 1 x 2 and 2 x 1, the last on the
  grids [2, 1, 1] (slabs) and [1, 2, 1]; each as ``in.lj`` is published (``neigh_modify
  every 20 check no``: ``neighbor.every = 20``, ``neighbor.check = false``) and as ``in.lj
  check`` (``every 1 check yes``, dd_sph's default); and a 1 000 188-atom memory run;
* the SPH dam break (h = 2 dx) and the same at PySPH's neighbour count (h = 2.6 dx) on
  1 x 1, 1 x 2 and 2 x 1, the granular column on 1 x 1 and 2 x 1 (its first 60 000 steps:
  the collapse);
* with PySPH, its example ``dam_break_3d`` (143 051 particles) against dd_sph's dam break at
  about the same particle and neighbour counts (h = 2.6 dx, 28 layers deep: 141 008), on
  1 thread and on 2 threads (PySPH with OpenMP);
* the JIT compile time: the wall time of a small LJ, SPH and granular run with an empty
  Numba cache, then again with the cache it filled.

Every run may write Python's bytecode cache (``PYTHONDONTWRITEBYTECODE`` is dropped from
its environment): with it set, as on some hosts, every start compiles dd_sph's modules
from source again (0.1-0.2 s), which no installed package does.

A row gives seconds per atom-step (per particle and force evaluation: dd_sph's symplectic
Euler evaluates the forces once a step), atom-steps/s, the parallel efficiency against
1 x 1 of the same case, peak resident memory per atom (the RSS of all ranks over atoms, and
the same above a 4 000-atom run, which is the interpreter and the compiled code) and the
time breakdown (``fused``: whole steps in one compiled call, ``Model.fused_steps``).

Each case runs ``--repeats`` times (default 3), alternated with its anchors: dd_sph,
anchor 1, anchor 2, dd_sph, ... and with the other layouts of the same case (1 x 1, 1 x 2,
2 x 1, 1 x 1, ...). A row shows the median over the repeats and their min-max; under it,
each anchor's median with its min-max, and the median and min-max of the ratios
dd_sph / anchor taken repeat by repeat; the efficiency is likewise the median and min-max
of the efficiencies taken repeat by repeat. The breakdown and memory are those of the median
run (the lower middle one for an even count). The JSON keeps every run's numbers.

Anchors:

* LAMMPS (``--lammps``, ``$DD_SPH_LMP``, ``lmp`` on the PATH, or ``.venv-bench/bin/lmp``
  from ``make bench-setup``) on the same in.lj: plain and ``-sf opt`` beside 1 x 1,
  ``-sf omp -pk omp 2`` beside 1 x 2, plain on the same ``processors`` grid beside 2 x 1.
  A variant whose package ``lmp -h`` does not list is shown as missing.
* PySPH 1.0b2 (``--pysph PYTHON``, ``$DD_SPH_PYSPH``, or ``.venv-pysph/bin/python`` from
  ``make bench-setup-pysph``): ``python -m pysph.examples.dam_break_3d --dx DX --max-steps N
  --disable-output`` (with ``--openmp`` and ``OMP_NUM_THREADS=2`` on 2 threads). Its time
  is the ``Run took`` it prints (the wall time of its solver; the set-up and the Cython
  compile of its equations are in ``Setup took``, outside) less the initial force evaluation
  (``Integrator.initial_acceleration`` in its ``profile_info.csv``): N steps of its EPEC
  integrator, two force evaluations each, each after a neighbour update. Seconds per particle
  and evaluation = that / (Total particles x 2 N), Total counting the fluid, the walls and
  the obstacle (dd_sph's count has the fluid and the walls).

``--only lj,sph`` runs the cases whose name (the table's case and PxT, as in ``lj in.lj
32000 2x1``, or ``jit compile``) contains one of the comma-separated patterns at the start
of a word (``sph dam break`` is not ``pysph dam break``). ``--save``
also writes ``benchmarks/results/YYYY-MM-DD-<commit>.txt`` (the command line, then the
table; the commit has a ``+`` when the tree has uncommitted changes) and ``.json``. Every
run is its own process (``mpiexec`` for 2 ranks), so memory and threads are its own.
``--tiny`` runs every case at a small size (the CI smoke run takes a few of them).
"""
import argparse
import json
import os
import re
import resource
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import NamedTuple

from .errors import UserError

ROOT = Path(__file__).resolve().parents[1]
JOBS = ROOT / "jobs"
NO_FILES = ['output.dir=""', "output.every=0", "checkpoint.every=0", "run.thermo_every=0"]
COARSE_DAM = ["fluid.dx=0.0028575", "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
              "box.edges=[0.28575, 0.142875, 0.0142875]"]  # a / 20, 5 layers deep


def pysph_neighbours(tiny):
    """The dam break with PySPH's neighbour count: its 3D dam break has a Wendland
    support of 2 x 1.3 dx, 80 neighbours on the starting lattice, where dd_sph's h = 2 dx
    has 32. Seven layers deep, so that the periodic depth holds twice the interaction range."""
    dx, z = (0.0028575, 0.0200025) if tiny else (0.00142875, 0.01000125)
    return dam(dx, z)


def dam(dx, z):
    """The dam break with h = 2.6 dx, spacing ``dx``, ``z`` deep (periodic)."""
    return [f"fluid.dx={dx}", "sph.h_over_dx=2.6", f"fluid.blocks[0].hi=[0.05715, 0.1143, {z}]",
            f"box.edges=[0.28575, 0.142875, {z}]"]


# PySPH's dam_break_3d (its --dx, --max-steps; 143 051 and 46 656 particles) and dd_sph's
# dam break at that count (h = 2.6 dx, a / 40, 28 and 9 layers deep: 141 008 and 45 324)
PYSPH = {False: (0.02, 20, dam(0.00142875, 0.040005), 100),
         True: (0.03, 5, dam(0.00142875, 0.01285875), 20)}


# ---------------------------------------------------------------------------- worker
def worker(spec):
    """Run one case in this process (under mpiexec for several ranks); rank 0 prints JSON."""
    from . import config
    from .simulation import Simulation

    cfg = config.load(spec["job"], NO_FILES + spec["overrides"])
    sim = Simulation(cfg, out=None, threads=spec["threads"])
    # compiles (or loads from the cache) everything a step calls, untimed: three steps, so
    # that a model that makes steps in one compiled call makes two so
    sim.run(3)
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
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return dict(env, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
                OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS=str(max(threads, 1)),
                OMP_NUM_THREADS=str(max(threads, 1)))


def _mpiexec():
    for name in (os.environ.get("DD_SPH_MPIEXEC"), "mpiexec.openmpi", "mpiexec"):
        if name and shutil.which(name):
            return shutil.which(name)
    raise SystemExit("no mpiexec found: set DD_SPH_MPIEXEC")


def run_case(job, overrides, steps, ranks, threads, env_extra=None):
    """One dd_sph run in a fresh process; returns the worker's record."""
    spec = json.dumps({"job": str(job), "overrides": overrides, "steps": steps,
                       "threads": threads})
    cmd = [sys.executable, "-m", "dd_sph.bench", "--worker", spec]
    if ranks > 1:
        cmd = [_mpiexec(), "-n", str(ranks), "--bind-to", "none"] + cmd
    env = _env(threads)
    env.update(env_extra or {})
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("BENCH ")), None)
    if r.returncode != 0 or line is None:
        raise RuntimeError(f"benchmark run failed (exit {r.returncode}: {' '.join(cmd[-4:])}):\n"
                           f"{r.stdout[-1000:]}{r.stderr[-2000:]}")
    return json.loads(line[6:])


# ---------------------------------------------------------------------------- LAMMPS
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


def _find(given, option, env, names, where):
    """The program ``given`` (which must exist), else the first of ``$env`` and ``names``."""
    if given:
        if not Path(given).is_file():
            raise UserError(f"{option} {given}: no such file (omit it to look in {where})")
        return Path(given)
    for name in (os.environ.get(env), *names):
        if name and Path(name).is_file():
            return Path(name)
    return None


def find_lammps(given=None):
    return _find(given, "--lammps", "DD_SPH_LMP",
                 [shutil.which("lmp"), ROOT / ".venv-bench" / "bin" / "lmp"],
                 "$DD_SPH_LMP, on the PATH and in .venv-bench/bin")


def lammps_packages(lmp):
    """The packages ``lmp -h`` lists as installed."""
    out = subprocess.run([str(lmp), "-h"], capture_output=True, text=True, timeout=60).stdout
    block = re.search(r"Installed packages:\s*\n\n?(.*?)\n\n", out, re.S)
    return set(block.group(1).split()) if block else set()


def lammps_variants(ranks, threads, packages):
    """The LAMMPS runs beside a dd_sph case: (label, suffix, why it is missing or None)."""
    if threads > 1:
        variants = [(f"LAMMPS -sf omp -pk omp {threads}", "omp", "OPENMP")]
    else:
        variants = [("LAMMPS", None, None)] + ([("LAMMPS -sf opt", "opt", "OPT")] if ranks == 1
                                               else [])
    return [(label, suffix, None if need is None or need in packages
             else f"this lmp has no {need} package")
            for label, suffix, need in variants]


def run_lammps(lmp, cells, steps, ranks, threads, check, folder, grid=None, suffix=None):
    """LAMMPS on in.lj (its own mpiexec, from its venv), on the processor grid ``grid``
    (default: LAMMPS' own choice), with the accelerator ``suffix`` (``opt``, ``omp``)."""
    inp = Path(folder) / "in.lj"
    inp.write_text(IN_LJ)
    every, chk = ("1", "yes") if check else ("20", "no")
    cmd = [str(lmp), "-in", str(inp), "-log", "none", "-var", "xx", str(cells),
           "-var", "n", str(steps), "-var", "every", every, "-var", "check", chk]
    for name, p in zip(("px", "py", "pz"), grid or ()):
        cmd += ["-var", name, str(p)]
    cmd += {"opt": ["-sf", "opt"],
            "omp": ["-sf", "omp", "-pk", "omp", str(threads)]}.get(suffix, [])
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
    return {"s_per_step": loop / (n * natoms), "natoms": natoms, "steps": n, "loop": loop}


# ---------------------------------------------------------------------------- PySPH
def find_pysph(given=None):
    return _find(given, "--pysph", "DD_SPH_PYSPH", [ROOT / ".venv-pysph" / "bin" / "python"],
                 "$DD_SPH_PYSPH and .venv-pysph/bin/python")


def run_pysph(python, dx, steps, threads, folder):
    """PySPH's dam_break_3d: seconds per particle and force evaluation of its N steps (two
    evaluations each): its ``Run took`` less its initial evaluation (profile_info.csv)."""
    out = Path(folder) / "pysph"
    cmd = [str(python), "-m", "pysph.examples.dam_break_3d", "--dx", str(dx), "--max-steps",
           str(steps), "--disable-output", "-d", str(out)]
    cmd += ["--openmp"] if threads > 1 else []
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(threads), timeout=3600,
                       cwd=folder)
    counts = dict(re.findall(r"^ +(\w+): (\d+)$", r.stdout, re.M))
    took = dict(re.findall(r"^(Setup|Run) took: ([0-9.eE+-]+) secs", r.stdout, re.M))
    if r.returncode != 0 or "Total" not in counts or len(took) != 2:
        raise RuntimeError(f"PySPH failed: {r.stdout[-1000:]}{r.stderr[-2000:]}")
    profile = (out / "profile_info.csv").read_text()
    initial = float(re.search(r",Integrator\.initial_acceleration,1,([0-9.eE+-]+)", profile)[1])
    natoms, run = int(counts["Total"]), float(took["Run"])
    return {"s_per_step": (run - initial) / (natoms * 2 * steps), "natoms": natoms,
            "fluid": int(counts["fluid"]), "steps": steps, "evaluations": 2 * steps,
            "run": run, "initial_evaluation": initial, "setup": float(took["Setup"])}


# ---------------------------------------------------------------------------- cases
class Case(NamedTuple):
    name: str
    ranks: int
    threads: int
    run: object  # () -> the dd_sph record of one run (see _rates)
    anchors: list  # (label, () -> {"s_per_step", "natoms", ...} or None, why it is missing)

    @property
    def key(self):
        """What --only looks in: the table's case and PxT (both grids of 2 x 1 share it)."""
        return f"{self.name} {self.ranks}x{self.threads}"


def _dd(job, sets, steps, ranks, threads):
    return _rates(run_case(job, sets, steps, ranks, threads))


def cases(tiny, lmp, pysph, folder):
    """Every case of the table, in its order, with its anchors."""
    out = []
    packages = lammps_packages(lmp) if lmp else set()
    layouts = [(1, 1, None), (1, 2, None), (2, 1, (2, 1, 1)), (2, 1, (1, 2, 1))]
    for cells, steps in [(8, 20)] if tiny else [(20, 1000), (40, 100)]:
        for ranks, threads, grid in layouts:
            for check in (False, True):
                sets = [f"system.cells=[{cells}, {cells}, {cells}]",
                        "neighbor.every=1" if check else "neighbor.every=20",
                        f"neighbor.check={'true' if check else 'false'}"]
                sets += [f"decomposition.grid={list(grid)}"] if grid else []
                variants = lammps_variants(ranks, threads, packages) if lmp else []
                anchors = [(label, None if why else partial(run_lammps, lmp, cells, steps, ranks,
                                                            threads, check, folder, grid, suffix),
                            why) for label, suffix, why in variants]
                run = partial(_dd, JOBS / "lj_melt.toml", sets, steps, ranks, threads)
                out.append(Case(f"lj in.lj{' check' if check else ''} {4 * cells ** 3}", ranks,
                                threads, run, anchors))
    if not tiny:
        out.append(Case(f"lj memory {4 * 63 ** 3}", 1, 1,
                        partial(_dd, JOBS / "lj_melt.toml", ["system.cells=[63, 63, 63]"], 10,
                                1, 1), []))
    others = [("sph dam break", JOBS / "dam_break.toml",
               ["run.time=0.0"] + (COARSE_DAM if tiny else []), 20 if tiny else 300),
              ("sph h=2.6dx", JOBS / "dam_break.toml",
               ["run.time=0.0"] + pysph_neighbours(tiny), 20 if tiny else 300),
              ("granular column", JOBS / "granular_column.toml", ["run.time=0.0"],
               200 if tiny else 60000)]  # (the collapse to t = 0.3 s)
    for name, job, sets, steps in others:
        # SPH also on 2 threads (its passes are threaded); a grain has too few pairs
        layouts = [(1, 1), (2, 1)] if name.startswith("granular") else [(1, 1), (1, 2), (2, 1)]
        for ranks, threads in layouts:
            out.append(Case(name, ranks, threads, partial(_dd, job, sets, steps, ranks, threads),
                            []))
    if pysph:
        dx, pysph_steps, sets, steps = PYSPH[tiny]
        for threads in (1, 2):
            out.append(Case("pysph dam break", 1, threads,
                            partial(_dd, JOBS / "dam_break.toml", ["run.time=0.0"] + sets,
                                    steps, 1, threads),
                            [(f"PySPH{' --openmp' if threads > 1 else ''}",
                              partial(run_pysph, pysph, dx, pysph_steps, threads, folder),
                              None)]))
    return out


def select(keys, only, hint=""):
    """The keys that contain one of the comma-separated patterns ``only`` at the start of
    a word (all if None)."""
    if only is None:
        return list(keys)
    patterns = [p.strip() for p in only.split(",") if p.strip()]

    def matches(p, k):
        return k.startswith(p) or f" {p}" in k

    unmatched = [p for p in patterns if not any(matches(p, k) for k in keys)] or (
        [] if patterns else [""])
    if unmatched:
        raise UserError(f"--only {only}: {', '.join(map(repr, unmatched))} matches no case{hint}; "
                        f"the cases are: {'; '.join(keys)}")
    return [k for k in keys if any(matches(p, k) for p in patterns)]


# ---------------------------------------------------------------------------- measure
def measure(selected, repeats):
    """The rows of the cases ``selected``: each run ``repeats`` times, alternated with its
    anchors and with the other layouts of its case (1 x 1, 1 x 2, 2 x 1, 1 x 1, ...: the
    efficiency is a ratio of two of them), and summed up by :func:`summarize`."""
    groups = {}
    for case in selected:
        groups.setdefault(case.name, []).append(case)
    done = {}
    for group in groups.values():
        for case in group:
            done[id(case)] = ([], [[] for _ in case.anchors])
        for _ in range(repeats):
            for case in group:
                runs, anchor_runs = done[id(case)]
                runs.append(case.run())
                for (_, run, _), out in zip(case.anchors, anchor_runs):
                    if run:  # right after: the same load on the machine
                        out.append(run())
    rows = []
    for case in selected:
        runs, anchor_runs = done[id(case)]
        rows.append(summarize(case.name, case.ranks, case.threads, runs,
                              [(label, recs, why)
                               for (label, _, why), recs in zip(case.anchors, anchor_runs)]))
    lj = [row for row in rows if row["case"].startswith("lj")]
    if lj:
        base = _dd(JOBS / "lj_melt.toml", ["system.cells=[10, 10, 10]"], 2, 1, 1)["rss"]
        for row in lj:
            row["rss_above_small_per_atom"] = (row["rss"] - base) / row["natoms"]
    _efficiencies(rows)
    return rows


def _stats(values):
    """The median of ``values`` and their [min, max]."""
    return statistics.median(values), [min(values), max(values)]


def summarize(name, ranks, threads, runs, anchors=()):
    """A row from the dd_sph records of the repeats (see :func:`_rates`) and, for each anchor,
    (label, its records in the same order, why it is missing or None). The breakdown and
    memory are the median run's; every record is kept under ``repeats``."""
    s = [r["s_per_step"] for r in runs]
    row = {**sorted(runs, key=lambda r: r["s_per_step"])[(len(runs) - 1) // 2],
           "case": name, "ranks": ranks, "threads": threads, "repeats": runs, "anchors": []}
    row["s_per_step"], row["spread"] = _stats(s)
    row["steps_per_s"] = 1.0 / row["s_per_step"]
    for label, recs, why in anchors:
        if why:
            row["anchors"].append({"label": label, "missing": why})
            continue
        a = [r["s_per_step"] for r in recs]
        ratio, ratio_spread = _stats([d / x for d, x in zip(s, a)])
        row["anchors"].append({"label": label, "natoms": recs[0]["natoms"],
                               "s_per_step": _stats(a)[0], "spread": _stats(a)[1],
                               "ratio": ratio, "ratio_spread": ratio_spread, "repeats": recs})
    return row


def compile_times(repeats):
    """Wall time of a small LJ, SPH and granular run each on an empty, then a warm cache."""
    runs = []
    for _ in range(repeats):
        run = {}
        with tempfile.TemporaryDirectory() as cache:
            for state in ("cold", "warm"):
                t0 = time.perf_counter()
                for job, sets in _small_jobs():
                    run_case(job, sets, 2, 1, 1, {"NUMBA_CACHE_DIR": cache})
                run[state] = time.perf_counter() - t0
        runs.append(run)
    out = {"repeats": runs}
    for state in ("cold", "warm"):
        out[state], out[f"{state}_spread"] = _stats([r[state] for r in runs])
    return out


def _small_jobs():
    return [(JOBS / "lj_melt.toml", ["system.cells=[4, 4, 4]"]),
            (JOBS / "dam_break.toml", COARSE_DAM + ["run.time=0.0"]),
            (JOBS / "granular_column.toml", ["run.time=0.0"])]


def _rates(rec):
    loop, steps, n = rec["loop"], rec["steps"], rec["natoms"]
    per = loop / max(steps * n, 1)
    sec = rec["sections"]
    return {"natoms": n, "steps": steps, "grid": rec["grid"], "loop": loop, "s_per_step": per,
            "steps_per_s": 1.0 / per if per > 0 else 0.0, "rss": rec["rss"],
            "rss_per_atom": rec["rss"] / n, "builds": rec["builds"],
            "breakdown": {k: 100.0 * v / loop if loop > 0 else 0.0 for k, v in sec.items()}}


def _efficiencies(rows):
    """Parallel efficiency t(1 x 1) / (P t(P)) against the 1 x 1 row of the same case: the
    median (and min-max) of the efficiencies of the alternated repeats taken in turn
    (:func:`measure`), or of the two medians for rows without as many repeats."""
    for row in rows:
        ref = next((r for r in rows if r["case"] == row["case"] and r["ranks"] == 1
                    and r["threads"] == 1), None)
        workers = row["ranks"] * row["threads"]
        if ref is None:
            continue
        mine, theirs = row.get("repeats", []), ref.get("repeats", [])
        pairs = (list(zip(theirs, mine)) if mine and len(mine) == len(theirs) else
                 [(ref, row)])
        row["efficiency"], row["efficiency_spread"] = _stats(
            [a["s_per_step"] / (workers * b["s_per_step"]) for a, b in pairs])


# ---------------------------------------------------------------------------- table
def _spread(value, spread):
    """``3.37e-07 (3.30-3.52)``: the median and its min-max, in the median's power of ten."""
    text = f"{value:.2e}"
    scale = 10.0 ** int(text.split("e")[1])
    return f"{text} ({spread[0] / scale:.2f}-{spread[1] / scale:.2f})"


def _percent(value, spread):
    """``71% (68-75)``: an efficiency and its min-max, in per cent."""
    return f"{100 * value:.0f}% ({100 * spread[0]:.0f}-{100 * spread[1]:.0f})"


def _ratio(value, spread):
    return f"{value:.2f} ({spread[0]:.2f}-{spread[1]:.2f})"


def table(result):
    lines = [f"{'case':<24}{'PxT':>5}{'grid':>7}{'atoms':>9}{'s/atom-step (min-max)':>23}"
             f"{'atom-steps/s':>13}{'eff (min-max)':>15}{'B/atom':>8}{'above':>7}{'pair%':>7}"
             f"{'neigh%':>7}{'comm%':>7}{'fused%':>7}{'other%':>7}{'ratio (min-max)':>19}"]
    for r in result["rows"]:
        b = r["breakdown"]
        eff = (f"{_percent(r['efficiency'], r['efficiency_spread']):>15}" if "efficiency" in r
               else f"{'':>15}")
        above = r.get("rss_above_small_per_atom", float("nan"))
        lines.append(f"{r['case']:<24}{r['ranks']:>3}x{r['threads']:<1}"
                     f"{','.join(map(str, r['grid'])):>7}{r['natoms']:>9}"
                     f"{_spread(r['s_per_step'], r['spread']):>23}{r['steps_per_s']:13.4g}{eff}"
                     f"{r['rss_per_atom']:8.0f}{above:7.0f}{b['pair']:7.1f}{b['neigh']:7.1f}"
                     f"{b['comm']:7.1f}{b.get('fused', 0.0):7.1f}{b['other'] + b['output']:7.1f}")
        for a in r["anchors"]:
            if "missing" in a:
                lines.append(f"  {a['label']:<34}missing: {a['missing']}")
                continue
            lines.append(f"  {a['label']:<34}{a['natoms']:>9}"
                         f"{_spread(a['s_per_step'], a['spread']):>23}"
                         f"{1.0 / a['s_per_step']:13.4g}{'':>65}"
                         f"{_ratio(a['ratio'], a['ratio_spread']):>19}")
    lines.append(f"medians of {result['repeats']} runs (min-max); under a row, its anchors run "
                 "alternately with it; ratio: dd_sph's time over the anchor's, run by run; "
                 "eff: against 1x1, the layouts of a case alternated, run by run")
    c = result["compile"]
    if c:
        lines.append(f"JIT compile (small LJ + SPH + granular runs, wall): cold cache "
                     f"{c['cold']:.1f} s ({c['cold_spread'][0]:.1f}-{c['cold_spread'][1]:.1f}), "
                     f"warm cache {c['warm']:.1f} s "
                     f"({c['warm_spread'][0]:.1f}-{c['warm_spread'][1]:.1f})")
    lines.append(f"LAMMPS: {result['lammps']}" if result["lammps"]
                 else "no LAMMPS rows: make bench-setup (or --lammps LMP)")
    lines.append(f"PySPH: {result['pysph']} (dam_break_3d; its s/atom-step is per particle and "
                 "force evaluation, two per EPEC step)" if result["pysph"]
                 else "no PySPH rows: make bench-setup-pysph (or --pysph PYTHON)")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- main
def _commit():
    """The short commit of the tree, with ``+`` when it has uncommitted changes."""
    def git(*args):
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True,
                              text=True).stdout.strip()
    return (git("rev-parse", "--short", "HEAD") or "unknown") + (
        "+" if git("status", "--porcelain", "--untracked-files=no") else "")


def save(text, result):
    """benchmarks/results/YYYY-MM-DD-<commit>.txt and .json (-2, -3, ... when taken)."""
    base = ROOT / "benchmarks" / "results" / f"{time.strftime('%Y-%m-%d')}-{result['commit']}"
    stem, n = str(base), 1
    while Path(stem + ".txt").exists() or Path(stem + ".json").exists():
        n += 1
        stem = f"{base}-{n}"
    Path(stem + ".txt").write_text(text + "\n")
    Path(stem + ".json").write_text(json.dumps(result, indent=1))
    return stem


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m dd_sph.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--tiny", action="store_true", help="the CI smoke-run sizes")
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs of each case, alternated with its anchors (default 3)")
    ap.add_argument("--only", help="comma-separated patterns: run the cases whose name "
                                   "(case and PxT, or 'jit compile') contains one at the "
                                   "start of a word")
    ap.add_argument("--json", default="bench.json", help="where to write the table as JSON")
    ap.add_argument("--save", action="store_true",
                    help="also write benchmarks/results/YYYY-MM-DD-<commit>.txt and .json")
    ap.add_argument("--lammps", help="path of the LAMMPS `lmp` binary")
    ap.add_argument("--pysph", help="the python of a PySPH 1.0b2 install")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(json.loads(args.worker))
        return 0
    command = "python -m dd_sph.bench " + shlex.join(sys.argv[1:] if argv is None else argv)
    try:
        if args.repeats < 1:
            raise UserError(f"--repeats {args.repeats}: runs of each case must be >= 1")
        lmp, pysph = find_lammps(args.lammps), find_pysph(args.pysph)
        result = {"command": command, "commit": _commit(),
                  "date": time.strftime("%Y-%m-%d %H:%M:%S"), "cpus": os.cpu_count(),
                  "tiny": args.tiny, "repeats": args.repeats,
                  "lammps": str(lmp) if lmp else None, "pysph": str(pysph) if pysph else None}
        with tempfile.TemporaryDirectory() as folder:
            todo = cases(args.tiny, lmp, pysph, folder)
            hint = "" if pysph else " (the PySPH rows need make bench-setup-pysph or --pysph)"
            keys = select(list(dict.fromkeys(c.key for c in todo)) + ["jit compile"],
                          args.only, hint)
            result["rows"] = measure([c for c in todo if c.key in keys], args.repeats)
        result["compile"] = compile_times(args.repeats) if "jit compile" in keys else None
    except UserError as e:
        print(f"ERROR: {e}", file=sys.stderr)
        return 2
    text = table(result)
    print(text)
    Path(args.json).write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json}")
    if args.save:
        stem = save(f"command: {command}\ncommit {result['commit']}, {result['date']}, "
                    f"{result['cpus']} cpus\n{text}", result)
        print(f"wrote {stem}.txt and .json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
