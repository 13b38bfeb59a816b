"""Time integrators as objects with two halves around the force computation, as LAMMPS'
fixes have ``initial_integrate`` and ``final_integrate``:

    initial(p, dt, x0)  positions (and the first half of the velocities) to t + dt; returns
                     the step's scan made in the same pass (dd_sph/checks.py): the first
                     row with a non-finite force, with a non-finite position (-1: none),
                     the largest squared displacement since the positions ``x0``
    -- the engine rebuilds or refreshes the lists and computes the forces at t + dt --
    final(p, dt)     the rest of the velocity update, the thermostat

``adaptive`` integrators take the next time step from the model after every force
computation; ``lands_on_time`` ones shorten the last step of a run to a time so that
it ends on it. The kernels and the equations are in :mod:`dd_sph.integrate`.
"""
import json

from .integrate import euler_step, half_kick, kinetic_energy, verlet_first_half


class VelocityVerlet:
    """Velocity Verlet (Swope et al. 1982); ``predict`` gives velocity-dependent forces
    the predicted velocity ``vt`` (integrate.py), ``thermostat`` rescales the velocities
    at the end of every step (a :class:`dd_sph.integrate.BussiThermostat` over ``ndof``
    degrees of freedom)."""

    adaptive = False
    lands_on_time = False

    def __init__(self, comm, predict=False, thermostat=None, ndof=1):
        self.comm = comm
        self.predict = predict
        self.thermostat = thermostat
        self.ndof = ndof

    def initial(self, p, dt, x0):
        return verlet_first_half(p.x, p.v, p.vt if self.predict else p.v, p.f, p.mass, x0,
                                 p.n_local, dt, self.predict)

    def final(self, p, dt):
        half_kick(p.v, p.f, p.mass, p.n_local, dt)
        if self.thermostat is not None:  # (collective: the kinetic energy of all ranks)
            ke = self.comm.sum(kinetic_energy(p.v, p.mass, p.n_local))
            p.v[: p.n_local] *= self.thermostat.scale(ke, self.ndof, dt)

    def state(self):
        """The thermostat's random generator state as JSON text ("" without one)."""
        if self.thermostat is None:
            return ""
        return json.dumps(self.thermostat.rng.bit_generator.state)

    def restore(self, state):
        """Continue from a checkpoint's generator ``state`` (a dict, or None)."""
        if self.thermostat is not None and state:
            self.thermostat.rng.bit_generator.state = state


class SymplecticEuler:
    """Symplectic Euler, ``v += dt F / m`` then ``x += dt v``; the particles whose
    ``frozen`` field is set (SPH walls) do not move. ``adaptive``: dt from the model's
    rule after every force computation."""

    lands_on_time = True

    def __init__(self, frozen, adaptive):
        self.frozen = frozen
        self.adaptive = adaptive

    def initial(self, p, dt, x0):
        return euler_step(p.x, p.v, p.f, p.mass, getattr(p, self.frozen), x0, p.n_local, dt)

    def final(self, p, dt):
        pass

    def state(self):
        return ""

    def restore(self, state):
        pass
