"""Observables reduced over ranks, LAMMPS-style thermo rows and the timing breakdown."""
import time
from dataclasses import dataclass

COLUMNS = ("Step", "Time", "Temp", "E_pair", "KinEng", "TotEng", "Press", "Atoms", "S/s")


@dataclass(frozen=True)
class Thermo:
    """Global observables; energies are per particle (LAMMPS ``thermo_modify norm yes``).

    ``T = 2 K / N_f`` with ``N_f = 3N - 3`` (momentum conserved), and the virial
    pressure ``P = (N_f T + W) / (3 V)`` with ``W = sum_pairs r_ij . F_ij``.
    """

    step: int
    time: float
    natoms: int
    temp: float
    epair: float
    ke: float
    press: float
    momentum: tuple

    @property
    def etotal(self):
        return self.epair + self.ke

    @classmethod
    def from_sums(cls, step, time_, natoms, ke, epot, virial, volume, momentum):
        ndof = max(3 * natoms - 3, 1)
        temp = 2.0 * ke / ndof
        press = (ndof * temp + virial) / (3.0 * volume)
        n = max(natoms, 1)
        return cls(step, time_, natoms, temp, epot / n, ke / n, press, tuple(momentum))


def header():
    return "".join(f"{c:>14}" for c in COLUMNS)


def row(t, steps_per_s):
    rate = f"{steps_per_s:14.4g}" if steps_per_s is not None else f"{'-':>14}"
    return (f"{t.step:14d}{t.time:14.6g}{t.temp:14.8g}{t.epair:14.8g}{t.ke:14.8g}"
            f"{t.etotal:14.8g}{t.press:14.8g}{t.natoms:14d}{rate}")


SECTIONS = ("pair", "neigh", "comm", "output", "other")


class Timers:
    """Wall-clock seconds per section of the loop (``other`` is the remainder).

    Sections nest: while an inner one runs, the outer one is paused, so no
    second is counted twice (the halo build inside a rebuild counts as comm).
    """

    def __init__(self):
        self.t = {k: 0.0 for k in SECTIONS if k != "other"}
        self.loop = 0.0
        self.stack = []

    def section(self, name):
        return _Section(self, name)

    def breakdown(self):
        other = max(self.loop - sum(self.t.values()), 0.0)
        return {**self.t, "other": other}


class _Section:
    __slots__ = ("timers", "name", "t0")

    def __init__(self, timers, name):
        self.timers, self.name = timers, name

    def __enter__(self):
        now = time.perf_counter()
        if self.timers.stack:
            outer = self.timers.stack[-1]
            self.timers.t[outer.name] += now - outer.t0
        self.timers.stack.append(self)
        self.t0 = now

    def __exit__(self, *exc):
        now = time.perf_counter()
        self.timers.t[self.name] += now - self.t0
        self.timers.stack.pop()
        if self.timers.stack:
            self.timers.stack[-1].t0 = now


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
