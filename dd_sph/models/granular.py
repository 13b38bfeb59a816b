"""Granular contacts (DEM): linear spring-dashpot and viscoelastic Hertz, with planar walls.

Two spheres of radii R_i, R_j touch when the overlap xi = R_i + R_j - r_ij is
positive. With the normal n = (x_i - x_j) / r_ij and the overlap rate
xi_dot = -(v_i - v_j) . n (positive while they approach), the force on i is F n with

    hooke   F = K xi + gamma xi_dot                                      U = K xi^2 / 2
    hertz   F = k (xi^(3/2) + 3/2 A sqrt(xi) xi_dot)                     U = 2/5 k xi^(5/2)
              + eta sqrt(m_eff k) xi^(1/4) xi_dot      (when a restitution is given)

``hertz`` with ``A`` is the viscoelastic law of Brilliantov, Spahn, Hertzsch &
Pöschel (Phys. Rev. E 53, 5382, 1996), with k = 4/3 E* sqrt(R_eff) and
E* = Y / (2 (1 - nu^2)) (1/E* = (1 - nu_i^2)/Y_i + (1 - nu_j^2)/Y_j for one material),
so k = 2 Y sqrt(R_eff) / (3 (1 - nu^2)) as in Brilliantov et al.; R_eff = R_i R_j / (R_i + R_j),
m_eff = m_i m_j / (m_i + m_j). Nothing clamps the tensile force at the end of a
contact, so the analytic restitution of the linear law holds exactly.

The linear dashpot jumps from 0 to gamma xi_dot as a contact starts (and back as it
ends), within a step. Velocity Verlet weighs each force sample by dt (half in each of
two steps), so the jump costs an impulse of up to gamma v dt / 2 that depends on where
in the step the contact starts: a first-order error in e (2 % at e = 0.5 and
dt = t_c / 50). The dashpot force is therefore weighed by w(s), s = xi / (|xi_dot| dt)
the steps since the contact started (or until it ends):

    w = 3 s / 2 (s < 1),   w = 2 - s / 2 (1 <= s < 2),   w = 1 (s >= 2).

For a dashpot force that is constant near the start, the samples at s and s + 1 (each
standing for a step) then carry w(s) + w(s + 1) = s + 3/2 steps of it: exactly the time
from the start to the middle of the step after the second sample, whatever s is; w is
continuous, so an estimate of s that is a little off costs little. The restitution
error becomes second order (0.2 % at e = 0.5 and dt = t_c / 50). The Hertz laws need
no weight: their dashpots vanish with xi.

A wall is the plane of a non-periodic box face; a grain touches it when its centre
is closer than R_i, with the same law, R_eff = R_i and m_eff = m_i (a wall of the
grains' material, infinitely heavy and large).

A target coefficient of normal restitution e replaces the damping (converted once):

    hooke   gamma = 2 beta_hat sqrt(K m_eff),  beta_hat = -ln e / sqrt(pi^2 + ln^2 e),
            from e = exp(-pi beta / omega), beta = gamma / (2 m_eff),
            omega = sqrt(K / m_eff - beta^2); the contact lasts pi / omega.
    hertz   Brilliantov's law has no constant e: 1 - e grows as v^(1/5) (Schwager &
            Pöschel 2008). Given e, the damping is eta sqrt(m_eff k) xi^(1/4) xi_dot
            (Tsuji, Tanaka & Ishida 1992). In the units xi = L s, t = T tau with
            T^2 = m_eff / (k sqrt(L)) and L^(5/4) = v0 sqrt(m_eff / k) a collision is
            s'' = -s^(3/2) - eta s^(1/4) s', s(0) = 0, s'(0) = 1, whatever v0, m_eff
            and k: e depends on eta alone, and eta(e) is found once by bisection on
            that integration (:func:`hertz_eta`).
"""
import functools
import math

import numpy as np
from numba import njit

from .. import setups, sizes
from ..comm import BEGIN, END, any_rank, replay
from ..config import FACES, GrainsConfig, GranularConfig
from ..domain import Box
from ..errors import ConfigError, UserError
from ..integrate import first_half_rows, kick_rows, kinetic_energy, scan_of
from ..integrators import VelocityVerlet
from ..io import readers
from ..kernels.verlet import rows_below
from .base import Column, Field, ForceResult, Initial, Model, Observable, gravitational_energy


@njit(inline="always")
def _normal_force(xi, xidot, meff, reff, hertz, K, gamma, gamma_rel, kcoef, A, eta, dt):
    """(F, U) of one contact with overlap ``xi`` > 0 and overlap rate ``xidot``."""
    if hertz:
        k = kcoef * math.sqrt(reff)
        s = math.sqrt(xi)
        F = k * xi * s + (1.5 * A * k * s + eta * math.sqrt(meff * k) * math.sqrt(s)) * xidot
        return F, 0.4 * k * xi * xi * s
    w = 1.0  # the dashpot's weight near the start and end of a contact (module docstring)
    reach = abs(xidot) * dt
    if xi < 2.0 * reach:
        steps = xi / reach
        w = 1.5 * steps if steps < 1.0 else 2.0 - 0.5 * steps
    return K * xi + w * (gamma + gamma_rel * math.sqrt(K * meff)) * xidot, 0.5 * K * xi * xi


@njit(cache=True, error_model="numpy")
def granular_forces(x, v, radius, mass, nlocal, nbr, first, hertz, K, gamma, gamma_rel, kcoef, A,
                    eta, dt, walls, lo, hi, g, f, order=None):
    """Contact forces from a half Verlet list, wall contacts and gravity on the first
    ``nlocal`` grains; ``v`` are the velocities the dashpots see, ``dt`` the time step.

    ``walls[2 d + s]`` is true where the face ``s`` (0: lower, 1: upper) of axis ``d``
    is a wall. Local pairs act on both grains; a local-ghost pair acts on the local
    only and counts half of its energy and of its contact (the other half is the
    ghost owner's). The rows are taken in ``order`` (all in turn without): the engine's
    is the one the compiled steps split (:func:`granular_steps`). Returns (U, grain
    contacts, wall contacts, largest xi / R_eff).
    """
    _gravity(f, mass, g, nlocal)
    if order is None:
        order = np.arange(nlocal, dtype=np.uint32)
    return _contacts(x, v, radius, mass, nlocal, nbr, first, hertz, K, gamma, gamma_rel, kcoef,
                     A, eta, dt, walls, lo, hi, f, order, 0, nlocal, (0.0, 0.0, 0, 0.0))


@njit(inline="always")
def _gravity(f, mass, g, nlocal):
    for i in range(nlocal):
        m = mass[i]
        f[i, 0] = m * g[0]
        f[i, 1] = m * g[1]
        f[i, 2] = m * g[2]


@njit(cache=True, error_model="numpy")
def _contacts(x, v, radius, mass, nlocal, nbr, first, hertz, K, gamma, gamma_rel, kcoef, A, eta,
              dt, walls, lo, hi, f, order, k0, k1, sums):
    """The contacts of the rows ``order[k0:k1]`` added to ``f`` (which holds gravity) and
    to ``sums`` = (U, grain contacts, wall contacts, largest xi / R_eff)."""
    epot, contacts, wall_contacts, worst = sums
    for k in range(k0, k1):
        i = order[k]
        ri = radius[i]
        mi = mass[i]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for k in range(first[i], first[i + 1]):
            j = nbr[k]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            reach = ri + radius[j]
            if r2 >= reach * reach:
                continue
            r = math.sqrt(r2)
            nx = dx / r
            ny = dy / r
            nz = dz / r
            xi = reach - r
            xidot = -((v[i, 0] - v[j, 0]) * nx + (v[i, 1] - v[j, 1]) * ny
                      + (v[i, 2] - v[j, 2]) * nz)
            reff = ri * radius[j] / reach
            meff = mi * mass[j] / (mi + mass[j])
            F, U = _normal_force(xi, xidot, meff, reff, hertz, K, gamma, gamma_rel, kcoef, A, eta,
                                 dt)
            worst = max(worst, xi / reff)
            fx += F * nx
            fy += F * ny
            fz += F * nz
            if j < nlocal:
                f[j, 0] -= F * nx
                f[j, 1] -= F * ny
                f[j, 2] -= F * nz
                epot += U
                contacts += 1.0
            else:
                epot += 0.5 * U
                contacts += 0.5
        for d in range(3):
            for s in range(2):
                if not walls[2 * d + s]:
                    continue
                gap = x[i, d] - lo[d] if s == 0 else hi[d] - x[i, d]
                xi = ri - gap
                if xi <= 0.0:
                    continue
                into = 1.0 if s == 0 else -1.0  # the wall's normal, pointing into the box
                F, U = _normal_force(xi, -v[i, d] * into, mi, ri, hertz, K, gamma, gamma_rel,
                                     kcoef, A, eta, dt)
                worst = max(worst, xi / ri)
                epot += U
                wall_contacts += 1
                if d == 0:
                    fx += F * into
                elif d == 1:
                    fy += F * into
                else:
                    fz += F * into
        f[i, 0] += fx
        f[i, 1] += fy
        f[i, 2] += fz
    return epot, contacts, wall_contacts, worst


@njit(cache=True, error_model="numpy")
def granular_steps(steps, x, v, vt, f, radius, mass, x0, n, dt, nbr, first, hertz, K, gamma,
                   gamma_rel, kcoef, A, eta, walls, lo, hi, g, order, inner, arrays, xslot, plan,
                   mpi, moved_limit, two_slack, margin):
    """Up to ``steps`` whole steps of the first ``n`` grains in one call, each the
    engine's step with the same kernels in the same order: the first half of velocity
    Verlet with the predicted velocities and its scan (``integrate.first_half_rows``),
    the ghosts' x and vt from their sources (the halo's forward, ``comm.replay``) and
    :func:`granular_forces` in two parts (the contacts of the ``inner`` first rows of
    ``order``, whose neighbours are all up to date, while the last messages travel, then
    those of the others), the last half-kick (``integrate.kick_rows``). It stops, on
    every rank at once (``comm.any_rank``), after the first half of a step whose scan asks
    for the engine on some rank: a non-finite force or position, a displacement since the
    build ``x0`` of more than ``moved_limit`` (skin/2 less the build positions' rounding,
    ``NeighborList.moved``), or one that reaches ``margin`` less ``two_slack``
    (``NeighborList.within`` the escape margin).
    Returns ``(steps done, first bad force row, first bad position row, largest squared
    displacement, (U, contacts, wall contacts, worst overlap))``: the scan is this rank's
    of the step it stopped in (``n``: no such row), the sums those of the last force
    computation."""
    sums = (0.0, 0.0, 0, 0.0)
    for s in range(steps):
        bad_f, bad_x, d2 = first_half_rows(x, v, vt, f, mass, x0, n, dt, True)
        r = math.sqrt(d2)
        if any_rank(bad_f < n or bad_x < n or r > moved_limit or not r + two_slack < margin,
                    mpi):
            return s, bad_f, bad_x, d2, sums
        replay(arrays, xslot, plan, mpi, BEGIN)  # (the last messages travel ...)
        _gravity(f, mass, g, n)
        sums = _contacts(x, vt, radius, mass, n, nbr, first, hertz, K, gamma, gamma_rel, kcoef,
                         A, eta, dt, walls, lo, hi, f, order, 0, inner, (0.0, 0.0, 0, 0.0))
        replay(arrays, xslot, plan, mpi, END)  # (... while the inner rows' contacts are made)
        sums = _contacts(x, vt, radius, mass, n, nbr, first, hertz, K, gamma, gamma_rel, kcoef,
                         A, eta, dt, walls, lo, hi, f, order, inner, n, sums)
        kick_rows(v, f, mass, n, dt)
    return steps, n, n, 0.0, sums


@njit(cache=True, error_model="numpy")
def _hertz_collision(eta, dtau):
    """Restitution and contact time of s'' = -s^(3/2) - eta s^(1/4) s' from s = 0,
    s' = 1 (classical RK4; the contact ends where s returns to 0)."""
    s = 0.0
    u = 1.0
    tau = 0.0
    while True:
        s0 = s
        u0 = u
        k1s = u
        k1u = -_sp(s) ** 3 - eta * math.sqrt(_sp(s)) * u
        s1 = s + 0.5 * dtau * k1s
        u1 = u + 0.5 * dtau * k1u
        k2s = u1
        k2u = -_sp(s1) ** 3 - eta * math.sqrt(_sp(s1)) * u1
        s2 = s + 0.5 * dtau * k2s
        u2 = u + 0.5 * dtau * k2u
        k3s = u2
        k3u = -_sp(s2) ** 3 - eta * math.sqrt(_sp(s2)) * u2
        s3 = s + dtau * k3s
        u3 = u + dtau * k3u
        k4s = u3
        k4u = -_sp(s3) ** 3 - eta * math.sqrt(_sp(s3)) * u3
        s = s + dtau / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s)
        u = u + dtau / 6.0 * (k1u + 2.0 * k2u + 2.0 * k3u + k4u)
        tau += dtau
        if tau > 1000.0:  # so damped that it creeps back without ever leaving: e = 0
            return 0.0, tau
        if s <= 0.0 and tau > dtau:
            # within the last step s(tau) is nearly linear: interpolate the crossing
            frac = s0 / (s0 - s)
            return -(u0 + frac * (u - u0)), tau - dtau + frac * dtau


@njit(inline="always")
def _sp(s):
    """sqrt(max(s, 0)): s^(3/2) = _sp^3 and s^(1/4) = sqrt(_sp)."""
    return math.sqrt(s) if s > 0.0 else 0.0


def hertz_restitution(eta, dtau=2e-4):
    """Restitution of the Tsuji-damped Hertz collision with dimensionless damping ``eta``."""
    return _hertz_collision(eta, dtau)[0]


@functools.lru_cache(maxsize=16)
def hertz_eta(e, tol=1e-10):
    """The damping ``eta`` whose Hertz collision has restitution ``e`` (bisection; 35
    integrations, 30 ms, kept for the next model of the same ``e``: the set-up makes the
    model twice, once to size the arrays)."""
    if e >= 1.0:
        return 0.0
    lo, hi = 0.0, 1.0
    while hertz_restitution(hi) > e:
        hi *= 2.0
    while hi - lo > tol * max(hi, 1.0):
        mid = 0.5 * (lo + hi)
        if hertz_restitution(mid) > e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def grain_mass(density, radius):
    """density 4/3 pi R^3."""
    return density * 4.0 / 3.0 * math.pi * np.asarray(radius, dtype=np.float64) ** 3


def hooke_gamma_rel(e):
    """gamma / sqrt(K m_eff) = 2 beta_hat for a restitution e of the linear spring-dashpot."""
    le = math.log(e)
    return -2.0 * le / math.sqrt(math.pi ** 2 + le * le)


def rayleigh_time(radius, density, young, poisson):
    """Rayleigh-wave crossing time of a grain, pi R sqrt(rho / G) / (0.1631 nu + 0.8766),
    G = Y / (2 (1 + nu)): the usual bound on a Hertz DEM time step."""
    shear = young / (2.0 * (1.0 + poisson))
    if not shear > 0.0:  # (a modulus so small that G underflows: no time scale at all)
        return math.inf
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * poisson + 0.8766)


MODEL_KEYS = {"hooke": ("stiffness", "damping"), "hertz": ("young", "poisson", "dissipation")}


class Granular(Model):
    """Grains: contacts, walls and gravity in one kernel, velocity Verlet with the
    predicted velocities ``vt`` that the dashpots see."""

    name = "granular"
    title = "Grains"
    face_walls = True
    fields = {"radius": Field(np.float64, (), "radius", "m"), "vt": Field(np.float64, (3,))}
    forward = ("x", "vt")
    columns = (Column("ke", "KinEng", ".8g"), Column("pe", "PotEng", ".8g"),
               Column("contacts", "Contacts", ".0f"), Column("wall_contacts", "WallCont", ".0f"),
               Column("coordination", "Coord", ".4f"), Column("overlap", "MaxOverlap", ".4g"))
    observables = (Observable("kinetic_energy", "ke", "J"),
                   Observable("potential_energy", "pe", "J"),
                   Observable("total_energy", "etotal", "J"), Observable("contacts", "contacts"),
                   Observable("wall_contacts", "wall_contacts"),
                   Observable("coordination", "coordination"),
                   Observable("overlap_max", "overlap"))
    tables = {"granular": GranularConfig, "grains": GrainsConfig}
    needs = {"grains": "[granular] needs [grains] with [[grains.blocks]] or grains.positions"}
    job = "granular"
    box_need = "a granular job needs the box size"
    setup_bytes_per_particle = 330
    run_bytes_per_particle = 280
    bytes_per_pair = 5

    # ---------------------------------------------------------------- the job file
    @classmethod
    def foreign(cls, table, owner):
        return (f"[{table}] does not belong to a granular job: it places its particles with "
                "[grains]")

    @classmethod
    def validate(cls, cfg):
        g, periodic = cfg.granular.gravity, cfg.box.periodic
        if any(g) and all(periodic[d] for d in range(3) if g[d] != 0.0):
            axes = [("xyz")[d] for d in range(3) if g[d] != 0.0]
            raise ConfigError(f"granular.gravity = {list(g)} only acts along periodic axes "
                              f"({', '.join(axes)}): the grains would fall forever; make a "
                              "face a floor with box.periodic (e.g. [true, true, false])")

    @classmethod
    def idle(cls, cfg, add):
        model = cfg.granular.model
        other = "hertz" if model == "hooke" else "hooke"
        add("granular", MODEL_KEYS[other],
            f"belongs to model = {other!r}; this job has granular.model = {model!r}")
        g = cfg.grains
        if g.read:
            add("grains", ("blocks", "positions", "radii", "velocities", "radius", "spacing",
                           "jitter", "seed"),
                f"has no effect: grains.read = {g.read!r} places the grains and gives their "
                "radii; leave it out")
            if readers.format_of(g.read, g.format) not in readers.MULTI_FRAME:
                add("grains", ("frame",), "has no effect: a LAMMPS data file holds one "
                    "configuration; leave it out")
            return
        add("grains", ("format", "frame"), "has no effect without grains.read; leave it out")
        if not cfg.grains.blocks:
            add("grains", ("spacing", "jitter", "seed"),
                "has no effect: there are no [[grains.blocks]] (explicit grains are placed as "
                "given): leave it out")

    @classmethod
    def parts(cls, cfg):
        g = cfg.grains
        if g.read:
            return [("read grains", f"grains.read = {g.read!r}", len(grain_file(g)[0].x))]
        spacing = f", grains.spacing = {g.spacing:g}" if g.spacing is not None else ""
        blocks = sum(sizes.block_count(b, g.lattice_spacing) for b in g.blocks)
        return [("grains of blocks", f"grains.radius = {list(g.radius)}{spacing}", blocks),
                ("explicit grains", "grains.positions", len(g.positions))]

    @classmethod
    def packing_density(cls, cfg):
        g = cfg.grains
        return g.lattice_spacing ** -3.0 if g.blocks and not g.read else None


    def __init__(self, cfg):
        g, grains = cfg.granular, cfg.grains
        self.order, self.inner = None, 0  # the contacts' row order (rebuilt: every build)
        self.hertz = g.model == "hertz"
        self.density = g.density
        if grains.read:
            radius = grain_file(grains)[1]
            r_max = float(radius.max(initial=0.0))
            r_min = float(radius.min(initial=r_max))
        else:
            r_max, r_min = grains.radius_range
        self.cutoff = 2.0 * r_max
        self.default_skin = 0.5 * r_max
        self.K = g.stiffness
        self.gamma = g.damping or 0.0
        self.A = g.dissipation or 0.0
        self.kcoef = 4.0 / 3.0 * g.young / (2.0 * (1.0 - g.poisson ** 2))
        e = g.restitution
        self.gamma_rel = hooke_gamma_rel(e) if (e is not None and not self.hertz) else 0.0
        self.eta = hertz_eta(e) if (e is not None and self.hertz) else 0.0
        self.gravity = np.array(g.gravity, dtype=np.float64)
        periodic = cfg.box.periodic
        self.walls = np.array([not periodic[d] for d in range(3) for _ in range(2)], dtype=np.bool_)
        lo = np.asarray(cfg.box.origin, dtype=np.float64)
        self.lo, self.hi = lo, lo + np.asarray(cfg.box.edges, dtype=np.float64)
        m_min = float(grain_mass(g.density, r_min))
        if self.hertz:  # a tenth of the Rayleigh time of the smallest grain
            self.default_dt = 0.1 * rayleigh_time(r_min, g.density, g.young, g.poisson)
        else:  # a 50th of the undamped contact time of two of the lightest grains
            self.default_dt = math.pi * math.sqrt(0.5 * m_min / g.stiffness) / 50.0
        if cfg.integrator.dt is None and not 0.0 < self.default_dt < math.inf:
            keys = "young, poisson" if self.hertz else "stiffness"
            raise UserError(f"granular.density, grains.radius and granular.{keys} give the "
                            f"time step {self.default_dt:g}: give physical values or "
                            "integrator.dt")

    def initial(self, cfg):
        """Grains of the blocks (lattice order), then the explicit ones, or those of
        ``grains.read`` (:func:`grains_from_file`); masses from radii."""
        g, b = cfg.grains, cfg.box
        box = Box.from_edges(b.edges, b.origin, b.periodic)
        if g.read:
            return grains_from_file(g, box, self.density)
        x, radius = setups.grain_blocks(g.blocks, g.lattice_spacing, g.jitter, *g.radius, g.seed)
        n_blocks = len(x)
        if g.positions:
            x = np.vstack([x, np.array(g.positions, dtype=np.float64).reshape(-1, 3)])
            radius = np.r_[radius, g.radii if g.radii else [g.radius[1]] * len(g.positions)]
        setups.check_inside(x, box.lo, box.hi)
        setups.check_grains(x, radius, box.lo, box.hi, box.periodic, first_checked=n_blocks)
        v = np.zeros_like(x)
        if g.velocities:
            v[n_blocks:] = g.velocities
        return Initial(box, box, x, v, grain_mass(self.density, radius),
                       np.zeros(len(x), dtype=np.int32), {"radius": radius, "vt": v})

    def integrator(self, cfg, comm):
        return VelocityVerlet(comm, predict=True)

    def walled(self, interior):
        return FACES  # every face that is not periodic is a wall

    def compute(self, p, nbr, first, ghosts, t, dt, energy=True):
        """Forces on the locals; this rank's contact energy and contacts, the worst overlap
        (``dt`` weighs the linear dashpot at the start and end of a contact)."""
        epot, contacts, wall_contacts, worst = granular_forces(
            p.x, p.vt, p.radius, p.mass, p.n_local, nbr, first, self.hertz, self.K, self.gamma,
            self.gamma_rel, self.kcoef, self.A, self.eta, dt, self.walls, self.lo, self.hi,
            self.gravity, p.f, self.order)
        return _result(epot, contacts, wall_contacts, worst)

    def rebuilt(self, p, nbr, first, ghosts):
        """The rows' order for the contacts: first those whose neighbours all lie below
        the halo's late rows (``ghosts.late``), which the compiled steps compute while the
        last messages travel (:func:`granular_steps`), then the others; every step takes
        this order, so the bits are the same either way."""
        self.order, self.inner = rows_below(nbr, first, p.n_local, ghosts.late)

    fuses = True

    def fused_steps(self, p, nbr, first, x0, plan, dt, steps, limits):
        """Up to ``steps`` whole steps in one compiled call (:func:`granular_steps`)."""
        done, bad_f, bad_x, d2, sums = granular_steps(
            steps, p.x, p.v, p.vt, p.f, p.radius, p.mass, x0, p.n_local, dt, nbr, first,
            self.hertz, self.K, self.gamma, self.gamma_rel, self.kcoef, self.A, self.eta,
            self.walls, self.lo, self.hi, self.gravity, self.order, self.inner, *plan, *limits)
        stopped = done < steps
        scan = scan_of((bad_f, bad_x, d2), p.n_local) if stopped else None
        return done, scan, _result(*sums) if done else None

    def observe(self, sim):
        """Total kinetic and potential energy (gravity from the box's lower corner plus the
        elastic contact energy) in J, grain-grain and grain-wall contacts, the mean
        coordination number Z = 2 contacts / N (walls not counted), the largest overlap
        xi / R_eff."""
        p, n, r = sim.p, sim.p.n_local, sim.result
        pe_grav = gravitational_energy(p.mass[:n], p.x[:n], self.gravity, sim.box)
        ke, pe, contacts, walls = sim.comm.sum_array(np.array(
            [kinetic_energy(p.v, p.mass, n), pe_grav + r.sums["epot"], r.sums["contacts"],
             float(r.sums["wall_contacts"])]))
        overlap = sim.comm.max(r.maxima["overlap"])
        return {"ke": ke, "pe": pe, "etotal": ke + pe, "contacts": round(contacts),
                "wall_contacts": round(walls),
                "coordination": 2.0 * contacts / max(sim.natoms, 1), "overlap": overlap}


def _result(epot, contacts, wall_contacts, worst):
    return ForceResult(sums={"epot": epot, "contacts": contacts, "wall_contacts": wall_contacts},
                       maxima={"overlap": worst})


def grain_file(g):
    """``(snapshot, radii)`` of ``grains.read``; a file without radii is refused."""
    snap = readers.read(g.read, g.format, g.frame, key="grains", box=False)
    if snap.radius is None:
        column = ("a radius (or Radius) column in Properties" if readers.format_of(
            g.read, g.format) == "extxyz" else "a /particles/all/radius element")
        raise UserError(f"{snap.path} gives no radii: grains.read needs one per grain "
                        f"({column})")
    return snap, snap.radius


def grains_from_file(g, box, density):
    """The :class:`Initial` of ``grains.read``: the file's positions (wrapped along the
    job's periodic axes, the images crossed counted on the file's image flags), radii and
    velocities (else at rest), in the file's order (H5MD: by id), at the file's step and
    time (a frame goes on from there); a grain outside the box is refused naming its line
    (or id). Overlaps are contacts, as a frame of a run holds them: they are not refused.
    A frame holds no predicted velocities: they start as the velocities (a checkpoint's
    own are kept only by a restart), which velocity-dependent contacts feel at once."""
    snap, radius = grain_file(g)
    x, image, out = snap.wrapped(box)
    if len(out):
        k = out[0]
        raise UserError(f"{snap.where(k)}: the grain at {snap.x[k].tolist()} is outside the box "
                        f"[{box.lo.tolist()}, {box.hi.tolist()}) (box.origin to box.origin + "
                        f"box.edges; {len(out)} grains outside in all)")
    v = np.zeros_like(x) if snap.v is None else snap.v.copy()
    return Initial(box, box, x, v, grain_mass(density, radius), np.zeros(len(x), dtype=np.int32),
                   {"radius": radius.copy(), "vt": v.copy(), "image": image},
                   snap.step, snap.time)
