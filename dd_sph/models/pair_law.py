"""A pair law written as a Python function and compiled by Numba, as HOOMD's custom pair
forces: the job's ``[pair]`` table names ``function(r2, params) -> (U, G)`` and gives
each type pair its ``params`` and r_c. For r^2 = |x_i - x_j|^2 < r_c^2

    U = U(r) - U_shift,   F_i = G (x_i - x_j),   G = -U'(r) / r,

``U_shift = U(r_c)`` with ``pair.shift``, else 0; the virial adds r^2 G per pair. ``params``
is a float64 array (one row of the type pairs' table, the same length for all).
Lennard-Jones, for one:

    def lj(r2, p):                   # p = [epsilon, sigma]
        s6 = (p[1] * p[1] / r2) ** 3
        return 4 * p[0] * s6 * (s6 - 1), 24 * p[0] * s6 * (2 * s6 - 1) / r2

``function`` is ``"file.py:name"`` (the file imported as a module of its own, relative
paths from the current directory) or a name given to :func:`register` (a library's
own function, e.g. ``register(lj)`` before ``config.from_dict``). The function is compiled
by ``numba.njit`` with the signature (float64, float64[::1]) -> (float64, float64) and
``error_model="numpy"`` (1/0 is inf, not an exception); a function already decorated
with ``@njit`` is compiled again from its Python source. At set-up every pair's law is
evaluated at 1000 distances r = r_c k / 1000, k = 1..1000: one that raises or returns
NaN or inf there stops the job naming the function, the pair and r. A non-finite value
met later is a non-finite force: the step's check stops the run naming the particle.

The threaded kernel takes the law as a first-class function (``numba.types.FunctionType``
of that signature): it is compiled once for every law and cached on disk (``cache=True``
works), the law being called through a pointer. A kernel typed by the law's dispatcher
instead would be compiled again for every law, and its ``cache=True`` misses in every new
process (the dispatcher's type differs each time) while adding an entry to the cache.
A law from a file is cached on disk too; a registered one is compiled in every process.
"""
import functools
import hashlib
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
from numba import njit, prange, types

from ..config import PairConfig
from ..errors import ConfigError, UserError
from .base import ForceResult
from .pairwise import ThreadedPairs, type_matrix

SIGNATURE = types.UniTuple(types.float64, 2)(types.float64, types.float64[::1])
LAW = types.FunctionType(SIGNATURE)
GRID = 1000  # distances per pair at which the law is checked at set-up

REGISTERED = {}  # name -> Python function, from register()
_COMPILED = {}  # (file, its mtime, name) or (name, function) -> the compiled law


def register(function, name=None):
    """Make ``function`` (a Python function or an ``@njit`` one) the pair law that
    ``pair.function = name`` (default: its ``__name__``) selects; returns the name."""
    name = name or function.__name__
    if not name.isidentifier():
        raise ValueError(f"a pair law's name must be an identifier, not {name!r}")
    REGISTERED[name] = getattr(function, "py_func", function)
    return name


def compiled(spec):
    """The compiled law of ``pair.function = spec`` (ConfigError when it cannot be had)."""
    path, sep, name = spec.rpartition(":")
    if not sep:
        if spec not in REGISTERED:
            known = ", ".join(sorted(REGISTERED)) or "none"
            raise ConfigError(f"pair.function = {spec!r}: no pair law of that name is registered "
                              f"(registered: {known}); give \"file.py:name\" or register the "
                              "function with dd_sph.models.pair_law.register")
        function = REGISTERED[spec]
        key, cache = (spec, function), False
    else:
        file = Path(path).resolve()
        if not file.is_file():
            raise ConfigError(f"pair.function = {spec!r}: no such file {path} (relative paths "
                              f"are read from the current directory, {Path.cwd()})")
        key, cache = (str(file), file.stat().st_mtime_ns, name), True
        if key not in _COMPILED:
            function = _function_in(file, name, spec)
    if key not in _COMPILED:
        try:
            _COMPILED[key] = njit(SIGNATURE, cache=cache, error_model="numpy")(function)
        except Exception as e:  # (Numba's typing and lowering errors have no common base)
            lines = [ln for ln in str(e).splitlines() if ln.strip()]
            raise ConfigError(f"pair.function = {spec!r} does not compile under Numba as "
                              "f(r2: float, params: float64 array) -> (energy, F/r): "
                              + " | ".join(lines[:6])) from None
    return _COMPILED[key]


def _function_in(file, name, spec):
    """The function ``name`` of the Python file ``file``, imported as a module of its own."""
    module = "dd_sph_pair_law_" + hashlib.sha1(str(file).encode()).hexdigest()[:12]
    loader = importlib.util.spec_from_file_location(module, file)
    found = importlib.util.module_from_spec(loader)
    sys.modules[module] = found  # (Numba's disk cache finds the module by its name)
    try:
        loader.loader.exec_module(found)
    except Exception as e:
        raise ConfigError(f"pair.function = {spec!r}: importing {file} failed: "
                          f"{type(e).__name__}: {e}") from None
    function = getattr(found, name, None)
    if not callable(function):
        defined = sorted(k for k, v in vars(found).items() if callable(v) and not k.startswith("_"))
        raise ConfigError(f"pair.function = {spec!r}: {file} has no function {name!r} "
                          f"(it defines: {', '.join(defined) or 'none'})")
    return getattr(function, "py_func", function)


def check_law(law, spec, cfg):
    """Evaluate the law of every pair at r = r_c k / GRID, k = 1..GRID: a ConfigError
    naming the function, the pair and r where it raises or is not finite."""
    for k, p in enumerate(cfg.pairs):
        params = np.array(p.params, dtype=np.float64)
        for r in p.cutoff * np.arange(1, GRID + 1) / GRID:
            where = (f"at r = {r:.6g} (r2 = {r * r:.6g}) for pair.pairs[{k}] (types "
                     f"{list(p.types)}, params {list(p.params)})")
            try:
                u, g = law(r * r, params)
            except Exception as e:
                raise ConfigError(f"pair.function = {spec!r} raised {type(e).__name__}: {e} "
                                  f"{where}") from None
            if not (math.isfinite(u) and math.isfinite(g)):
                raise ConfigError(f"pair.function = {spec!r} returned energy {u!r} and F/r "
                                  f"{g!r} {where}: a pair law must be finite for "
                                  "0 < r <= cutoff")


KERNEL_SIGNATURE = types.UniTuple(types.float64, 2)(
    LAW, types.float64[:, ::1], types.int32[::1], types.int64, types.uint32[::1],
    types.uint32[::1], types.float64[:, :, ::1], types.float64[:, ::1], types.float64[:, ::1],
    types.boolean, types.int64[::1], types.float64[:, :, ::1], types.float64[:, ::1])


@functools.cache
def law_kernel():
    """:func:`law_forces` compiled for every law (a first-class function argument), or
    loaded from Numba's cache, on first use: a job without ``[pair]`` does not load it at
    import (0.12 s a process)."""
    return njit(KERNEL_SIGNATURE, parallel=True, cache=True, error_model="numpy")(law_forces)


def law_forces(law, x, typ, nlocal, nbr, first, params, cutsq, offset, energy, bounds, fbuf, f):
    """Forces on the first ``nlocal`` particles from a half Verlet list under ``law``, as
    ``lj.lj_forces`` (local pairs act on both, a local-ghost pair on the local with half
    its energy and virial; chunks of rows into their own buffers, summed in chunk order);
    returns ``(U, W)`` of this rank's share, zeros unless ``energy``."""
    nchunks = len(bounds) - 1
    eparts = np.zeros(nchunks)
    wparts = np.zeros(nchunks)
    for c in prange(nchunks):
        out = f if nchunks == 1 else fbuf[c]
        out[:nlocal] = 0.0
        epot = 0.0
        vir = 0.0
        for i in range(bounds[c], bounds[c + 1]):
            ti = typ[i]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for k in range(first[i], first[i + 1]):
                j = nbr[k]
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                dz = x[i, 2] - x[j, 2]
                r2 = dx * dx + dy * dy + dz * dz
                tj = typ[j]
                if r2 < cutsq[ti, tj]:
                    u, fpair = law(r2, params[ti, tj])
                    fx += dx * fpair
                    fy += dy * fpair
                    fz += dz * fpair
                    share = 0.5
                    if j < nlocal:
                        out[j, 0] -= dx * fpair
                        out[j, 1] -= dy * fpair
                        out[j, 2] -= dz * fpair
                        share = 1.0
                    if energy:
                        epot += share * (u - offset[ti, tj])
                        vir += share * r2 * fpair
            out[i, 0] += fx
            out[i, 1] += fy
            out[i, 2] += fz
        eparts[c] = epot
        wparts[c] = vir
    if nchunks > 1:
        for i in prange(nlocal):
            for d in range(3):
                acc = 0.0
                for c in range(nchunks):
                    acc += fbuf[c, i, d]
                f[i, d] = acc
    return eparts.sum(), wparts.sum()


class PairLaw(ThreadedPairs):
    """Particles of ``[system]`` under the ``[pair]`` table's compiled pair law."""

    name = "pair"
    tables = {"pair": PairConfig, **ThreadedPairs.tables}
    title = "user pair law"

    @classmethod
    def validate(cls, cfg):
        """Import, compile and check the law now: a bad one stops the job before set-up."""
        check_law(compiled(cfg.pair.function), cfg.pair.function, cfg.pair)

    def __init__(self, cfg):
        super().__init__(cfg)
        c = cfg.pair
        self.law = compiled(c.function)
        self.ntypes = c.ntypes
        self.params = type_matrix(c.pairs, self.ntypes, lambda p: p.params,
                                  shape=(len(c.pairs[0].params),))
        self.cutsq = type_matrix(c.pairs, self.ntypes, lambda p: p.cutoff ** 2)
        self.offset = type_matrix(c.pairs, self.ntypes, lambda p: self.law(
            p.cutoff ** 2, np.array(p.params, dtype=np.float64))[0] if c.shift else 0.0)
        self.cutoff = max(p.cutoff for p in c.pairs)
        self.function = c.function

    def compute(self, p, nbr, first, ghosts, t, dt, energy=True):
        bounds, fbuf = self.chunks(p, first)
        try:
            epot, virial = law_kernel()(self.law, p.x, p.type, p.n_local, nbr, first,
                                        self.params, self.cutsq, self.offset, energy, bounds,
                                        fbuf, p.f)
        except SystemError as e:  # (an exception raised by the law inside the kernel)
            cause = e.__cause__ or e
            raise UserError(f"pair.function = {self.function!r} raised "
                              f"{type(cause).__name__}: {cause} in the pair loop at time "
                              f"{t:g}") from None
        return ForceResult(sums={"epot": epot, "virial": virial}, energy=energy)
