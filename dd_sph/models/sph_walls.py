"""The generalized wall boundary condition of Adami, Hu & Adams (2012), J. Comput. Phys.
231, 7057, for the SPH model's wall particles.

A wall particle w takes the pressure the fluid f near it extrapolates to its place,
with the body force g (eq. 27; a wall that moves at constant velocity has no
acceleration of its own):

    p_w = (sum_f p_f W_wf + g . sum_f rho_f (x_w - x_f) W_wf) / sum_f W_wf

and the density of the equation of state at p_w; for the viscous term it shows the
fluid the velocity (eqs. 22, 23)

    v~_w = 2 u_w - sum_f v_f W_wf / sum_f W_wf

(u_w the wall's prescribed velocity), which makes the velocity zero relative to the
wall at its surface: the no-slip condition. A free-slip wall takes no part in the
viscous term. A wall particle without fluid in its support gets p = 0, rho = rho0 and
v~ = u_w. The sums run over the pairs of a wall and a fluid particle within the
support; in a half list a pair with a periodic image of the rank's own particle is held
once, and its share is added at the image's owner row (``HaloPlan.owner``), a pair with
another rank's particle by both ranks.
"""
import numpy as np
from numba import njit, prange, uint64

from ..kernels.chunks import add_chunks, chunk_target, written_rows
from ..kernels.smoothing import FUSED, density_norm, kernel_value

SUMS = 8  # sum W, sum p W, sum rho W (x_w - x_f) (3), sum v W (3)


@njit(parallel=True, cache=True, error_model="numpy", fastmath=FUSED)
def sph_wall_sums(x, v, rho, p, fixed, nlocal, owner, mixed, mixed_first, h, wendland, S, bounds,
                  blocks, buf):
    """S_w = (sum_f W_wf, sum_f p_f W_wf, sum_f rho_f W_wf (x_w - x_f), sum_f v_f W_wf) over
    the pairs of a wall and a fluid particle (``mixed``, rows ``mixed_first``, from
    :func:`dd_sph.models.sph.sph_fixed_pairs`), for every row of ``S`` (j's fields at
    ``owner[j]``, and its share added there). The rows run in the chunks ``bounds`` (of this list) with the
    buffers ``buf`` and the flags ``blocks`` (:mod:`dd_sph.kernels.chunks`), ``buf[0]``
    being ``S`` itself (``ChunkBuffers.outputs``)."""
    h2 = h * h
    c = density_norm(h, wendland)
    nchunks = len(bounds) - 1
    for b in prange(blocks.shape[1]):
        lo, hi = written_rows(blocks, b, len(S))
        for i in range(lo, hi):
            for m in range(SUMS):
                S[i, m] = 0.0
    for chunk in prange(nchunks):
        out = chunk_target(buf, chunk, bounds, blocks, True)
        for i in range(bounds[chunk], bounds[chunk + 1]):
            wall_i = fixed[i] != 0
            for k in range(uint64(mixed_first[i]), uint64(mixed_first[i + 1])):
                j = mixed[k]
                o = owner[j]
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                dz = x[i, 2] - x[j, 2]
                r2 = dx * dx + dy * dy + dz * dz
                if r2 >= h2:
                    continue
                w = kernel_value(r2, h, c, wendland)
                if wall_i:  # x_w - x_f = x_i - x_j
                    wall, fl, sign = i, o, 1.0
                else:
                    wall, fl, sign = o, i, -1.0
                rw = rho[fl] * w * sign
                out[wall, 0] += w
                out[wall, 1] += p[fl] * w
                out[wall, 2] += rw * dx
                out[wall, 3] += rw * dy
                out[wall, 4] += rw * dz
                out[wall, 5] += v[fl, 0] * w
                out[wall, 6] += v[fl, 1] * w
                out[wall, 7] += v[fl, 2] * w
    add_chunks(buf, S, bounds, blocks, True)


@njit(inline="always")
def eos_density(p, rho0, k, tait):
    """The equation of state inverted: the density of the pressure ``p`` (less the
    background pressure), linear ``rho0 + p / k`` or Tait's ``rho0 (1 + 7 p / (rho0 k))^(1/7)``
    (Monaghan 1994), floored at 1e-6 rho0 below Tait's lowest pressure, -rho0 k / 7."""
    if tait:
        return rho0 * max(1.0 + 7.0 * p / (rho0 * k), 1e-6) ** (1.0 / 7.0)
    return rho0 + p / k


@njit(cache=True, error_model="numpy")
def sph_wall_state(S, fixed, v, nlocal, gravity, rho0, k, tait, clamp, pb, p, rho, vw):
    """The wall locals' pressure, density (:func:`eos_density` of p - pb, ``pb`` the
    background pressure) and viscous velocity ``vw`` from their sums ``S``
    (:func:`sph_wall_sums`); a fluid local's ``vw`` is its
    velocity."""
    for i in range(nlocal):
        if fixed[i] == 0 or S[i, 0] <= 0.0:
            for d in range(3):
                vw[i, d] = v[i, d]
            if fixed[i] != 0:
                p[i] = max(pb, 0.0) if clamp else pb
                rho[i] = rho0
            continue
        sw = S[i, 0]
        pw = (S[i, 1] + gravity[0] * S[i, 2] + gravity[1] * S[i, 3] + gravity[2] * S[i, 4]) / sw
        if clamp:
            pw = max(pw, 0.0)
        p[i] = pw
        rho[i] = eos_density(pw - pb, rho0, k, tait)
        for d in range(3):
            vw[i, d] = 2.0 * v[i, d] - S[i, 5 + d] / sw


def beyond_faces(x, interior):
    """``{face: mask}`` of the points ``x`` beyond each non-periodic face of ``interior``
    (the tank's inside): the wall layers of that face, corners in several."""
    out = {}
    for d, axis in enumerate("xyz"):
        if not interior.periodic[d]:
            out[axis + "-"] = x[:, d] < interior.lo[d]
            out[axis + "+"] = x[:, d] >= interior.hi[d]
    return out


def set_wall_motion(p, n, interior, walls):
    """The wall locals' prescribed velocity (``walls.moving``; a moving face's velocity
    holds for the edges it shares, as a lid spans the cavity) and free-slip flag (beyond a
    ``walls.free_slip`` face and beyond no other wall face); obstacles are fixed and
    no-slip. Set at every start, so a restart follows the job file."""
    wall = p.fixed[:n] != 0
    faces = beyond_faces(p.x[:n], interior)
    v = p.v[:n]
    v[wall] = 0.0
    for m in walls.moving:
        v[wall & faces[m.face]] = m.velocity
    slip = np.zeros(n, dtype=bool)
    for face in walls.free_slip:
        slip |= faces[face]
    for face, beyond in faces.items():
        if face not in walls.free_slip:
            slip &= ~beyond
    p.slip[:n] = slip & wall
