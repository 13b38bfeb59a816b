"""``Simulation``: the state of a run and the step that advances it (docs/design.md).

    integrator.initial (positions to t + dt, and the step's scan in the same pass)
    -> the step's checks: one MAX over ranks of the scan (checks.py), while
       halo.forward(the model's fields) refreshes the ghosts (unless a rebuild is certain)
    -> need rebuild? (max displacement > skin/2)
         yes: wrap periodic -> balance -> migrate -> sort locals by cell -> plan halo
              -> cells -> Verlet list -> model.rebuilt
    -> model.compute: forces on locals (the model forwards and reverses what it needs);
       an adaptive dt from the model's rule on the MAX over ranks of its maxima
    -> integrator.final (velocities, thermostat)
    -> thermo rows, trajectory frames and checkpoints when due (output.py)

The model (``dd_sph/models``) supplies the particles, the forces, the integrator and the
observables; this module never asks which model it runs.
"""
import sys
import time
from types import SimpleNamespace

import numpy as np

from . import checks, config, sizes, thermo
from .comm import (Comm, HaloPlan, Migration, gather_by_id, install_abort_hook, launcher_watch,
                   orphaned_exit)
from .decomposition import choose_grid
from .errors import UserError
from .heap import release_freed
from .kernels.loops import THREADED_ROWS
from .models import make_model
from .models.base import Column
from .neighbor import NeighborList
from .output import Output, output_folder
from .particles import Particles
from .threads import set_threads


FUSED_STEPS = 1000  # the most steps of one compiled call (the progress bar moves between)


class Simulation:
    """A system on this communicator, built from a validated :class:`Config`; ``out`` is
    where rank 0 writes thermo rows: ``"stdout"`` (the default), a file, or None."""

    def __init__(self, cfg, comm=None, threads=None, out="stdout", restart=None):
        self.comm = Comm(comm)
        install_abort_hook()
        try:
            self._set_up(cfg, threads, out, restart)
        except UserError as e:  # (an error that only some ranks met must not hang the others)
            self.comm.agree_or_abort(str(e))
            raise
        release_freed()  # the set-up's arrays, now gone (the lattice, the ids, the file read)

    def _set_up(self, cfg, threads, out, restart):
        self.cfg = cfg
        self.config_text = config.to_toml(cfg)  # in every trajectory segment and checkpoint
        self.out = (sys.stdout if out == "stdout" else out) if self.comm.rank == 0 else None
        self.watch_launcher = launcher_watch()
        self.threads = set_threads(threads if threads is not None else cfg.run.threads, self.comm)
        self.model = make_model(cfg)
        self.skin = cfg.neighbor.skin if cfg.neighbor.skin is not None else self.model.default_skin
        self.rlist = self.model.cutoff + self.skin
        sizes.check_fits(cfg, self.comm.size, self.comm.ranks_on_node())  # before allocating
        folder = output_folder(self.comm, cfg.output.dir)
        made = self.model.initial(cfg)
        self.box, self.interior = made.box, made.interior
        self.box.check_range(self.rlist, "cutoff + skin (interaction range + neighbor.skin)")
        self.decomposition = choose_grid(self.box, self.comm.size, self.rlist,
                                         cfg.decomposition.grid)
        state = None
        x, v, types, mass, extra = made.x, made.v, made.types, made.mass, made.extra
        if restart:
            # (h5py, and with it HDF5, is loaded only by jobs that read or write its files)
            from .io.checkpoint import read_restart, restart_arrays
            state = read_restart(self.comm, restart, self.model, len(x), self.box)
            # its cuts, when written on the same grid, before the particles are dealt out
            state["restored"] = self.decomposition.restore(state["decomposition"], self.rlist)
            x, v, types, mass, extra = restart_arrays(state, self.model, restart)
        ids = np.arange(len(x), dtype=np.int64)
        mine = self.decomposition.owner(x) == self.comm.rank
        self.p = Particles.from_arrays(ids[mine], types[mine], x[mine], v[mine], mass[mine],
                                       self.model.extra_fields(),
                                       **{k: a[mine] for k, a in extra.items()})
        self.natoms = len(ids)
        self.restarted = state is not None
        self.model.start(self, self.restarted)
        self.integrator = self.model.integrator(cfg, self.comm)
        self.halo = HaloPlan(self.comm, self.decomposition, self.rlist,
                             self.model.image_fields if self.model.by_owner else None,
                             self.model.newton)
        # what the model sees of the halo (timed as communication)
        self.ghosts = SimpleNamespace(forward=self._forward, reverse=self._reverse,
                                      owner=self.halo.owner, late=0)
        self.migration = Migration(self.comm, self.decomposition)
        restored = state is not None and state["restored"]
        self.balancer = (self.decomposition.balancer(cfg.balance, self.comm, self.rlist, restored)
                         if cfg.balance.mode != "off" and self.comm.size > 1 else None)
        self.neighbors = NeighborList(self.comm, cfg.neighbor, self.rlist, self.skin, self.box,
                                      self.model.newton)
        # rebuilds since the start of the job (a restart replays its checkpoint's rebuild)
        self.builds_total = int(state.get("builds", 1)) - 1 if state is not None else 0
        # this rank's force computation and list builds since the last rebuild's balance
        # (LAMMPS' weight time: Pair + Neigh)
        self._work_time = 0.0
        self.dt = cfg.integrator.dt if cfg.integrator.dt is not None else self.model.default_dt
        # (a job read from a trajectory frame goes on from its step and time)
        self.step, self.time, segment, self.until = made.step, made.time, 0, None
        self.timers = thermo.Timers()
        self._ready, self._thermo_due, self.result = False, True, None
        self.force_step = 0  # the step of the last force computation (checks.py)
        self.escape_margin = 0.0  # how far the locals can move from the build inside (checks.py)
        self.fuses = False  # steps in compiled calls (_fusable_steps; set at each build)
        self.on_rebuild = []  # callables f(sim), run after every neighbour-list build
        self.callbacks = []  # (every, fn, particles): add_callback
        self.thermo_extra = []  # (Column, fn, reduce): add_thermo
        self.history = []  # Thermo rows, the same on every rank, for scripts and tests
        self._closed = False
        if state is not None:
            self.step, self.time = int(state["step"]), float(state["time"])
            segment = int(state["segment"])
            self.integrator.restore(state["thermostat"])
        self.output = Output(self, folder, segment, self.restarted)

    # ------------------------------------------------------------------ neighbour lists
    def _rebuild(self, d2=None):
        """Balance, migration, halo and lists at the current positions; ``d2``: the step's
        largest squared displacement since the last build over all ranks, where a step's
        reduction made it (:func:`checks.check_jumps`)."""
        p, box, comm, nl = self.p, self.box, self.comm, self.neighbors
        p.drop_ghosts()
        jumps_checked = nl.x_built is not None  # (none before the first build)
        if jumps_checked:
            checks.check_jumps(self, d2)
        box.wrap(p.x[:p.n_local], p.image[:p.n_local])
        self.builds_total += 1
        hops = 1
        if self.balancer is not None:
            with self.timers.section("comm"):
                pairs = (self.model.pair_counts(p.n_local, nl.first)
                         if nl.first is not None and self.balancer.reads_pairs else None)
                if self.balancer.rebalance(p.x[:p.n_local], self._work_time,
                                           self.builds_total, pairs):
                    hops = self.decomposition.max_hops  # owners may be several away
        self._work_time = 0.0
        with self.timers.section("comm"):
            # (after a passed jump check, with the cuts where they were, every owner is a
            # neighbour at most)
            bad = self.migration.exchange(p, hops, near=jumps_checked and hops == 1)
        checks.raise_stranded(self, bad)
        lo, hi = self.decomposition.bounds(comm.rank)
        lo, hi = lo - self.rlist, hi + self.rlist
        nc, width = nl.grid(lo, hi, p.n_local)
        nl.release()
        nl.order_locals(p, lo, width, nc)
        with self.timers.section("comm"):
            self.halo.build(p)
        hidden = self.halo.mirrored(p) if nl.newton else None
        if not self.model.by_owner:  # only the mirrored rows read the row owners: dropped
            self.halo.drop_owners()  # before the list build (9 B a row at its peak)
        self.ghosts.owner, self.ghosts.late = self.halo.owner, self.halo.late_rows(p)
        nl.build(p, lo, width, nc, self.step, hidden)
        self.escape_margin = self.model.escape_margin(p, p.n_local, self.interior)
        self.model.rebuilt(p, nl.nbr, nl.first, self.ghosts)
        # steps in compiled calls where every rank runs its loops serial (the most locals on
        # a rank, from the list build's reduction), and no balance weighs the measured work
        # (Balancer.weighs_time): a call of many steps does not tell their force time apart
        # from their messages
        self.fuses = (self.model.fuses and nl.most_locals < THREADED_ROWS
                      and (self.balancer is None or not self.balancer.weighs_time)
                      and self.halo.comm.compiled() is not None)
        for hook in self.on_rebuild:
            hook(self)

    # ------------------------------------------------------------------ forces and step
    def _forward(self, fields):
        with self.timers.section("comm"):
            self.halo.forward(self.p, fields, images=not self.model.by_owner)

    def _refresh_ghosts(self):
        self._forward(self.model.forward)

    def _reverse(self, arrays):
        with self.timers.section("comm"):
            self.halo.reverse(arrays)

    def _forces(self, energy=True):
        p, nl = self.p, self.neighbors
        before = self.timers.t["pair"]  # (the halo forwards inside count as comm)
        with self.timers.section("pair"):
            self.result = self.model.compute(p, nl.nbr, nl.first, self.ghosts, self.time,
                                             self.dt, energy)
        self._work_time += self.timers.t["pair"] - before
        self.force_step = self.step  # (the next step's scan checks the forces)
        if self.integrator.adaptive:
            maxima = self.result.maxima
            with self.timers.section("comm"):
                reduced = self.comm.max_array(np.array(list(maxima.values())))
            self.dt = self.model.time_step(dict(zip(maxima, reduced)))

    def rebuild_and_forces(self):
        """Lists and forces at the current state, as set-up and every checkpoint do them
        (the velocities ``vt`` a granular model's forces saw are part of the state)."""
        with self.timers.section("neigh"):
            self._rebuild()
        self._forces()

    def setup(self):
        """Neighbour lists and forces at the current state (done by the first ``run``)."""
        checks.check_escape(self)  # in the run, the per-step reduction does it
        if self.balancer is not None and self.balancer.reads_pairs and not self.restarted:
            with self.timers.section("neigh"):  # cuts by count (no list yet), then by its pairs
                self._rebuild()
        self.rebuild_and_forces()
        checks.raise_nonfinite(self.comm.max(checks.nonfinite_force(self.p)), self.step, -1.0,
                               self.step)
        self._ready = True

    def _advance(self):
        """One step: the integrator's halves around the lists and the forces."""
        if self.integrator.lands_on_time and self.until is not None:
            self.dt = min(self.dt, max(self.until - self.time, 1e-300))  # land on run.time
        scan = self.integrator.initial(self.p, self.dt, self.neighbors.x_built)
        self.step += 1
        self.time += self.dt
        self._finish_step(scan)

    def _finish_step(self, scan):
        """The rest of a step after the first half that made ``scan``: the step's
        reduction and checks, the lists when due, the forces, the last half."""
        nl = self.neighbors
        # the ghosts are refreshed while the step's reduction travels, unless the list is
        # rebuilt for sure (a rebuild drops them: the few that follow from the reduction
        # refresh them for nothing)
        ahead = not nl.certain(self.step)
        d2 = checks.step_reduction(self, scan, self._refresh_ghosts if ahead else None)
        if nl.due(nl.moved(d2), self.step):
            before = self.timers.t["neigh"]
            with self.timers.section("neigh"):
                self._rebuild(d2)
            # the build's own work (its communication is timed apart), which the next
            # rebuild's balance weighs with the force computation's: a rank with more
            # particles (walls) spends more in the list build than its force time says
            self._work_time += self.timers.t["neigh"] - before
        self._forces(energy=self._thermo_due)
        self.integrator.final(self.p, self.dt)

    def _reached(self, t, until):
        """Whether the time ``t`` has reached ``until``: past it, or short of it by less
        than a thousandth of a step, the rounding that the additions of dt leave (500 000
        steps of 5 us end 1e-10 s short of 2.5 s), so that a run to n dt makes n steps."""
        return t >= until - 1e-3 * self.dt

    def _fusable_steps(self, first, steps, until):
        """How many of the next steps may run in one compiled call (``Model.fused_steps``):
        where the model fuses its steps and every rank has fewer locals than a threaded
        loop takes (:attr:`fuses`, at each build), the steps after which nothing is due (a
        thermo row, a frame, a checkpoint, a callback, a rebuild for certain, the run's
        last step); 0 where that is fewer than two (the step goes on its own). The same
        on every rank."""
        if not self.fuses:
            return 0
        s, nb = self.step, self.neighbors.settings
        k = min([FUSED_STEPS, self.output.quiet_steps(s)]
                + [every - s % every - 1 for every, _, _ in self.callbacks])
        if not nb.check:
            k = min(k, self.neighbors.built_step + nb.every - s - 1)
        if until is None:
            k = min(k, steps - (s - first) - 1)
        else:  # the steps the loop makes before the time reaches ``until``, less the last
            # (counted up to k + 1 at most: a step that goes on its own costs one addition)
            t, n = self.time, 0
            while n <= k and not self._reached(t, until):
                t += self.dt
                n += 1
            k = min(k, n - 1)
        return k if k >= 2 else 0

    def _advance_fused(self, k):
        """Up to ``k`` whole steps in one compiled call; returns the scan of the step it
        stopped in after its first half (for :meth:`_finish_step`), or None. The step and
        the time advance as step by step."""
        p, nl = self.p, self.neighbors
        plan = self.halo.compiled_plan(p, self.model.forward)
        with self.timers.section("fused"):
            done, scan, result = self.model.fused_steps(
                p, nl.nbr, nl.first, nl.x_built, plan, self.dt, k,
                nl.limits(self.escape_margin))
        for _ in range(done):
            self.step += 1
            self.time += self.dt
        if result is not None:
            self.result, self.force_step = result, self.step
        if scan is not None:
            self.step += 1
            self.time += self.dt
        return scan

    def run_job(self):
        """Run as the job file says, to ``run.time`` of simulated time or to step ``run.steps``
        (a restarted job continues to the same end), then :meth:`close`."""
        if self.cfg.run.time > 0:
            self.run(None, until=self.cfg.run.time)
        else:
            self.run(max(self.cfg.run.steps - self.step, 0))
        return self.close()

    def run(self, steps, until=None):
        """Advance ``steps`` time steps (or until the time ``until``; collective): thermo
        rows on rank 0 at the first and the last step and every ``run.thermo_every``,
        trajectory frames and checkpoints on their periods, the callbacks on theirs.
        Called again, it continues the same trajectory; :meth:`close` ends the job."""
        if self._closed:
            raise UserError("this Simulation is closed: its trajectory and last checkpoint "
                            "are written; make a new one (restart=checkpoint.h5) to go on")
        if not self._ready:
            self.setup()
        first, self.until = self.step, until
        self.output.start_run(steps, until)
        self.timers = thermo.Timers()
        self.neighbors.reset_counts()
        t_loop = time.perf_counter()

        def finished():
            if until is not None:
                return self._reached(self.time, until)
            return self.step - first >= steps

        try:
            while not finished():
                k = self._fusable_steps(first, steps, until)
                scan = self._advance_fused(k) if k > 1 else None
                if k > 1 and scan is None:  # k whole steps, after which nothing was due
                    self.output.progress.advance(self.step, self.time)
                    if self.watch_launcher():
                        orphaned_exit(self.comm.rank, self.step)
                    continue
                # energies only where a thermo row will want them (observe() computes
                # them itself on any other step that asks)
                at = self.step + (scan is None)
                self._thermo_due = self.output.row_due(at, until is None and at - first >= steps)
                if scan is None:
                    self._advance()
                else:  # the step the compiled call left after its first half
                    self._finish_step(scan)
                self.output.after_step(finished())
                for every, fn, particles in self.callbacks:
                    if self.step % every == 0:
                        self._call(fn, particles)
                if self.watch_launcher():
                    orphaned_exit(self.comm.rank, self.step)
        except UserError as e:
            self.output.progress.close(self.step, self.time)
            self.comm.agree_or_abort(str(e))  # from here on every rank has raised it
            if self.output.folder is not None:
                self.output.save_after_error(e)
            raise
        self.output.end_run(time.perf_counter() - t_loop, self.step - first)
        return self

    def close(self):
        """End the job (collective, once): the last frame, a checkpoint (with
        ``output.dir``), and what the model makes of the whole job (the dam-break front,
        ...). A ``with Simulation(...) as sim:`` block calls it at its end."""
        if not self._closed:
            self._closed = True
            if self._ready:
                self.output.finish()
        return self

    def __enter__(self):
        return self

    def __exit__(self, kind, error, trace):
        if kind is None:  # (after a UserError the run has written checkpoint_error.h5)
            self.close()
        return False

    # ------------------------------------------------------------------ the user's hooks
    def add_callback(self, fn, every, particles="local"):
        """Call ``fn(sim, particles, row)`` after every ``every``-th step (collective: on
        every rank). ``particles`` chooses what it sees: ``"local"``, this rank's particles
        (a dict of read-only arrays: id, type, x, v, f, mass, image and the model's fields);
        ``"gathered"``, every particle by id on rank 0 (None on the others; a collective
        gather); or None. ``row`` is the thermo row of this step (:class:`Thermo`; computed
        if the step has none). An exception in ``fn`` ends the run; a
        :class:`dd_sph.errors.UserError` as the run's other errors do."""
        if not (callable(fn) and isinstance(every, int) and every >= 1):
            raise UserError(f"add_callback({fn!r}, every={every!r}): give a callable and a "
                            "whole number of steps >= 1")
        if particles not in ("local", "gathered", None):
            raise UserError(f"add_callback(particles={particles!r}): choose \"local\", "
                            "\"gathered\" or None")
        self.callbacks.append((every, fn, particles))

    def add_thermo(self, key, fn, header=None, fmt=".8g", reduce="sum"):
        """A thermo column ``key``: ``fn(sim, particles)`` of this rank's particles (read-
        only arrays, as :meth:`add_callback` gives), reduced over ranks by ``reduce``
        (``"sum"``, ``"max"``, ``"min"``, or None when ``fn`` returns the global value
        itself, the same on every rank). Printed as ``header`` (default: ``key``), written
        to thermo.csv and kept in ``history``; add it before the first run."""
        taken = {c.key for c in self.columns}
        if self.history:
            raise UserError(f"add_thermo({key!r}): thermo columns are added before the first "
                            "run (thermo.csv has its header)")
        if not (isinstance(key, str) and key.isidentifier()) or key in taken:
            raise UserError(f"add_thermo({key!r}): the key must be a new name (an identifier "
                            f"not among {sorted(taken)})")
        if reduce not in ("sum", "max", "min", None) or not callable(fn):
            raise UserError(f"add_thermo({key!r}, reduce={reduce!r}): give a callable and "
                            "reduce = \"sum\", \"max\", \"min\" or None")
        try:
            format(0.0, fmt)
        except (TypeError, ValueError):
            raise UserError(f"add_thermo({key!r}, fmt={fmt!r}): not a format of a number "
                            "(such as \".6g\")") from None
        self.thermo_extra.append((Column(key, header or key, fmt), fn, reduce))

    def local(self):
        """This rank's particles as read-only views: ``{field: array[:n_local]}``."""
        out = {}
        for k in self.p.fields:
            a = getattr(self.p, k)[:self.p.n_local]
            a.flags.writeable = False
            out[k] = a
        return out

    def _call(self, fn, particles):
        row = (self.history[-1] if self.history and self.history[-1].step == self.step
               else self.observe())
        seen = (self.local() if particles == "local"
                else self.gather() if particles == "gathered" else None)
        fn(self, seen, row)

    # ------------------------------------------------------------------ observables
    def observe(self):
        """Global :class:`dd_sph.thermo.Thermo` of the current state (collective), with the
        load imbalance: the largest rank's particle count over the mean."""
        if not self.result.energy:  # this step's forces were computed without them
            with self.timers.section("pair"):
                nl = self.neighbors
                self.result = self.model.compute(self.p, nl.nbr, nl.first, self.ghosts,
                                                 self.time, self.dt)
        values = {"step": self.step, "time": self.time, "natoms": self.natoms,
                  **self.model.observe(self)}
        most = self.comm.max(self.p.n_local)
        values["imbalance"] = most * self.comm.size / max(self.natoms, 1)
        if self.thermo_extra:
            local = self.local()
            for column, fn, reduce in self.thermo_extra:
                v = float(fn(self, local))
                values[column.key] = (v if reduce is None else self.comm.sum(v) if reduce == "sum"
                                      else self.comm.max(v) if reduce == "max"
                                      else -self.comm.max(-v))
        return thermo.Thermo(self.columns, self.model.observables, values)

    @property
    def columns(self):
        """The thermo row's columns: the model's, then those of :meth:`add_thermo`."""
        return self.model.all_columns() + tuple(c for c, _, _ in self.thermo_extra)

    def gather(self):
        """All particles sorted by id on rank 0 (dict of arrays), None on the other ranks."""
        p, n = self.p, self.p.n_local
        return gather_by_id(self.comm, {k: getattr(p, k)[:n] for k in p.fields})
