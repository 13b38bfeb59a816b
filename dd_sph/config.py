"""Every setting of a job as frozen dataclasses, loaded from TOML and validated.

A job file has one table per dataclass below (``[system]``, ``[box]``, ...).
Loading checks names (unknown keys, with the nearest known one suggested), required
keys, types, and values, and refuses a key that would have no effect on the job (one of
another force law or of a mode that is off); every message names the key, the value and
what is allowed.
``--set section.key=value`` overrides are applied to the TOML tables before
loading, so they are checked the same way.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ConfigError

Vec3 = tuple[float, float, float]


def _f(default, doc):
    """A dataclass field with a default and the one line the configuration reference shows."""
    return field(default=default, metadata={"doc": doc})


def _required(doc):
    """A dataclass field the job file must give (no default): loading names it when missing."""
    return field(metadata={"doc": doc})


@dataclass(frozen=True)
class SystemConfig:
    """Initial particles: a lattice (``fcc``, ``bcc``, ``sc``), explicit ``positions``, or a file (``read``)."""

    lattice: str = _f("fcc", "`fcc`, `bcc`, `sc`, or `none` for explicit `positions`")
    density: float = _f(0.8442, "reduced number density of the lattice")
    cells: tuple[int, int, int] = _f((10, 10, 10), "unit cells along x, y, z")
    positions: tuple[Vec3, ...] = _f((), "explicit particles `[[x, y, z], ...]` (lattice = `none`)")
    velocities: tuple[Vec3, ...] = _f((), "explicit velocities, one per position (default: seeded Gaussian)")
    types: tuple[int, ...] = _f((), "explicit types, one per position (default: 0)")
    read: str = _f("", "particles, box and (where the file has them) velocities, types and masses from this file, relative to the working directory (see [Starting from a file](#starting-from-a-file))")
    format: str = _f("auto", "format of `read`: `lammps-data`, `extxyz`, `h5md` (a trajectory segment or checkpoint), or `auto` from the suffix (.data/.lmp/data.NAME, .xyz/.extxyz, .h5/.h5md)")
    frame: int = _f(-1, "frame of a `read` file of several (extxyz, H5MD trajectory); negative: from the end")
    mass: float | tuple[float, ...] | None = _f(None, "mass of every particle, or a list of one per type; default 1 (or the masses `read` gives)")
    temperature: float = _f(1.0, "initial temperature; velocities are scaled to it exactly")
    seed: int = _f(12345, "seed of the initial velocities (hash of seed and particle id)")

    def validate(self):
        _choice("system.lattice", self.lattice, ("fcc", "bcc", "sc", "none"))
        if self.read:
            from .io.readers import FORMATS, format_of
            _choice("system.format", self.format, ("auto",) + FORMATS)
            if format_of(self.read, self.format) is None:
                raise ConfigError(f"system.read = {self.read!r}: its suffix names no format; "
                                  "give system.format = " + ", ".join(map(repr, FORMATS)))
        elif self.lattice == "none":
            if not self.positions:
                raise ConfigError("system.positions is empty: with system.lattice = \"none\" "
                                  "give the particles as a list of [x, y, z]")
            for key, seq in (("velocities", self.velocities), ("types", self.types)):
                if seq and len(seq) != len(self.positions):
                    raise ConfigError(f"system.{key} has {len(seq)} entries but system.positions "
                                      f"has {len(self.positions)}: give one per particle or none")
            if any(t < 0 for t in self.types):
                raise ConfigError(f"system.types = {list(self.types)}: types are integers >= 0")
        else:
            _positive("system.density", self.density)
            if any(c < 1 for c in self.cells):
                raise ConfigError(f"system.cells = {list(self.cells)}: each count must be >= 1")
        if isinstance(self.mass, tuple):
            if not self.mass:
                raise ConfigError("system.mass = []: give a mass, or one per type")
            for t, m in enumerate(self.mass):
                _positive(f"system.mass[{t}]", m)
        elif self.mass is not None:
            _positive("system.mass", self.mass)
        _nonnegative("system.temperature", self.temperature)
        _seed("system.seed", self.seed)


@dataclass(frozen=True)
class BoxConfig:
    """Box ``[origin, origin + edges)``; ``edges`` may be left out for a lattice (cells * a)."""

    edges: Vec3 | None = _f(None, "box edges; default for a lattice: cells times the lattice constant")
    origin: Vec3 = _f((0.0, 0.0, 0.0), "lower corner of the box")
    periodic: tuple[bool, bool, bool] = _f((True, True, True), "periodic along x, y, z")

    def validate(self):
        if self.edges is not None:
            for d, e in zip("xyz", self.edges):
                if not e > 0:
                    raise ConfigError(f"box.edges = {list(self.edges)}: the {d} edge must be > 0")


@dataclass(frozen=True)
class LJPair:
    """Lennard-Jones coefficients of one type pair."""

    types: tuple[int, int] = _f((0, 0), "the two particle types")
    epsilon: float = _f(1.0, "well depth")
    sigma: float = _f(1.0, "zero-crossing distance")
    cutoff: float = _f(2.5, "truncation radius r_c")


@dataclass(frozen=True)
class LJConfig:
    """Truncated Lennard-Jones; unlisted unlike pairs mix geometrically from the like pairs."""

    pairs: tuple[LJPair, ...] = _f((LJPair(),), "`[[lj.pairs]]` tables: types, epsilon, sigma, cutoff")
    shift: bool = _f(False, "shift U so that U(r_c) = 0")
    tail: bool = _f(False, "add the long-range corrections for r > r_c (g(r) = 1 there) to E_pair "
                    "and Press, as LAMMPS' `pair_modify tail yes`")

    def validate(self):
        if not self.pairs:
            raise ConfigError("lj.pairs is empty: give at least [[lj.pairs]] types = [0, 0]")
        given = set()
        for k, p in enumerate(self.pairs):
            key = f"lj.pairs[{k}]"
            if min(p.types) < 0:
                raise ConfigError(f"{key}.types = {list(p.types)}: types are integers >= 0")
            _positive(f"{key}.epsilon", p.epsilon)
            _positive(f"{key}.sigma", p.sigma)
            _positive(f"{key}.cutoff", p.cutoff)
            big = 12.0 * max(math.log(p.sigma), math.log(p.sigma / p.cutoff))
            if big + math.log(48.0 * p.epsilon) > 700.0 or big > 700.0:  # (e^709: a double's end)
                raise ConfigError(f"{key}: epsilon = {p.epsilon!r}, sigma = {p.sigma!r} and "
                                  f"cutoff = {p.cutoff!r} make the coefficient 48 epsilon "
                                  "sigma^12 or (sigma/cutoff)^12 overflow a double: give "
                                  "them in units where they are near 1")
            pair = tuple(sorted(p.types))
            if pair in given:
                raise ConfigError(f"{key}.types = {list(p.types)}: this pair is already given above")
            given.add(pair)
        ntypes = 1 + max(max(p.types) for p in self.pairs)
        for t in range(ntypes):
            if (t, t) not in given:
                raise ConfigError(f"lj.pairs has no entry for types = [{t}, {t}]: every like pair "
                                  "needs coefficients (unlike pairs are mixed from them)")

    @property
    def ntypes(self):
        return 1 + max(max(p.types) for p in self.pairs)


def _check_pair_types(key, pairs, what):
    """Types >= 0, each pair once, and every pair of the types 0..max listed: a table or a
    user law has no mixing rule for the unlike pairs (LAMMPS asks a pair_coeff for each)."""
    if not pairs:
        raise ConfigError(f"{key} is empty: give at least [[{key}]] types = [0, 0] with its {what}")
    given = set()
    for k, p in enumerate(pairs):
        if min(p.types) < 0:
            raise ConfigError(f"{key}[{k}].types = {list(p.types)}: types are integers >= 0")
        pair = tuple(sorted(p.types))
        if pair in given:
            raise ConfigError(f"{key}[{k}].types = {list(p.types)}: this pair is already given above")
        given.add(pair)
    ntypes = 1 + max(max(p.types) for p in pairs)
    for a in range(ntypes):
        for b in range(a, ntypes):
            if (a, b) not in given:
                raise ConfigError(f"{key} has no entry for types = [{a}, {b}]: every pair of the "
                                  f"types 0..{ntypes - 1} needs its {what} (there is no mixing rule)")


@dataclass(frozen=True, kw_only=True)
class TablePair:
    """The tabulated potential of one type pair: a section of a LAMMPS table file."""

    types: tuple[int, int] = _f((0, 0), "the two particle types")
    file: str = _required("the table file (LAMMPS `pair_style table` format; relative to the current directory)")
    keyword: str = _required("the keyword of the file's section for this pair")
    cutoff: float | None = _f(None, "truncation radius r_c (default: the section's last r)")


@dataclass(frozen=True)
class TableConfig:
    """Tabulated pair potential, as LAMMPS' `pair_style table style N`: per type pair a section of a table file, looked up in N points evenly spaced in r^2; energies from the file's energy column, forces from its force column."""

    pairs: tuple[TablePair, ...] = _f((), "`[[table.pairs]]` tables: types, file, keyword, cutoff")
    style: str = _f("linear", "`linear` or `spline` interpolation in r^2 between the N points")
    n: int = _f(1000, "points N of the lookup table, from the section's first r to r_c")

    def validate(self):
        _choice("table.style", self.style, ("linear", "spline"))
        if self.n < 2:
            raise ConfigError(f"table.n = {self.n}: the lookup table needs at least 2 points")
        _check_pair_types("table.pairs", self.pairs, "table")
        for k, p in enumerate(self.pairs):
            if p.cutoff is not None:
                _positive(f"table.pairs[{k}].cutoff", p.cutoff)
            if not p.file:
                raise ConfigError(f"table.pairs[{k}].file is empty: give the table file")

    @property
    def ntypes(self):
        return 1 + max(max(p.types) for p in self.pairs)


@dataclass(frozen=True, kw_only=True)
class LawPair:
    """The parameters of the user's pair law for one type pair."""

    types: tuple[int, int] = _f((0, 0), "the two particle types")
    params: tuple[float, ...] = _f((), "the parameters passed to the function (the same count for every pair)")
    cutoff: float = _required("truncation radius r_c")


@dataclass(frozen=True)
class PairConfig:
    """A pair law written in Python and compiled by Numba (as HOOMD's custom pair forces): `function(r2, params)` returns (U, F/r) for r^2 < r_c^2, the force on i being (F/r) (x_i - x_j)."""

    function: str = _required("`\"file.py:name\"` (a Python file, relative to the current directory, and a function in it) or a name given to `dd_sph.models.pair_law.register`")
    pairs: tuple[LawPair, ...] = _f((), "`[[pair.pairs]]` tables: types, params, cutoff")
    shift: bool = _f(False, "shift U so that U(r_c) = 0")

    def validate(self):
        _check_pair_types("pair.pairs", self.pairs, "params and cutoff")
        for k, p in enumerate(self.pairs):
            _positive(f"pair.pairs[{k}].cutoff", p.cutoff)
            if len(p.params) != len(self.pairs[0].params):
                raise ConfigError(f"pair.pairs[{k}].params has {len(p.params)} values but "
                                  f"pair.pairs[0].params has {len(self.pairs[0].params)}: the "
                                  "function takes as many for every pair")
        path, sep, name = self.function.rpartition(":")
        if sep and not (path and name.isidentifier()):
            raise ConfigError(f"pair.function = {self.function!r}: expected \"file.py:name\" "
                              "(a Python file and the name of a function in it)")
        if not sep and not self.function.isidentifier():
            raise ConfigError(f"pair.function = {self.function!r}: expected \"file.py:name\" or "
                              "the name of a registered pair law")

    @property
    def ntypes(self):
        return 1 + max(max(p.types) for p in self.pairs)


@dataclass(frozen=True)
class SPHConfig:
    """Weakly compressible SPH (Müller et al. 2003): poly6 density, spiky pressure; viscosity after Morris et al. (1997)."""

    rho0: float = _f(1000.0, "rest density (kg/m^3)")
    k: float = _f(400.0, "stiffness of p = k (rho - rho0) (m^2/s^2); sound speed c = sqrt(k)")
    mu: float = _f(0.001, "dynamic viscosity (Pa s)")
    h_over_dx: float = _f(2.0, "support radius h of the smoothing functions over the particle spacing")
    kernel: str = _f("poly6_spiky", "`poly6_spiky` (Müller et al. 2003: poly6 density, spiky gradient) or "
                                    "`wendland_c2` (Wendland 1995; h_over_dx 2.4 to 2.6, 60 to 80 neighbours)")
    viscosity: str = _f("morris", "`morris` (Morris, Fox & Zhu 1997: laminar, exact on a linear shear) or "
                                  "`muller` (the viscosity Laplacian of Müller et al. 2003; poly6_spiky only)")
    eos: str = _f("linear", "`linear` p = k (rho - rho0), or `tait` p = rho0 k / 7 ((rho/rho0)^7 - 1)")
    pressure: str = _f("monaghan", "pair pressure force: `monaghan` (p_i/rho_i^2 + p_j/rho_j^2, consistent) "
                                   "or `muller` ((p_i + p_j)/(2 rho_i rho_j): half of -grad p)")
    alpha: float = _f(0.3, "Monaghan artificial viscosity; damps the energy the spiky/poly6 mismatch injects")
    density: str = _f("summation", "`summation` (rho_i = sum_j m_j W_ij) or `continuity` (d rho/dt = sum_j m_j v_ij . grad W_ij, with δ-SPH)")
    delta: float = _f(0.1, "δ-SPH density diffusion (Molteni & Colagrossi 2009; Antuono et al. 2010) with `continuity`; 0: none")
    gradient_correction: bool = _f(True, "correct the pressure gradient per particle (Bonet & Lok 1999)")
    background_pressure: float = _f(0.0, "pressure pb added to the equation of state (Pa): keeps p > 0 in a flow without a free surface (a Taylor–Green vortex), where negative pressure clumps particles")
    clamp_negative: bool = _f(True, "clamp negative pressure to 0 (no tensile instability at the free surface)")
    gravity: Vec3 = _f((0.0, -9.81, 0.0), "body force per unit mass (m/s^2)")
    gravity_ramp: float = _f(0.0, "seconds over which gravity is switched on smoothly (0: at once)")
    cfl: float = _f(0.25, "adaptive time step: dt <= cfl h / (c + v_max)")
    viscous: float = _f(0.125, "adaptive time step: dt <= viscous (h/2)^2 rho0 / mu (Morris et al. 1997, h/2 the smoothing length)")
    force: float = _f(0.25, "adaptive time step: dt <= force sqrt(h / a_max)")

    def validate(self):
        for key in ("cfl", "viscous", "force"):
            _positive(f"sph.{key}", getattr(self, key))
        _positive("sph.rho0", self.rho0)
        _positive("sph.k", self.k)
        _nonnegative("sph.mu", self.mu)
        _nonnegative("sph.alpha", self.alpha)
        _nonnegative("sph.background_pressure", self.background_pressure)
        _nonnegative("sph.gravity_ramp", self.gravity_ramp)
        if not self.h_over_dx > 1.0:
            raise ConfigError(f"sph.h_over_dx = {self.h_over_dx!r}: must be > 1 (a particle needs neighbours: "
                              "at 1 the nearest lattice site is on the edge of the support, where W = 0)")
        _choice("sph.eos", self.eos, ("linear", "tait"))
        _choice("sph.pressure", self.pressure, ("monaghan", "muller"))
        _choice("sph.kernel", self.kernel, ("poly6_spiky", "wendland_c2"))
        _choice("sph.density", self.density, ("summation", "continuity"))
        _nonnegative("sph.delta", self.delta)
        _choice("sph.viscosity", self.viscosity, ("morris", "muller"))
        if self.viscosity == "muller" and self.kernel != "poly6_spiky":
            raise ConfigError(f"sph.viscosity = \"muller\" needs sph.kernel = \"poly6_spiky\" (the "
                              f"viscosity Laplacian is that kernel's), not {self.kernel!r}: use "
                              "sph.viscosity = \"morris\"")


@dataclass(frozen=True)
class Block:
    """An axis-aligned box ``[lo, hi)``."""

    lo: Vec3 = _required("lower corner [x, y, z]")
    hi: Vec3 = _required("upper corner [x, y, z]")


def check_blocks(key, blocks, least, spacing, overlap):
    """Blocks ``key[k]`` with lo < hi and every edge at least ``least``, the lattice spacing
    (``spacing`` names it; a thinner block holds no layer of particles), none overlapping
    another (``overlap`` says why not)."""
    for k, b in enumerate(blocks):
        where = f"{key}[{k}]"
        for d, (low, high) in enumerate(zip(b.lo, b.hi)):
            if not low < high:
                raise ConfigError(f"{where} = {list(b.lo)}..{list(b.hi)}: lo must be below hi "
                                  f"along {'xyz'[d]} (lo {low:g}, hi {high:g})")
        if any(high - low < least for low, high in zip(b.lo, b.hi)):
            raise ConfigError(f"{where} = {list(b.lo)}..{list(b.hi)}: each edge must be at "
                              f"least {spacing}")
        for m, c in enumerate(blocks[:k]):
            if _overlap(b, c):
                raise ConfigError(f"{where} overlaps {key}[{m}]: {overlap}")


def _overlap(a, b):
    """Whether two blocks share a volume (touching faces do not)."""
    return all(min(h1, h2) > max(l1, l2) for l1, h1, l2, h2 in zip(a.lo, a.hi, b.lo, b.hi))


@dataclass(frozen=True)
class FluidConfig:
    """SPH fluid: blocks filled with a simple-cubic lattice of spacing `dx` (first layer dx/2 from a face), or particles read from a file."""

    dx: float = _f(0.01, "particle spacing (m); the mass makes the lattice's summation density rho0")
    blocks: tuple[Block, ...] = _f((), "`[[fluid.blocks]]` tables: lo, hi")
    hydrostatic: bool = _f(False, "start each block in hydrostatic equilibrium: p = rho0 g d at the depth d below its top (g the magnitude of sph.gravity), rho from the equation of state (with sph.density = `continuity`); with `read`, d below the highest fluid particle plus dx/2")
    read: str = _f("", "fluid particles (positions, and velocities where the file has them) from this file instead of blocks, relative to the working directory: species 0 (or `fluid`) are fluid, 1 (or `wall`) fixed wall particles")
    format: str = _f("auto", "format of `read`: `lammps-data`, `extxyz` (a plain XYZ file too), `h5md` (a trajectory segment or checkpoint), or `auto` from the suffix")
    frame: int = _f(-1, "frame of a `read` file of several (extxyz, H5MD trajectory); negative: from the end")

    def validate(self):
        _positive("fluid.dx", self.dx)
        if self.read:
            _particle_file("fluid", self.read, self.format)
        elif not self.blocks:
            raise ConfigError("fluid.blocks is empty: give at least one [[fluid.blocks]] with lo "
                              "and hi, or the particles' file as fluid.read")
        check_blocks("fluid.blocks", self.blocks, self.dx, f"fluid.dx = {self.dx:g}",
                      "their particles would coincide; make the blocks touch instead")


def _particle_file(table, read, fmt):
    """``{table}.read`` and ``{table}.format``: a known format, or a suffix that names one."""
    from .io.readers import FORMATS, format_of
    _choice(f"{table}.format", fmt, ("auto",) + FORMATS)
    if format_of(read, fmt) is None:
        raise ConfigError(f"{table}.read = {read!r}: its suffix names no format; "
                          f"give {table}.format = " + ", ".join(map(repr, FORMATS)))


@dataclass(frozen=True)
class MovingWall:
    """A wall face moving along itself at a prescribed velocity (Couette flow, a lid-driven cavity); its particles stay in place."""

    face: str = _required("the face, e.g. \"y+\"")
    velocity: Vec3 = _required("velocity [vx, vy, vz] (m/s), along the face")


@dataclass(frozen=True)
class WallsConfig:
    """Fixed boundary particles closing every non-periodic face (but `open`), box obstacles, and wall particles read from a file."""

    layers: int = _f(3, "layers of wall particles (at least h / dx); 0: none, the walls are read from a file")
    open: tuple[str, ...] = _f((), "faces without a wall, e.g. [\"y+\"]: a particle leaving one stops the run")
    obstacles: tuple[Block, ...] = _f((), "`[[walls.obstacles]]` boxes filled with wall particles: lo, hi")
    model: str = _f("summation", "`adami` (Adami, Hu & Adams 2012: pressure extrapolated from the fluid, "
                                 "no-slip velocity) or `summation` (walls sum their density like fluid)")
    free_slip: tuple[str, ...] = _f((), "faces whose wall exerts no shear on the fluid, e.g. [\"y+\"] (the others are no-slip)")
    moving: tuple[MovingWall, ...] = _f((), "`[[walls.moving]]` tables: face, velocity")
    read: str = _f("", "fixed wall particles (positions) from this file, beside the layers and obstacles: any shape of wall, relative to the working directory")
    format: str = _f("auto", "format of `read`, as fluid.format")
    frame: int = _f(-1, "frame of a `read` file of several; negative: from the end")

    def validate(self):
        if self.layers < 0:
            raise ConfigError(f"walls.layers = {self.layers}: must be >= 0")
        if self.read:
            _particle_file("walls", self.read, self.format)
        for face in self.open:
            _choice("walls.open", face, FACES)
        _choice("walls.model", self.model, ("adami", "summation"))
        for face in self.free_slip:
            _choice("walls.free_slip", face, FACES)
        for k, wall in enumerate(self.moving):
            _choice(f"walls.moving[{k}].face", wall.face, FACES)
            d = "xyz".index(wall.face[0])
            if wall.velocity[d] != 0.0:
                raise ConfigError(f"walls.moving[{k}].velocity = {list(wall.velocity)} moves the "
                                  f"{wall.face} wall through its face (velocity {wall.face[0]} = "
                                  f"{wall.velocity[d]:g}): a wall moves along itself only")
            for m, other in enumerate(self.moving[:k]):
                if other.face == wall.face:
                    raise ConfigError(f"walls.moving[{k}] and walls.moving[{m}] both move the "
                                      f"{wall.face} wall: give each face once")
                if other.face[0] != wall.face[0] and other.velocity != wall.velocity:
                    raise ConfigError(f"walls.moving[{k}] ({wall.face}) and walls.moving[{m}] "
                                      f"({other.face}) meet at an edge with different velocities: "
                                      "the particles of that edge cannot take both")
            if wall.face in self.free_slip:
                raise ConfigError(f"walls.moving[{k}] moves the {wall.face} wall, which "
                                  "walls.free_slip makes free-slip: a wall without shear drags "
                                  "nothing along")
        for key, faces in (("walls.free_slip", self.free_slip), ("walls.moving", [w.face for w in self.moving])):
            for face in faces:
                if face in self.open:
                    raise ConfigError(f"{key} names {face!r}, which walls.open leaves without a wall")


FACES = ("x-", "x+", "y-", "y+", "z-", "z+")


@dataclass(frozen=True)
class DamBreakConfig:
    """SPH dam break: the surge front against Martin & Moyce (1952), printed at the end of a run and, with `output.dir`, in `front.csv` and `front.png`."""

    column_width: float = _f(0.0, "width a of the collapsing column (0: no comparison)")

    def validate(self):
        _nonnegative("dam_break.column_width", self.column_width)


@dataclass(frozen=True)
class ChannelConfig:
    """SPH flow between plates at y- and y+ along a periodic x, from rest: the profile of every trajectory frame against Morris et al. (1997), printed at the end of a run and written to `profile.csv` (needs `output.dir`)."""

    flow: str = _f("none", "`poiseuille` (driven by sph.gravity along x), `couette` (the y+ wall moving along x) or `none`")

    def validate(self):
        _choice("channel.flow", self.flow, ("none", "poiseuille", "couette"))


@dataclass(frozen=True)
class TankConfig:
    """SPH fluid at rest in a tank: every trajectory frame's rms and largest speed over sqrt(g H), lowest particle and bottom pressure over rho0 g d, printed at the end of a run and written to `tank.csv` (needs `output.dir`)."""

    depth: float = _f(0.0, "depth H of the fluid at rest (m; 0: no comparison)")

    def validate(self):
        _nonnegative("tank.depth", self.depth)


@dataclass(frozen=True)
class TaylorGreenConfig:
    """SPH Taylor–Green vortex in a box periodic in x and y, square in x–y and filled with fluid: u = U sin(kx) cos(ky), v = −U cos(kx) sin(ky), p = ρ0 U²/4 (cos 2kx + cos 2ky) at t = 0 (k = 2π / L from box.origin); the kinetic energy's decay rate against 2ν|k|² = 4νk² (Taylor & Green 1937), printed at the end of a run and, with `output.dir`, in `decay.csv`."""

    velocity: float = _f(0.0, "amplitude U of the vortex (0: the fluid starts at rest)")

    def validate(self):
        _nonnegative("taylor_green.velocity", self.velocity)


@dataclass(frozen=True)
class GranularConfig:
    """Granular contacts (DEM): `hooke` spring-dashpot or `hertz` viscoelastic; walls at every non-periodic face."""

    model: str = _f("hooke", "`hooke`: F = K xi + gamma xi_dot; `hertz`: F = k (xi^3/2 + 3/2 A xi^1/2 xi_dot), or with restitution k xi^3/2 + eta sqrt(m k) xi^1/4 xi_dot")
    density: float = _f(2500.0, "material density rho (kg/m^3): a grain of radius R has mass rho 4/3 pi R^3")
    stiffness: float = _f(1000.0, "hooke: spring constant K (N/m)")
    damping: float | None = _f(None, "hooke: dashpot gamma (kg/s); leave out for restitution or an elastic contact")
    young: float = _f(1.0e7, "hertz: Young's modulus Y (Pa); k = 2 Y sqrt(R_eff) / (3 (1 - nu^2))")
    poisson: float = _f(0.25, "hertz: Poisson's ratio nu")
    dissipation: float | None = _f(None, "hertz: Brilliantov's dissipative constant A (s); restitution then falls with speed")
    restitution: float | None = _f(None, "target normal restitution e, the same at every impact speed (replaces damping/dissipation)")
    gravity: Vec3 = _f((0.0, 0.0, -9.81), "body force per unit mass (m/s^2)")

    def validate(self):
        _choice("granular.model", self.model, ("hooke", "hertz"))
        _positive("granular.density", self.density)
        if self.model == "hooke":
            _positive("granular.stiffness", self.stiffness)
            drag = ("damping", self.damping)
        else:
            _positive("granular.young", self.young)
            if not 0.0 <= self.poisson < 0.5:
                raise ConfigError(f"granular.poisson = {self.poisson!r}: must be in [0, 0.5)")
            drag = ("dissipation", self.dissipation)
        if drag[1] is not None:
            _nonnegative(f"granular.{drag[0]}", drag[1])
            if self.restitution is not None:
                raise ConfigError(f"granular.{drag[0]} and granular.restitution are both given: "
                                  "give one (the restitution is converted to the damping)")
        if self.restitution is not None and not 0.05 <= self.restitution <= 1.0:
            raise ConfigError(f"granular.restitution = {self.restitution!r}: must be in [0.05, 1]")


@dataclass(frozen=True)
class GrainsConfig:
    """Grains: blocks filled with a jittered simple-cubic lattice, then any explicit grains; or grains read from a file."""

    radius: tuple[float, float] = _f((0.001, 0.001), "smallest and largest radius (m); block radii are uniform between them")
    spacing: float | None = _f(None, "lattice spacing of the blocks (default 2.1 times the largest radius)")
    jitter: float = _f(0.5, "random offset of each site along each axis, up to jitter (0..1) times half the gap spacing - 2 R_max")
    blocks: tuple[Block, ...] = _f((), "`[[grains.blocks]]` tables: lo, hi")
    positions: tuple[Vec3, ...] = _f((), "explicit grains `[[x, y, z], ...]`, numbered after the blocks'")
    radii: tuple[float, ...] = _f((), "radii of the explicit grains (default: the largest radius)")
    velocities: tuple[Vec3, ...] = _f((), "velocities of the explicit grains (default: at rest)")
    seed: int = _f(2024, "seed of the radii and offsets (hash of seed and grain id)")
    read: str = _f("", "grains (positions, radii, and velocities where the file has them) from this file instead of blocks and positions, relative to the working directory: an extended XYZ file with a `radius` (OVITO: `Radius`) column, or a frame of a granular H5MD trajectory or checkpoint")
    format: str = _f("auto", "format of `read`: `extxyz`, `h5md`, or `auto` from the suffix")
    frame: int = _f(-1, "frame of a `read` file of several; negative: from the end")

    def validate(self):
        r_min, r_max = self.radius
        if not 0 < r_min <= r_max:
            raise ConfigError(f"grains.radius = {list(self.radius)}: need 0 < smallest <= largest")
        if self.spacing is not None and self.spacing < 2.0 * r_max:
            raise ConfigError(f"grains.spacing = {self.spacing:g} is less than the largest diameter "
                              f"{2 * r_max:g}: neighbouring grains would start overlapping")
        if not 0.0 <= self.jitter <= 1.0:
            raise ConfigError(f"grains.jitter = {self.jitter!r}: must be in [0, 1]")
        if self.read:
            _particle_file("grains", self.read, self.format)
        elif not self.blocks and not self.positions:
            raise ConfigError("grains has neither [[grains.blocks]] nor grains.positions: give the "
                              "grains (or their file as grains.read)")
        s = self.lattice_spacing
        check_blocks("grains.blocks", self.blocks, s, f"the spacing {s:g}",
                      "their grains would overlap")
        for key, seq in (("radii", self.radii), ("velocities", self.velocities)):
            if seq and len(seq) != len(self.positions):
                raise ConfigError(f"grains.{key} has {len(seq)} entries but grains.positions has "
                                  f"{len(self.positions)}: give one per grain or none")
        for k, r in enumerate(self.radii):
            _positive(f"grains.radii[{k}]", r)
        _seed("grains.seed", self.seed)

    @property
    def lattice_spacing(self):
        return self.spacing if self.spacing is not None else 2.1 * self.radius[1]

    @property
    def radius_range(self):
        """(largest, smallest) radius of any grain, blocks and explicit ones."""
        rs = list(self.radii) or [self.radius[1]] * len(self.positions)
        big = max([self.radius[1]] * bool(self.blocks) + rs)
        small = min([self.radius[0]] * bool(self.blocks) + rs)
        return big, small


@dataclass(frozen=True)
class NeighborConfig:
    """Verlet list with a skin, built from a ``sorted`` or ``linked`` cell list."""

    skin: float | None = _f(None, "Verlet skin (default 0.3 for LJ, 0.2 h for SPH, half the largest radius for grains); rebuilt when a particle moved skin/2")
    cell_list: str = _f("sorted", "`sorted` (counting sort, CSR) or `linked` (atomic linked list)")
    sort: bool = _f(True, "reorder particles by cell at each rebuild")
    every: int = _f(1, "consider a rebuild every N steps after the last (LAMMPS neigh_modify every)")
    check: bool = _f(True, "rebuild only when a particle moved skin/2 (false: every `every` steps, as bench/in.lj; late rebuilds are counted as dangerous)")

    def validate(self):
        if self.skin is not None:
            _nonnegative("neighbor.skin", self.skin)
        if self.every < 1:
            raise ConfigError(f"neighbor.every = {self.every}: must be >= 1")
        _choice("neighbor.cell_list", self.cell_list, ("sorted", "linked"))


@dataclass(frozen=True)
class DecompositionConfig:
    """The grid of bricks, one per rank (Px Py Pz = ranks); `[P, 1, 1]` is slabs along x. `auto` picks the factorisation of least ghost volume among those whose bricks are at least cutoff + skin wide (ties: most cuts along x)."""

    grid: str | tuple[int | str, int | str, int | str] = _f("auto", "`\"auto\"` or `[Px, Py, Pz]`: bricks along x, y, z; a count `\"*\"` is left to the auto choice (`[\"*\", 1, 1]`: slabs along x on any rank count, LAMMPS' `processors * 1 1`)")

    def validate(self):
        if isinstance(self.grid, str):
            _choice("decomposition.grid", self.grid, ("auto",))
        elif any(g != "*" and not (isinstance(g, int) and g >= 1) for g in self.grid):
            raise ConfigError(f"decomposition.grid = {list(self.grid)}: each count must be >= 1 "
                              "or \"*\" (or the grid \"auto\")")


@dataclass(frozen=True)
class BalanceConfig:
    """Cut planes that follow the work (LAMMPS fix balance shift xyz), moved at a neighbour-list rebuild; the imbalance is the largest brick's work over the mean."""

    mode: str = _f("off", "`off`, `count` (equal particle counts), `pairs` (each particle weighs 1 + its pairs in the last list: walls weigh less than fluid; reproducible), `time` (equal measured work per rank: force computation and list builds, LAMMPS' weight time) or `cost` (that time shared out over each rank's particles by their pairs: walls weigh less than fluid)")
    threshold: float = _f(1.1, "rebalance at a rebuild where the imbalance exceeds this (>= 1)")
    every: int = _f(0, "also rebalance at every N-th rebuild, whatever the imbalance (0: only past the threshold)")

    def validate(self):
        _choice("balance.mode", self.mode, ("off", "count", "pairs", "time", "cost"))
        if not self.threshold >= 1.0:
            raise ConfigError(f"balance.threshold = {self.threshold!r}: must be >= 1 (the "
                              "imbalance is max/mean, 1 when every rank has an equal share)")
        if self.every < 0:
            raise ConfigError(f"balance.every = {self.every}: must be >= 0 (0: only past "
                              "balance.threshold)")


@dataclass(frozen=True)
class IntegratorConfig:
    """Velocity Verlet (MD; granular with predicted dashpot velocities) or symplectic Euler (SPH); SPH steps adapt to the limits of `[sph]` unless `dt` is given."""

    dt: float | None = _f(None, "time step; default 0.005 for MD, adaptive for SPH (then a fixed dt), "
                                "granular: 1/50 of the hooke contact time or 1/10 of the Rayleigh time")

    def validate(self):
        if self.dt is not None:
            _positive("integrator.dt", self.dt)


@dataclass(frozen=True)
class ThermostatConfig:
    """``none`` (NVE) or ``bussi``: stochastic velocity rescaling (Bussi et al. 2007)."""

    kind: str = _f("none", "`none` (NVE) or `bussi` (stochastic velocity rescaling)")
    temperature: float = _f(1.0, "target temperature")
    tau: float = _f(0.5, "relaxation time")
    seed: int = _f(4711, "seed of the thermostat noise")

    def validate(self):
        _choice("thermostat.kind", self.kind, ("none", "bussi"))
        _positive("thermostat.temperature", self.temperature)
        _positive("thermostat.tau", self.tau)
        _seed("thermostat.seed", self.seed)


@dataclass(frozen=True)
class RunConfig:
    """Length of the run, thermo interval, Numba threads per rank (0: cores / ranks)."""

    steps: int = _f(100, "time steps to run (unless `time` is given)")
    time: float = _f(0.0, "if > 0: run until this simulated time instead of a number of steps")
    thermo_every: int = _f(50, "thermo row every N steps (0: first and last only)")
    threads: int = _f(0, "Numba threads per rank (0: cores on the node / ranks on the node)")

    def validate(self):
        _nonnegative("run.steps", self.steps)
        _nonnegative("run.time", self.time)
        if self.thermo_every < 0:
            raise ConfigError(f"run.thermo_every = {self.thermo_every}: must be >= 0 (0: first and last step only)")
        _nonnegative("run.threads", self.threads)


@dataclass(frozen=True)
class OutputConfig:
    """Files of a run, in `dir` (none when empty): thermo.csv, H5MD trajectory + XDMF, checkpoints."""

    dir: str = _f("", "output folder; thermo rows go to `thermo.csv` there")
    every: int = _f(0, "trajectory frame every N steps (and at the last step); 0: no trajectory")
    author: str = _f("", "the trajectory's author (H5MD `h5md/author/name`; empty: the login name)")
    gsd: bool = _f(False, "also write each frame in HOOMD-blue's GSD format, `trajectory.NNNN.gsd` "
                   "(for OVITO, HOOMD-blue; needs the `gsd` package)")
    h5md_units: bool = _f(True, "write the SI units of SPH and granular trajectories (H5MD units "
                          "module); false leaves them out, for readers that know no metre "
                          "(MDAnalysis 2.x)")

    def validate(self):
        _nonnegative("output.every", self.every)
        if "\0" in self.dir:
            raise ConfigError(f"output.dir = {self.dir!r}: a folder name cannot hold a NUL "
                              "character")


@dataclass(frozen=True)
class CheckpointConfig:
    """Checkpoints in `output.dir`: `checkpoint.h5` every N steps and at the end; on an error `checkpoint_error.h5`."""

    every: int = _f(0, "checkpoint every N steps (0: only at the end); needs output.dir")

    def validate(self):
        _nonnegative("checkpoint.every", self.every)


# the engine's tables; a model declares its own (dd_sph/models: ``Model.tables``)
ENGINE = ("box", "decomposition", "neighbor", "balance", "integrator", "thermostat", "run", "output", "checkpoint")


def _registry():
    from .models import REGISTRY  # (the models' tables are defined in this module)
    return REGISTRY


def model_tables():
    """``{table: the first model class that has it}`` over the registered models."""
    owners = {}
    for cls in _registry().values():
        for name in cls.tables:
            owners.setdefault(name, cls)
    return owners


@dataclass(frozen=True)
class Config:
    """A whole job: the engine's tables and those of one model, ``law`` (``lj``, ``sph``,
    ``granular`` or a registered one), in ``tables``; ``cfg.<table>`` reads either
    (None for a table of another model)."""

    box: BoxConfig = field(default_factory=BoxConfig)
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)
    neighbor: NeighborConfig = field(default_factory=NeighborConfig)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    integrator: IntegratorConfig = field(default_factory=IntegratorConfig)
    thermostat: ThermostatConfig = field(default_factory=ThermostatConfig)
    run: RunConfig = field(default_factory=RunConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    law: str = "lj"
    tables: dict = field(default_factory=dict)

    def __getattr__(self, name):
        tables = self.__dict__.get("tables")
        if tables is not None:
            if name in tables:
                return tables[name]
            if name in model_tables():
                return None
        raise AttributeError(name)

    @property
    def model(self):
        """The class of the job's model."""
        return _registry()[self.law]

    def sections(self):
        """``(name, table)`` of every table of the job: the model's, then the engine's."""
        return list(self.tables.items()) + [(name, getattr(self, name)) for name in ENGINE]

    def validate(self):
        model = self.model
        if self.box.edges is None and model.box_need:
            raise ConfigError(f"box.edges is missing: {model.box_need}")
        if self.thermostat.kind != "none" and not model.thermostat:
            raise ConfigError(f"thermostat.kind = {self.thermostat.kind!r}: {model.job} runs "
                              "have no thermostat")
        for _, sec in self.sections():
            sec.validate()
        if not self.output.dir:
            for key, value in (("output.every", self.output.every),
                               ("checkpoint.every", self.checkpoint.every)):
                if value:
                    raise ConfigError(f"{key} = {value} but output.dir is empty: set output.dir "
                                      "to the folder for the files")
        model.validate(self)
        return self


def _select_model(raw):
    """The model class of the job's tables ``raw``, or None when they name no system."""
    registry = _registry()
    given = [name for name in registry if name in raw]
    if len(given) > 1:
        names = [f"[{k}]" for k in given]
        both = f"both {names[0]} and {names[1]}" if len(names) == 2 else ", ".join(names)
        raise ConfigError(f"{both} are given: a job has one force law")
    if given:
        return registry[given[0]]
    for cls in registry.values():
        if any(t in raw for t in cls.implied_by):
            return cls
    from .models.base import Model
    for name, owner in model_tables().items():
        if name in raw:  # a model's table without the model's own: the default message
            raise ConfigError(Model.foreign(name, owner))
    return None


def _model_tables(cls, raw):
    """The job's tables of the model ``cls``, built from ``raw`` or made with defaults."""
    owners = model_tables()
    for name in raw:
        if name in owners and name not in cls.tables:
            raise ConfigError(cls.foreign(name, owners[name]))
    tables = {}
    for name, table in cls.tables.items():
        if name in raw:
            tables[name] = _build(table, raw[name], name)
        elif name in cls.needs:
            raise ConfigError(cls.needs[name])
        else:
            tables[name] = table()
    return tables


def idle_keys(cfg):
    """The keys that have no effect on the validated job ``cfg``, each with the rest of the
    sentence that says why: :func:`from_dict` refuses them when the job file gives them
    (whatever the value, a default one too: whoever wrote it expects it to act), and
    :func:`to_toml` leaves them out."""
    idle = {}

    def add(section, names, reason):
        for name in names:
            idle.setdefault(f"{section}.{name}", reason)

    model = cfg.model
    for cls in _registry().values():
        for key, whose in cls.owned_keys.items():
            if key not in model.owned_keys:
                section, name = key.split(".")
                add(section, (name,), f"belongs to {whose}; this job is {cfg.law}: leave it out")
    # (the settings of a feature that is switched off, thermostat.tau with kind = "none" or
    # balance.threshold with mode = "off", are kept: switching it off with --set must work)
    if cfg.run.time > 0:
        add("run", ("steps",), f"has no effect: run.time = {cfg.run.time:g} sets the length of "
            "the run (set run.time = 0 to run a number of steps)")
    if not model.si:
        add("output", ("h5md_units",), f"has no effect: an {model.job} job runs in reduced units "
            "and writes none: leave it out")
    model.idle(cfg, add)
    return idle


# keys that moved to the table they belong to: the old spelling names the new place
MOVED = {"integrator.cfl": "sph.cfl", "integrator.viscous": "sph.viscous",
         "integrator.force": "sph.force", "output.front_column_width": "dam_break.column_width"}


def _refuse_moved(raw):
    for old, new in MOVED.items():
        section, name = old.split(".")
        if isinstance(raw.get(section), dict) and name in raw[section]:
            raise ConfigError(f"{old} is now {new}: give it as {new.split('.')[1]} in the "
                              f"[{new.split('.')[0]}] table")


def _refuse_idle(raw, cfg):
    """Refuse the first key of :func:`idle_keys` that the job's tables ``raw`` give."""
    for key, reason in idle_keys(cfg).items():
        section, name = key.split(".")
        table = raw.get(section)
        if isinstance(table, dict) and name in table:
            raise ConfigError(f"{key} {reason}")


def to_toml(cfg):
    """The validated configuration as TOML text that :func:`from_dict` reads back to the same
    Config. The keys that have no effect on it (:func:`idle_keys`) are left out: read back,
    they take their defaults, and a file that gave them would be refused."""
    idle = idle_keys(cfg)
    lines = []
    for name, obj in cfg.sections():
        lines.append(f"[{name}]")
        tables = []
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is None or f"{name}.{f.name}" in idle:
                continue
            if isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
                tables += [(f"{name}.{f.name}", item) for item in value]
                continue
            lines.append(f"{f.name} = {_toml_value(value)}")
        for key, item in tables:
            lines.append(f"[[{key}]]")
            lines += [f"{g.name} = {_toml_value(getattr(item, g.name))}" for g in dataclasses.fields(item)
                      if getattr(item, g.name) is not None]
        lines.append("")
    return "\n".join(lines)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def _toml_string(text):
    """A TOML basic string: the quote, the backslash and the control characters U+0000 to
    U+001F and U+007F escaped (the spec allows none raw but tab, escaped too so that a value
    stays on its line), with the short escapes where TOML has one and ``\\uXXXX``
    otherwise; all else as it is (TOML is UTF-8)."""
    def escaped(c):
        if c in _ESCAPES:
            return _ESCAPES[c]
        return f"\\u{ord(c):04X}" if c < " " or c == "\x7f" else c
    return '"' + "".join(map(escaped, text)) + '"'


def reference():
    """The configuration reference as Markdown, generated from the tables' dataclasses:
    the engine's, then each registered model's."""
    hints = typing.get_type_hints(Config)
    sections = [(name, hints[name]) for name in ENGINE]
    sections += [(name, cls) for name, cls in
                 ((n, owner.tables[n]) for n, owner in model_tables().items())]
    lines = []
    for name, cls in sections:
        lines += [f"### `[{name}]`", "", (cls.__doc__ or "").strip().replace("``", "`"), "",
                  "| key | type | default | meaning |", "| --- | --- | --- | --- |"]
        lines += _reference_rows(cls, "")
        lines.append("")
    return "\n".join(lines)


def _reference_rows(cls, prefix):
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        args = typing.get_args(tp)
        if _is_required(f):
            rows.append(f"| `{prefix}{f.name}` | {_type_name(tp)} | required | {f.metadata['doc']} |")
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if args and dataclasses.is_dataclass(args[0]):
            entries = {0: "none", 1: "1 entry"}.get(len(default), f"{len(default)} entries")
            rows.append(f"| `{prefix}{f.name}` | list of tables | {entries} | {f.metadata['doc']} |")
            rows += _reference_rows(args[0], f"{prefix}{f.name}[].")
            continue
        shown = "none" if default is None else repr(list(default) if isinstance(default, tuple) else default)
        shown = shown.replace("True", "true").replace("False", "false").replace("'", '"')
        rows.append(f"| `{prefix}{f.name}` | {_type_name(tp)} | `{shown}` | {f.metadata['doc']} |")
    return rows


def _is_required(f):
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def _type_name(tp):
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        kinds = [a for a in args if a is not type(None)]
        return (" or ".join(_type_name(a) for a in kinds)
                + (" (optional)" if len(kinds) < len(args) else ""))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            inner = _type_name(args[0])
            return f"list of [{inner}]" if typing.get_origin(args[0]) is tuple else f"list of {inner}"
        if len(set(args)) == 1 and typing.get_origin(args[0]) in (typing.Union, types.UnionType):
            return f"{len(args)} values, each {_type_name(args[0])}"
        if len(set(args)) == 1:
            return f"{len(args)} {_type_name(args[0])}s"
    return {float: "number", int: "integer", bool: "boolean", str: "string"}[tp]


# ---------------------------------------------------------------------------------------------
def load(path, overrides=()):
    """Read a TOML job file, apply ``section.key=value`` overrides, build and validate a Config."""
    return loads(read_job(path), str(path), overrides)


def read_job(path):
    """The bytes of the job file ``path``: read on one rank and broadcast, then parsed by
    :func:`loads` on every rank. Any ``OSError`` is a ConfigError naming the file and why."""
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"job file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"job file {path} is a directory: give the TOML file") from None
    except OSError as e:
        raise ConfigError(f"job file {path} cannot be read: {e.strerror or e}") from None


def loads(data, source, overrides=()):
    """A validated Config from the bytes of a job file (``source`` names it in messages):
    strict UTF-8 (a leading byte-order mark is allowed), then TOML, then the overrides."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ConfigError(f"job file {source} is not UTF-8 text (byte 0x{data[e.start]:02x} at "
                          f"offset {e.start}): save it as UTF-8") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"job file {source} is not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(f"job file {source} is not valid TOML: its arrays or tables nest "
                          "too deeply") from None
    for item in overrides:
        apply_override(raw, item)
    return from_dict(raw, f"job file {source}")


def from_dict(raw, source="the job"):
    """Build and validate a :class:`Config` from nested dicts (a parsed TOML file), refusing
    a job that names no system (``source`` names the job then) and the keys ``raw`` gives
    that would have no effect (:func:`idle_keys`)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"job file must be a table, got {raw!r}")
    _refuse_moved(raw)
    owners = model_tables()
    engine = {k: v for k, v in raw.items() if k not in owners}
    cfg = _build(Config, engine, "", allowed=list(ENGINE) + list(owners))
    model = _select_model(raw)
    if model is None:
        raise ConfigError(f"{source} names no system: give [system] and [lj] (MD), [sph] with "
                          "[fluid], or [granular] with [grains]")
    cfg = dataclasses.replace(cfg, law=model.name, tables=_model_tables(model, raw))
    cfg = cfg.validate()
    _refuse_idle(raw, cfg)
    return cfg


def apply_override(raw, item):
    """Set ``section.key=value`` in the raw tables; the value is read as TOML, else as a string."""
    key, sep, text = item.partition("=")
    parts = key.strip().split(".")
    if not sep or len(parts) < 2 or not all(parts):
        raise ConfigError(f"--set {item!r}: expected section.key=value, e.g. run.steps=200")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        value = text.strip()
    table = raw
    for part in parts[:-1]:
        name, index = _indexed(part, item)
        table = table.setdefault(name, {} if index is None else [])
        if index is not None:
            if not isinstance(table, list) or index >= len(table):
                have = len(table) if isinstance(table, list) else 0
                raise ConfigError(f"--set {item!r}: {name} has {have} entries, no [{index}]")
            table = table[index]
        if not isinstance(table, dict):
            raise ConfigError(f"--set {item!r}: {part} is not a table")
    name, index = _indexed(parts[-1], item)
    if index is None:
        table[name] = value
    else:
        if not isinstance(table.get(name), list) or index >= len(table[name]):
            raise ConfigError(f"--set {item!r}: {name} has no entry [{index}]")
        table[name][index] = value


def _indexed(part, item):
    """``name`` or ``name[k]`` -> (name, k or None)."""
    m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part)
    if not m:
        raise ConfigError(f"--set {item!r}: {part!r} is not a key (use name or name[index])")
    return m.group(1), (int(m.group(2)) if m.group(2) is not None else None)


def _build(cls, table, prefix, allowed=None):
    """An instance of the dataclass ``cls`` from the TOML table ``table`` (``allowed``: the
    keys named in the message for an unknown one, default the fields)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{prefix or 'job file'} must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    allowed = allowed or names
    kwargs = {}
    for key, value in table.items():
        where = f"{prefix}.{key}" if prefix else key
        if key not in names or key not in allowed:
            near = difflib.get_close_matches(key, allowed, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"unknown key {where!r}{hint}; allowed: {', '.join(allowed)}")
        kwargs[key] = _convert(hints[key], value, where)
    for f in dataclasses.fields(cls):
        if _is_required(f) and f.name not in kwargs:
            where = f"{prefix}.{f.name}" if prefix else f.name
            raise ConfigError(f"{where} is missing: give the {f.metadata['doc']}")
    return cls(**kwargs)


def _convert(tp, value, where):
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()  # (an array as nested lists, a numpy scalar as a Python one)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        kinds = [a for a in args if a is not type(None)]
        for kind in kinds[:-1]:  # (``"auto"`` or a list: the first kind that takes it)
            try:
                return _convert(kind, value, where)
            except ConfigError:
                pass
        try:
            return _convert(kinds[-1], value, where)
        except ConfigError:
            if len(kinds) == 1:
                raise
            raise ConfigError(f"{where} = {value!r}: expected "
                              f"{' or '.join(map(_expected, kinds))}") from None
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{where} = {value!r}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where} = {value!r}: expected a list of {len(args)} values")
        return tuple(_convert(a, v, f"{where}[{k}]") for k, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        try:
            number = float(value)  # (an integer beyond 1.8e308 overflows)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{where} = {value!r}: expected a finite number")
        return number
    if tp is int or tp is bool or tp is str:
        if type(value) is not tp:
            raise ConfigError(f"{where} = {value!r}: expected {_NAMES[tp]}")
        return value
    raise TypeError(f"config field {where} has unsupported type {tp}")  # a bug in this module


_NAMES = {int: "an integer", bool: "true or false", str: "a string"}


def _expected(tp):
    """What a value of type ``tp`` is, for a message."""
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        return "a list" if args[-1] is Ellipsis else f"a list of {len(args)} values"
    return {float: "a number", **_NAMES}[tp]


def _choice(key, value, allowed):
    if value not in allowed:
        raise ConfigError(f"{key} = {value!r}: allowed values are {', '.join(map(repr, allowed))}")


def _seed(key, value):
    if not 0 <= value < 2 ** 63:
        raise ConfigError(f"{key} = {value}: a seed is an integer in 0 .. 2^63 - 1")


def _positive(key, value):
    if not value > 0:
        raise ConfigError(f"{key} = {value!r}: must be > 0")


def _nonnegative(key, value):
    if not value >= 0:
        raise ConfigError(f"{key} = {value!r}: must be >= 0")
