"""Observables reduced over ranks, LAMMPS-style thermo rows and the timing breakdown."""
import time



class Thermo:
    """One row of global observables (the same on every rank); the values are attributes.

    ``columns`` (:class:`dd_sph.models.base.Column`) are printed and written to thermo.csv,
    ``observables`` (:class:`dd_sph.models.base.Observable`) go into the trajectory; the
    model's :meth:`~dd_sph.models.base.Model.observe` gives the values, the engine adds
    ``step``, ``time``, ``natoms`` and ``imbalance`` (the largest rank's particle count
    over the mean).
    """

    def __init__(self, columns, observables, values):
        self.columns = columns
        self.observables = observables
        self.values = values

    def __getattr__(self, name):
        try:
            return self.__dict__["values"][name]
        except KeyError:
            raise AttributeError(name) from None

    def observed(self):
        """``{H5MD observable name: value}``."""
        return {o.name: self.values[o.key] for o in self.observables}


def header(columns):
    return " ".join(f"{c.header:>14}" for c in columns) + f" {'S/s':>14} {'ETA':>10}"


def row(t, steps_per_s, eta="-"):
    """A printed row: the columns, steps/s since the previous row and the wall time left
    (``h:mm:ss``)."""
    rate = f"{steps_per_s:14.4g}" if steps_per_s is not None else f"{'-':>14}"
    return (" ".join(f"{t.values[c.key]:14{c.fmt}}" for c in t.columns)
            + f" {rate} {eta:>10}")


# "fused": whole steps in one compiled call (Model.fused_steps: the integrator, the ghost
# copies and the forces together, on one rank)
SECTIONS = ("pair", "neigh", "comm", "output", "fused", "other")


class Timers:
    """Wall-clock seconds per section of the loop (``other`` is the remainder).

    Sections nest: while an inner one runs, the outer one is paused, so no
    second is counted twice (the halo build inside a rebuild counts as comm).
    """

    def __init__(self):
        self.t = {k: 0.0 for k in SECTIONS if k != "other"}
        self.loop = 0.0
        self.stack = []  # [name, start] of the open sections, innermost last
        self._sections = {k: _Section(self, k) for k in self.t}

    def section(self, name):
        """The context manager that times ``name`` (one per name, reused)."""
        return self._sections[name]

    def breakdown(self):
        other = max(self.loop - sum(self.t.values()), 0.0)
        return {**self.t, "other": other}


class _Section:
    __slots__ = ("timers", "name")

    def __init__(self, timers, name):
        self.timers, self.name = timers, name

    def __enter__(self):
        now = time.perf_counter()
        stack = self.timers.stack
        if stack:
            outer = stack[-1]
            self.timers.t[outer[0]] += now - outer[1]
        stack.append([self.name, now])

    def __exit__(self, *exc):
        now = time.perf_counter()
        stack = self.timers.stack
        name, start = stack.pop()
        self.timers.t[name] += now - start
        if stack:
            stack[-1][1] = now


def timing_report(loop, steps, natoms, nranks, nthreads, per_rank):
    """LAMMPS-style summary; ``per_rank`` is a list (over ranks) of section dicts."""
    lines = [f"Loop time of {loop:.6g} on {nranks} procs x {nthreads} threads for {steps} steps "
             f"with {natoms} atoms"]
    if steps and loop > 0:
        lines.append(f"Performance: {steps / loop:.4g} timesteps/s, {natoms * steps / loop:.4g} "
                     f"atom-steps/s, {loop / (natoms * steps):.4g} s per atom-step")
    lines.append(f"{'Section':<8}|{'min time':>11} |{'avg time':>11} |{'max time':>11} |{'%total':>8}")
    lines.append("-" * 56)
    for k in SECTIONS:
        vals = [d[k] for d in per_rank]
        avg = sum(vals) / len(vals)
        pct = 100.0 * avg / loop if loop > 0 else 0.0
        lines.append(f"{k.capitalize():<8}|{min(vals):11.4g} |{avg:11.4g} |{max(vals):11.4g} |{pct:8.2f}")
    return "\n".join(lines)
