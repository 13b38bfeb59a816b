"""Single collisions run through the whole simulator: what restitution, contact time and
bounce a ``[granular]`` contact law gives at a time step.

``head_on`` sends two grains at each other in free space; the contact starts at
gap / v0 (free flight) and ends where the outgoing free flight extrapolates to zero
gap, so neither time depends on the step. ``drop`` lets a grain fall on the floor and
returns the highest point of its lowest surface after the bounce.
"""
import math

from . import config
from .models.granular import grain_mass
from .simulation import Simulation

def head_on(law, v0, dt, r1=1e-3, r2=1e-3, gap=2e-4, density=2500.0, duration=None):
    """(restitution, contact time) of grains of radii r1, r2 meeting at relative speed v0.

    ``law`` is a ``[granular]`` table (gravity is switched off); ``duration`` is how long
    to run after the contact starts (default 1 ms). One rank.
    """
    L = 20.0 * max(r1, r2) + gap
    x1 = [5.0 * r1, L / 2, L / 2]
    x2 = [5.0 * r1 + r1 + r2 + gap, L / 2, L / 2]
    m1, m2 = float(grain_mass(density, r1)), float(grain_mass(density, r2))
    v1, v2 = v0 * m2 / (m1 + m2), -v0 * m1 / (m1 + m2)  # centre of mass at rest
    cfg = config.from_dict({
        "granular": {"density": density, **law, "gravity": [0.0, 0.0, 0.0]},
        "grains": {"radius": [min(r1, r2), max(r1, r2)], "positions": [x1, x2],
                   "radii": [r1, r2], "velocities": [[v1, 0.0, 0.0], [v2, 0.0, 0.0]]},
        "box": {"edges": [L, L, L]}, "integrator": {"dt": dt}, "run": {"thermo_every": 0}})
    sim = Simulation(cfg, out=None)
    duration = 1e-3 if duration is None else duration
    sim.run(int((gap / v0 + duration) / dt) + 1)
    a = sim.gather()
    u = a["v"][1, 0] - a["v"][0, 0]
    if not u > 0:
        raise RuntimeError(f"the grains are still in contact after {duration:g} s: run longer")
    t_end = sim.time - (a["x"][1, 0] - a["x"][0, 0] - r1 - r2) / u
    return u / v0, t_end - gap / v0


def drop(law, height, dt, radius=1e-3, density=2500.0, g=9.81, until=3.0):
    """Highest point of the lowest surface of a grain dropped from ``height`` above the
    floor, after its first bounce (sampled every 1/100 of the fall time). One rank."""
    cfg = config.from_dict({
        "granular": {"density": density, **law, "gravity": [0.0, 0.0, -g]},
        "grains": {"radius": [radius, radius], "positions": [[5 * radius, 5 * radius,
                                                              radius + height]]},
        "box": {"edges": [10 * radius, 10 * radius, 2 * height + 4 * radius],
                "periodic": [True, True, False]},
        "integrator": {"dt": dt}, "run": {"thermo_every": 0}})
    sim = Simulation(cfg, out=None)
    fall = math.sqrt(2.0 * height / g)
    sim.run(int(1.2 * fall / dt))  # past the bounce
    top, chunk = 0.0, max(int(0.01 * fall / dt), 1)
    while sim.time < until * fall:
        sim.run(chunk)
        top = max(top, float(sim.gather()["x"][0, 2]) - radius)
    return top
