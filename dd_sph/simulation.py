"""``Simulation``: the state of a run and the step that advances it (docs/design.md).

    integrator.initial (positions to t + dt)
    -> need rebuild? (max displacement > skin/2, MAX over ranks)
         yes: wrap periodic -> balance -> migrate -> sort locals by cell -> plan halo
              -> cells -> Verlet list -> model.rebuilt
         no:  halo.forward(the model's fields)
    -> model.compute: forces on locals (the model forwards and reverses what it needs);
       an adaptive dt from the model's rule on the MAX over ranks of its maxima
    -> integrator.final (velocities, thermostat)
    -> thermo rows, trajectory frames and checkpoints when due (output.py)

The model (``dd_sph/models``) supplies the particles, the forces, the integrator and the
observables; this module never asks which model it runs.
"""
import os
import sys
import time
from types import SimpleNamespace

import numba
import numpy as np

from . import config, sizes, thermo
from .comm import Comm, HaloPlan, Migration, gather_by_id, install_abort_hook, launcher_watch
from .decomposition import Slabs
from .errors import UserError
from .kernels.verlet import first_moved_beyond, first_nonfinite
from .models import make_model
from .neighbor import NeighborList
from .output import Output, on_rank0, output_folder, run_report
from .particles import Particles
from .progress import Progress, clock


def default_threads(ranks_on_node):
    """Cores per rank: the cores this process is bound to when the launcher bound it
    (mpirun --bind-to, Slurm --cpus-per-task), else the node's cores over its ranks."""
    cores = os.cpu_count() or 1
    bound = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    return max(1, bound if bound < cores else cores // ranks_on_node)


class Simulation:
    """A system on this communicator, built from a validated :class:`Config`.

    ``out`` is where rank 0 writes thermo rows: ``"stdout"`` (the default), a file, or None.
    """

    def __init__(self, cfg, comm=None, threads=None, out="stdout", restart=None):
        self.comm = Comm(comm)
        install_abort_hook()
        try:
            self._set_up(cfg, threads, out, restart)
        except UserError as e:  # (an error that only some ranks met must not hang the others)
            self.comm.agree_or_abort(str(e))
            raise

    def _set_up(self, cfg, threads, out, restart):
        self.cfg = cfg
        self.config_text = config.to_toml(cfg)  # in every trajectory segment and checkpoint
        self.out = (sys.stdout if out == "stdout" else out) if self.comm.rank == 0 else None
        self.watch_launcher = launcher_watch()
        self.threads = self._set_threads(threads if threads is not None else cfg.run.threads)
        self.model = make_model(cfg)
        self.skin = cfg.neighbor.skin if cfg.neighbor.skin is not None else self.model.default_skin
        self.rlist = self.model.cutoff + self.skin
        sizes.check_fits(cfg, self.comm.size, self.comm.ranks_on_node())  # before allocating
        folder = output_folder(self.comm, cfg.output.dir)
        made = self.model.initial(cfg)
        self.box, self.interior = made.box, made.interior
        self.box.check_range(self.rlist, "cutoff + skin (interaction range + neighbor.skin)")
        self.decomposition = Slabs(self.box, self.comm.size)
        self.decomposition.check_width(self.rlist)
        state = self._read_restart(restart, len(made.x)) if restart else None
        x, v, types, mass, extra = made.x, made.v, made.types, made.mass, made.extra
        if state is not None:
            arrays = state["particles"]
            self.model.check_restart(arrays, restart)
            x, v, types, mass = arrays["x"], arrays["v"], arrays["type"], arrays["mass"]
            extra = {k: arrays[k] for k in self.model.fields}
        ids = np.arange(len(x), dtype=np.int64)
        mine = self.decomposition.owner(x) == self.comm.rank
        self.p = Particles.from_arrays(ids[mine], types[mine], x[mine], v[mine], mass[mine],
                                       self.model.extra_fields(),
                                       **{k: a[mine] for k, a in extra.items()})
        self.natoms = len(ids)
        self.restarted = state is not None
        self.model.start(self, self.restarted)
        self.integrator = self.model.integrator(cfg, self.comm)
        self.halo = HaloPlan(self.comm, self.decomposition, self.rlist)
        # what the model sees of the halo (timed as communication)
        self.ghosts = SimpleNamespace(forward=self._forward, reverse=self._reverse)
        self.migration = Migration(self.comm, self.decomposition)
        self.balancer = (self.decomposition.balancer(cfg.balance, self.comm, self.rlist,
                                                     state is not None and state["cuts_loaded"])
                         if cfg.balance.mode != "off" and self.comm.size > 1 else None)
        self.neighbors = NeighborList(self.comm, cfg.neighbor, self.rlist, self.skin, self.box,
                                      self.model.newton)
        # rebuilds since the start of the job (a restart replays its checkpoint's rebuild)
        self.builds_total = int(state.get("builds", 1)) - 1 if state is not None else 0
        self._force_time = 0.0  # this rank's force computation since the last rebuild
        self.until = None
        self.dt = cfg.integrator.dt if cfg.integrator.dt is not None else self.model.default_dt
        self.step, self.time, segment = 0, 0.0, 0
        self.timers = thermo.Timers()
        self._ready = False
        self.result = None
        self._bad_force = -1.0
        self._thermo_due = True
        self.force_step = 0
        self.on_rebuild = []  # callables f(sim), run after every neighbour-list build
        self.history = []  # Thermo rows, the same on every rank, for scripts and tests
        if state is not None:
            self.step, self.time = int(state["step"]), float(state["time"])
            segment = int(state["segment"])
            self.integrator.restore(state["thermostat"])
        self.output = Output(self, folder, segment, self.restarted)

    # ------------------------------------------------------------------ set-up
    def _read_restart(self, path, natoms):
        """The checkpoint's state, read and checked on rank 0 alone, then broadcast: a file
        that only rank 0 can see (a node-local path) restarts, and a damaged one stops
        every rank at once with the same message. Its box and particle count must be
        this job's; its cuts are taken when it was written on as many ranks."""
        state = None

        def read():
            nonlocal state
            # (h5py, and with it HDF5, is loaded only by jobs that read or write its files)
            from .io.checkpoint import check_matches, read_checkpoint
            state = read_checkpoint(path, self.model.name, self.model.extra_fields())
            check_matches(state, path, natoms, self.box)

        on_rank0(self.comm, read)
        particles = self.comm.bcast_arrays(state.pop("particles") if state else {})
        state = self.comm.bcast(state)
        state["particles"] = particles
        state["cuts_loaded"] = self.decomposition.restore(state["bounds"], self.rlist)
        return state

    def _set_threads(self, n):
        if n <= 0:
            n = default_threads(self.comm.ranks_on_node())
        n = min(n, numba.config.NUMBA_NUM_THREADS)
        numba.set_num_threads(n)
        return n

    # ------------------------------------------------------------------ neighbour lists
    def _rebuild(self):
        p, box, comm, nl = self.p, self.box, self.comm, self.neighbors
        p.drop_ghosts()
        if nl.x_built is not None:
            self._check_jumps()
        box.wrap(p.x[:p.n_local])
        self.builds_total += 1
        hops = 1
        if self.balancer is not None:
            with self.timers.section("comm"):
                if self.balancer.rebalance(p.x[:p.n_local], self._force_time,
                                           self.builds_total):
                    hops = self.decomposition.max_hops  # owners may be several away
        self._force_time = 0.0
        with self.timers.section("comm"):
            bad = self.migration.exchange(p, hops)
        if bad is not None:
            raise UserError(f"particle {bad[0]} at {bad[1]} would have to cross more than one "
                            f"{self.decomposition.region} to reach rank {bad[2]} at step "
                            f"{self.step}: reduce integrator.dt or use fewer ranks")
        lo, hi = self.decomposition.bounds(comm.rank)
        lo, hi = lo - self.rlist, hi + self.rlist
        nc, width = nl.grid(lo, hi, p.n_local)
        nl.release()
        nl.order_locals(p, lo, width, nc)
        with self.timers.section("comm"):
            self.halo.build(p)
        nl.build(p, lo, width, nc, self.step)
        self.model.rebuilt(p, nl.nbr, nl.first, self.ghosts)
        for hook in self.on_rebuild:
            hook(self)

    def _check_escape(self, local=None):
        """Collective: stop every rank with the smallest id that escaped anywhere."""
        if local is None:
            local = self.model.escaped(self.p, self.p.n_local, self.interior)
        bad = self.comm.first_error(local)
        if bad is not None:
            raise UserError(f"particle {bad[0]} {bad[2]} at step {self.step} (position {bad[1]})")

    def _check_jumps(self):
        """A particle that moved farther along a split dimension than the narrowest region
        since the last build could skip a rank: stop with its id instead of losing it."""
        p, n, nl, dec = self.p, self.p.n_local, self.neighbors, self.decomposition
        for d in dec.split:
            limit = dec.narrowest(d)
            k = first_moved_beyond(p.x, nl.x_built, n, d, limit)
            bad = self.comm.first_error((int(p.id[k]), p.x[k].tolist()) if k >= 0 else None)
            if bad is not None:
                raise UserError(f"particle {bad[0]} moved farther than one {dec.region} "
                                f"({limit:g}) along {'xyz'[d]} within "
                                f"{self.step - nl.built_step} steps, to {bad[1]}, at step "
                                f"{self.step}: reduce integrator.dt")

    def _check_and_decide(self):
        """One MAX reduction every step: the largest displacement, the ids of a particle with
        a non-finite force (from the last force computation) or position, and whether a
        particle escaped (left the box, crossed a wall, entered an obstacle). Returns
        whether a particle moved skin/2 since the last build."""
        p, n = self.p, self.p.n_local
        k = first_nonfinite(p.x, n)
        escaped = self.model.escaped(p, n, self.interior) if k < 0 else None
        local = np.array([self.neighbors.displacement2(p) if k < 0 else np.inf,
                          self._bad_force, float(p.id[k]) if k >= 0 else -1.0,
                          1.0 if escaped else 0.0])
        with self.timers.section("comm"):
            d2, bad_f, bad_x, any_escaped = self.comm.max_array(local)
        self._raise_nonfinite(bad_f, bad_x)
        if any_escaped:
            self._check_escape(escaped)
        return self.neighbors.moved(d2)

    def _raise_nonfinite(self, bad_f, bad_x):
        hint = "(the run blew up: reduce integrator.dt or check for overlapping particles)"
        if bad_f >= 0:
            raise UserError(f"non-finite force on particle {int(bad_f)} at step {self.force_step} {hint}")
        if bad_x >= 0:
            raise UserError(f"non-finite position of particle {int(bad_x)} at step {self.step} {hint}")

    # ------------------------------------------------------------------ forces and step
    def _forward(self, fields):
        with self.timers.section("comm"):
            self.halo.forward(self.p, fields)

    def _reverse(self, arrays):
        with self.timers.section("comm"):
            self.halo.reverse(arrays)

    def _forces(self, energy=True):
        p, nl = self.p, self.neighbors
        before = self.timers.t["pair"]  # (the halo forwards inside count as comm)
        with self.timers.section("pair"):
            self.result = self.model.compute(p, nl.nbr, nl.first, self.ghosts, self.time,
                                             self.dt, energy)
        self._force_time += self.timers.t["pair"] - before
        k = first_nonfinite(p.f, p.n_local)
        self._bad_force = float(p.id[k]) if k >= 0 else -1.0
        self.force_step = self.step
        if self.integrator.adaptive:
            maxima = self.result.maxima
            with self.timers.section("comm"):
                reduced = self.comm.max_array(np.array(list(maxima.values())))
            self.dt = self.model.time_step(dict(zip(maxima, reduced)))

    def rebuild_and_forces(self):
        """Lists and forces at the current state, as set-up and every checkpoint do them
        (a velocity-dependent model keeps the velocities ``vt`` its forces saw: they are
        part of the state, so a checkpoint does not change the run)."""
        with self.timers.section("neigh"):
            self._rebuild()
        self._forces()

    def setup(self):
        """Neighbour lists and forces at the current state (done by the first ``run``)."""
        self._check_escape()  # in the run, the per-step reduction does it
        self.rebuild_and_forces()
        self._raise_nonfinite(self.comm.max(self._bad_force), -1.0)
        self._ready = True

    def _advance(self):
        """One step: the integrator's halves around the lists and the forces."""
        if self.integrator.lands_on_time and self.until is not None:
            self.dt = min(self.dt, max(self.until - self.time, 1e-300))  # land on run.time
        self.integrator.initial(self.p, self.dt)
        self.step += 1
        self.time += self.dt
        if self.neighbors.due(self._check_and_decide(), self.step):
            with self.timers.section("neigh"):
                self._rebuild()
        else:
            self._forward(self.model.forward)
        self._forces(energy=self._thermo_due)
        self.integrator.final(self.p, self.dt)

    def run_job(self):
        """Run as the job file says, to ``run.time`` of simulated time or to step ``run.steps``
        (a restarted job continues to the same end)."""
        if self.cfg.run.time > 0:
            return self.run(None, until=self.cfg.run.time)
        return self.run(max(self.cfg.run.steps - self.step, 0))

    def run(self, steps, until=None):
        """Advance ``steps`` time steps (or until the time ``until``), thermo rows on rank 0."""
        if not self._ready:
            self.setup()
        self.progress = Progress(self.out, steps, until, self.step, self.time)
        self.progress.print(thermo.header(self.model.all_columns()))
        self._emit(None)
        self.output.frame()
        every = self.cfg.run.thermo_every
        self.timers = thermo.Timers()
        self.neighbors.reset_counts()
        t_loop = time.perf_counter()
        t_row, s_row = t_loop, self.step
        first = self.step
        self.until = until

        def finished():
            if until is not None:
                return self.time >= until * (1 - 1e-12)
            return self.step - first >= steps

        try:
            while not finished():
                # energies only where a thermo row will want them (observe() computes
                # them itself on any other step that asks)
                self._thermo_due = bool(every and (self.step + 1) % every == 0) or (
                    until is None and self.step + 1 - first >= steps)
                self._advance()
                self.progress.advance(self.step, self.time)
                last = finished()
                if (every and self.step % every == 0) or last:
                    with self.timers.section("output"):
                        now = time.perf_counter()
                        self._emit((self.step - s_row) / max(now - t_row, 1e-300))
                        t_row, s_row = now, self.step
                self.output.after_step(self.step, last)
                if self.watch_launcher():
                    self._orphaned()
        except UserError as e:
            self.progress.close(self.step, self.time)
            self.comm.agree_or_abort(str(e))  # from here on every rank has raised it
            if self.output.folder is not None:
                self.output.save_after_error(e)
            raise
        loop = time.perf_counter() - t_loop
        self.progress.close(self.step, self.time)
        self.timers.loop = loop
        report = run_report(self, loop, self.step - first)
        if self.out:
            print(report, file=self.out, flush=True)
        self.output.finish(report)
        return self

    def _orphaned(self):
        """The launcher was killed: stop at once, writing nothing more."""
        sys.stderr.write(f"ERROR: the launcher of rank {self.comm.rank} ended at step "
                         f"{self.step}: stopping without writing further files\n")
        sys.stderr.flush()
        os._exit(2)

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
        return thermo.Thermo(self.model.all_columns(), self.model.observables, values)

    def _emit(self, rate):
        t = self.observe()
        self.history.append(t)
        eta = self.progress.eta(self.step, self.time) if rate is not None else None
        self.progress.print(thermo.row(t, rate, clock(eta) if rate is not None else "-"))
        self.output.row(t)

    def gather(self):
        """All particles sorted by id on rank 0 (dict of arrays), None on the other ranks."""
        p, n = self.p, self.p.n_local
        return gather_by_id(self.comm, {k: getattr(p, k)[:n] for k in p.fields})
