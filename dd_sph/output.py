"""``Output``: the files of a run, each written when its trigger fires.

    thermo rows      every ``run.thermo_every`` steps and at the end: printed on rank 0,
                     appended to ``thermo.csv`` and kept in ``Simulation.history``
    trajectory       every ``output.every`` steps and at the end (H5MD, collective; with
                     ``output.gsd`` also GSD, gathered on rank 0)
    checkpoint       every ``checkpoint.every`` steps and at the end of the job; it closes
                     the trajectory segment and indexes the segments in ``trajectory.xmf``
    each run         a thermo row at its first and last step; ``timing.txt``
    end of the job   (``Simulation.close``) the last frame and a checkpoint; what the
                     model makes of the whole job (the dam-break front against Martin &
                     Moyce, ``dam_break.column_width``)

Calling ``Simulation.run`` again continues the same trajectory segment: frames and
checkpoints fall on their periods, so five runs of 100 steps write what one of 500 does.

File work that rank 0 does alone shares its outcome with every rank (``Comm.on_rank0``),
so a fault there (no space, no permission, a folder in use) stops them all with its
message.
"""
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import thermo
from .errors import OutputError, UserError
from .io.folder import clear, hold, summary, write_text
from .io.observables import ThermoCSV
from .particles import BASE_FIELDS
from .progress import Progress, clock


def output_folder(comm, out):
    """The output folder (rank 0's, when a rank was started elsewhere), created and
    locked by rank 0: one run at a time writes into it. None without ``output.dir``."""
    if not out:
        return None
    cwd = comm.bcast(os.getcwd())
    folder = Path(out) if os.getcwd() == cwd else Path(cwd) / out
    comm.on_rank0(lambda: hold(folder))
    return folder


class Output:
    """The run's files in ``folder`` (None: no files), for the simulation ``sim``; a
    restart (``restarted``) continues the trajectory at ``segment``."""

    def __init__(self, sim, folder, segment, restarted):
        self.sim = sim
        self.comm = sim.comm
        self.cfg = sim.cfg.output
        self.folder = folder
        self.writers, self.trajectory, self.gsd, self.segment = [], None, None, segment
        self.last_row = self.last_frame = sim.step if restarted else -1
        self.started = False  # a run has begun
        self.last_checkpoint = sim.step if restarted else -1
        if folder is None:
            return

        def prepare():
            removed = clear(folder, segment if restarted else None)
            if removed and sim.out:
                print(f"Removed from {folder}/ the files of an earlier run: "
                      f"{summary(removed)}", file=sim.out, flush=True)
            csv = ThermoCSV(folder, append=restarted)
            if restarted:
                csv.truncate_after(sim.step)  # rows a crashed run wrote past its checkpoint
            self.writers.append(csv)

        self.comm.on_rank0(prepare)
        if self.cfg.every > 0:
            from .io.h5md import BASE_ELEMENTS, TrajectoryWriter, login_name, parallel_hdf5
            model = sim.model
            elements = {**BASE_ELEMENTS, **model.elements(), "rank": "rank"}
            units = model.units() if self.cfg.h5md_units else {}
            self.trajectory = TrajectoryWriter(self.comm, folder, elements, sim.natoms, sim.box,
                                               sim.config_text, units,
                                               self.cfg.author or login_name(), segment=segment)
            if self.cfg.gsd:
                from .io.gsd_writer import GSDWriter, require_gsd
                require_gsd()  # (on every rank: the same error everywhere, before any step)
                self.gsd = self.comm.on_rank0(lambda: GSDWriter(folder, elements, sim.box))
            if not parallel_hdf5() and self.comm.size > 1 and self.comm.rank == 0:
                print("WARNING: h5py has no MPI support: trajectory and checkpoints are gathered "
                      "on rank 0 and written there", file=sys.stderr, flush=True)

    # ---------------------------------------------------------------- triggers
    def start_run(self, steps, until):
        """The progress bar, the header and the first row of a run; the first frame of the
        first (a run that goes on from an earlier one writes frames on their period)."""
        sim = self.sim
        self.progress = Progress(sim.out, steps, until, sim.step, sim.time)
        self.progress.print(thermo.header(sim.columns))
        self.thermo_row(None)
        if self.cfg.every and (not self.started or sim.step % self.cfg.every == 0):
            self.frame()
        self.started = True
        self._rate_from = (time.perf_counter(), sim.step)

    def row_due(self, step, last):
        """Whether ``step`` (the ``last`` of the run or not) has a thermo row."""
        every = self.sim.cfg.run.thermo_every
        return bool(every and step % every == 0) or last

    def quiet_steps(self, step):
        """How many steps after ``step`` have nothing due here: no thermo row, no
        trajectory frame, no checkpoint (a run's last step is the caller's to count)."""
        gaps = []
        every = self.sim.cfg.run.thermo_every
        if every:
            gaps.append(every - step % every - 1)
        if self.folder is not None:
            fe, ce = self.cfg.every, self.sim.cfg.checkpoint.every
            if self.trajectory is not None and fe:
                gaps.append(fe - step % fe - 1)
            if ce:
                gaps.append(ce - step % ce - 1)
        return min(gaps, default=sys.maxsize)

    def thermo_row(self, rate):
        """A thermo row (collective): kept in ``history`` and appended to thermo.csv once
        per step, printed with the steps/s ``rate`` since the last one (at the start of
        every run, as LAMMPS prints it)."""
        sim = self.sim
        t = sim.observe()
        if not sim.history or sim.history[-1].step != sim.step:
            sim.history.append(t)
        eta = self.progress.eta(sim.step, sim.time) if rate is not None else None
        self.progress.print(thermo.row(t, rate, clock(eta) if rate is not None else "-"))
        if sim.step != self.last_row:
            self.last_row = sim.step
            if self.folder is not None:
                self.comm.on_rank0(lambda: [w.write(t) for w in self.writers])

    def after_step(self, last):
        """Whatever is due after a step (collective): the progress, the thermo row,
        trajectory frames and checkpoints."""
        sim = self.sim
        step = sim.step
        self.progress.advance(step, sim.time)
        if self.row_due(step, last):
            with sim.timers.section("output"):
                now = time.perf_counter()
                t0, s0 = self._rate_from
                self.thermo_row((step - s0) / max(now - t0, 1e-300))
                self._rate_from = (now, step)
        if self.folder is None:
            return
        with sim.timers.section("output"):
            fe, ce = self.cfg.every, sim.cfg.checkpoint.every
            if self.trajectory is not None and step % fe == 0:
                self.frame()
            if ce and step % ce == 0:
                self.checkpoint_and_segment()

    def checkpoint_and_segment(self):
        """``checkpoint.h5`` of the current state, after the lists and forces are rebuilt
        as a restart from it will rebuild them (the continued run is then bit for bit the
        uninterrupted one); it ends the trajectory segment (collective). Once per step:
        the end of a job on a checkpoint's step leaves it as it is."""
        if self.sim.step == self.last_checkpoint:
            return
        self.last_checkpoint = self.sim.step
        self.sim.rebuild_and_forces()
        self.close_segment()
        self.checkpoint(self.folder / "checkpoint.h5")

    def frame(self):
        sim = self.sim
        if self.trajectory is None or sim.step == self.last_frame:
            return
        self.last_frame = sim.step
        p, n = sim.p, sim.p.n_local
        t = (sim.history[-1] if sim.history and sim.history[-1].step == sim.step
             else sim.observe())
        local = {k: np.full(n, self.comm.rank, dtype=np.int32) if k == "rank" else getattr(p, k)[:n]
                 for k in self.trajectory.elements}
        self.trajectory.write(sim.step, sim.time, local, t.observed())
        if self.cfg.gsd:
            from .comm import gather_by_id
            rows = gather_by_id(self.comm, local)
            self.comm.on_rank0(lambda: self.gsd.write(self.trajectory.segment, sim.step,
                                                      sim.time, rows))

    def close_segment(self, index=True):
        """End the trajectory segment (collective) and index every segment in the XDMF."""
        if self.trajectory is not None:
            self.trajectory.close_segment()
            self.segment = self.trajectory.segment
            if self.gsd is not None:
                self.gsd.close_segment()
            if index:
                from .io.xdmf import write_xdmf
                self.comm.on_rank0(lambda: write_xdmf(self.folder, self.segment))

    def checkpoint(self, path):
        sim = self.sim
        p, n = sim.p, sim.p.n_local
        saved = [*BASE_FIELDS, *sim.model.saved_fields()]
        fields = {k: getattr(p, k)[:n] for k in saved}
        attrs = {"step": sim.step, "time": sim.time, "dt": sim.dt, "natoms": sim.natoms,
                 "law": sim.model.name, "nranks": self.comm.size, "config": sim.config_text,
                 "thermostat": sim.integrator.state(), "builds": sim.builds_total,
                 "segment": self.segment, "box_lo": sim.box.lo, "box_hi": sim.box.hi,
                 "periodic": np.array(sim.box.periodic, dtype=np.int8)}
        from .io.checkpoint import write_checkpoint
        write_checkpoint(self.comm, path, fields, sim.natoms, attrs,
                         sim.decomposition.state())

    def save_after_error(self, error):
        """Close the segment and write ``checkpoint_error.h5`` (collective), so the state
        the error was met in can be looked at. After a write fault the folder is left as
        it is: the last complete checkpoint stays the one to restart from."""
        if isinstance(error, OutputError):
            try:
                self.close_segment(index=False)
            except OutputError:
                pass  # (the fault already being reported)
            return
        try:
            self.close_segment()
            self.checkpoint(self.folder / "checkpoint_error.h5")
        except OutputError as fault:
            raise UserError(f"{error} (and {fault})") from None

    # ---------------------------------------------------------------- at the end
    def end_run(self, loop, steps):
        """The run's summary, printed and in ``timing.txt``."""
        sim = self.sim
        self.progress.close(sim.step, sim.time)
        sim.timers.loop = loop
        report = run_report(sim, loop, steps)
        if sim.out:
            print(report, file=sim.out, flush=True)
        if self.folder is not None:
            self.comm.on_rank0(lambda: write_text(self.folder / "timing.txt", report + "\n"))

    def finish(self):
        """The end of the job (collective): the last frame and a checkpoint, which ends
        the trajectory; the files made from the whole job (rank 0: the dam-break front
        against the experiment, ...); where everything is."""
        sim = self.sim
        if self.folder is not None:
            with sim.timers.section("output"):
                self.frame()
                self.checkpoint_and_segment()
        self.comm.on_rank0(lambda: sim.model.end_of_run(sim.out, self.folder, self._rows))
        if self.folder is not None and sim.out and self.comm.rank == 0:
            print(self._files_note(), file=sim.out, flush=True)

    def _rows(self, *keys):
        """Columns of the thermo rows of the whole job: thermo.csv (restarts included),
        else the rows of this simulation."""
        if self.folder is not None:
            return self.writers[0].read_columns(*keys)
        return tuple(np.array([t.values[k] for t in self.sim.history]) for k in keys)

    def _files_note(self):
        """Where everything is: the output folder's files and how to look at them."""
        f = self.folder
        lines = [f"Output in {f}/:"]
        for ext, what in (("h5", "H5MD trajectory (h5py, dd-sph info)"),
                          ("gsd", "GSD trajectory (OVITO, HOOMD-blue)")):
            segments = sorted(p.name for p in f.glob(f"trajectory.*.{ext}"))
            if segments:
                lines.append(f"  {segments[0] if len(segments) == 1 else segments[0] + ' .. ' + segments[-1]}"
                             f"  {what}")
        for name, what in (("trajectory.xmf", "open in ParaView (Xdmf3 reader)"),
                           ("thermo.csv", "the thermo rows"),
                           ("checkpoint.h5", "continue with --restart"),
                           ("timing.txt", "the timing summary"),
                           ("front.png", "surge front against Martin & Moyce (front.csv)")):
            if (f / name).exists():
                lines.append(f"  {name:<28}{what}")
        lines.append(f"  pictures: dd-sph plot {f}")
        return "\n".join(lines)


def run_report(sim, loop, steps):
    """The LAMMPS-style summary of a run (collective; the text on rank 0, else None):
    the timing breakdown, the list builds, the load imbalance."""
    per_rank = sim.comm.gather(sim.timers.breakdown())
    loop = sim.comm.max(loop)
    if sim.comm.rank != 0:
        return None
    nl = sim.neighbors
    lines = [thermo.timing_report(loop, steps, sim.natoms, sim.comm.size, sim.threads, per_rank),
             f"Neighbor list builds = {nl.builds}", _imbalance(sim, per_rank, steps)]
    if nl.dangerous:
        lines.append(f"Dangerous builds = {nl.dangerous} (a particle had moved skin/2 "
                     "before its list was rebuilt: pairs may have been missed; use "
                     "neighbor.check = true or a smaller neighbor.every)")
    return "\n".join(lines)


def _imbalance(sim, per_rank, steps):
    """Load imbalance, max/mean over ranks: of the particle counts (now, and the worst
    thermo row of this run) and of the force time; the rebalances done."""
    rows = [t.imbalance for t in sim.history if t.step >= sim.step - steps]
    pair = [d["pair"] for d in per_rank]
    mean = sum(pair) / len(pair)
    text = (f"Load imbalance (max/mean): particles {rows[-1]:.4f} (worst row "
            f"{max(rows):.4f}), force time {max(pair) / mean if mean > 0 else 1.0:.4f}")
    if sim.balancer is not None:
        b = sim.balancer
        text += (f"; {b.count} rebalance{'s' if b.count != 1 else ''}"
                 f" (balance.mode = {sim.cfg.balance.mode}, threshold "
                 f"{sim.cfg.balance.threshold:g})")
    return text
