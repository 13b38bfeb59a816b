"""The smoothing functions of the SPH model, with support h (zero for r >= h):

    poly6        W(r)      = 315 / (64 pi h^9) (h^2 - r^2)^3      Müller et al. (2003)
    spiky        grad W(r) = -45 / (pi h^6) (h - r)^2 r_vec / r    Müller et al. (2003)
    viscosity    lap W(r)  =  45 / (pi h^6) (h - r)                Müller et al. (2003)
    Wendland C2  W(r)      = 21 / (2 pi h^3) (1 - q)^4 (1 + 4 q),  q = r / h
                 grad W(r) = -210 / (pi h^5) (1 - q)^3 r_vec       Wendland (1995)

Each integrates to one over its support in 3D. In the smoothing-length convention of
Dehnen & Aly (2012), h = 2 h_s for Wendland C2; h = 2.4 to 2.6 dx (h_s = 1.2 to 1.3 dx)
gives 56 to 80 neighbours on a cubic lattice, poly6 at h = 2 dx 26. The inline
functions are the pair loops' building blocks; the compiled wrappers are for tests and
set-up.
"""
import math

from numba import njit

# The pair loops let the compiler fuse a * b + c into one FMA instruction (LLVM's
# ``contract``, which GCC applies by default where the CPU has FMA). It rounds once
# instead of twice, so a sum changes in its last bits, never more; nothing is
# reordered, approximated or assumed finite, and each pair term is still formed once and
# added to both particles with opposite signs. Measured on the dam break at h = 2.6 dx:
# density 10 %, correction sums 19 %, forces 13 % faster. (The LJ pair loop gains
# nothing from it and keeps plain rounding.)
FUSED = {"contract"}


@njit(inline="always")
def _poly6(r2, h2, c):
    """c (h^2 - r^2)^3 inside the support, c = 315 / (64 pi h^9)."""
    return c * (h2 - r2) ** 3 if r2 < h2 else 0.0


@njit(inline="always")
def _spiky_gradient(r, h, c):
    """grad W = value * r_vec with value = -c (h - r)^2 / r, c = 45 / (pi h^6)."""
    return -c * (h - r) ** 2 / r if 0.0 < r < h else 0.0


@njit(inline="always")
def _viscosity_laplacian(r, h, c):
    """c (h - r) inside the support, c = 45 / (pi h^6)."""
    return c * (h - r) if r < h else 0.0


@njit(inline="always")
def _wendland(r2, h, c):
    """c (1 - q)^4 (1 + 4 q), q = r / h, inside the support, c = 21 / (2 pi h^3)."""
    q = math.sqrt(r2) / h
    e = max(1.0 - q, 0.0)
    return c * e * e * e * e * (1.0 + 4.0 * q)


@njit(inline="always")
def density_norm(h, wendland):
    """The constant c of :func:`kernel_value`: 21 / (2 pi h^3) or 315 / (64 pi h^9)."""
    return 21.0 / (2.0 * math.pi * h ** 3) if wendland else 315.0 / (64.0 * math.pi * h ** 9)


@njit(inline="always")
def kernel_value(r2, h, c, wendland):
    """W(r) of the job's kernel (Wendland C2 or poly6), ``c`` from :func:`density_norm`."""
    return _wendland(r2, h, c) if wendland else _poly6(r2, h * h, c)


@njit(cache=True, error_model="numpy")
def poly6(r2, h):
    return _poly6(r2, h * h, 315.0 / (64.0 * math.pi * h ** 9))


@njit(cache=True, error_model="numpy")
def wendland_c2(r2, h):
    """Wendland's (1995) C2 function in 3D with support h: 21 / (2 pi h^3) (1 - q)^4 (1 + 4 q)."""
    return _wendland(r2, h, density_norm(h, True))


@njit(cache=True, error_model="numpy")
def wendland_gradient_factor(r, h):
    """grad W = factor * r_vec of :func:`wendland_c2`: -210 / (pi h^5) (1 - r/h)^3."""
    return -210.0 / (math.pi * h ** 5) * max(1.0 - r / h, 0.0) ** 3


@njit(cache=True, error_model="numpy")
def spiky_gradient_factor(r, h):
    """grad W = factor * r_vec, i.e. factor = -45 / (pi h^6) (h - r)^2 / r."""
    return _spiky_gradient(r, h, 45.0 / (math.pi * h ** 6))


@njit(cache=True, error_model="numpy")
def viscosity_laplacian(r, h):
    return _viscosity_laplacian(r, h, 45.0 / (math.pi * h ** 6))
