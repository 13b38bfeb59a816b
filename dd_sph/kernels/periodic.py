"""Positions folded into a periodic box, in place (``Box.wrap``)."""
import math

from numba import njit


@njit(cache=True)
def wrap_periodic(x, image, lo, hi, edges, periodic):
    """Along every axis ``d`` with ``periodic[d]``: ``k = floor((x - lo) / L)``,
    ``x -= k L``, ``image += k``, so that ``x + image L`` is unchanged; a coordinate that
    the round-off leaves at ``hi`` (one image on) or a hair below ``lo`` is put on ``lo``
    (``k + 1`` for the first). One pass over the rows, no temporaries."""
    for d in range(3):
        if not periodic[d]:
            continue
        a, b, L = lo[d], hi[d], edges[d]
        for i in range(x.shape[0]):
            k = math.floor((x[i, d] - a) / L)
            c = x[i, d] - k * L
            if c >= b:
                k += 1.0
                c = a
            elif c < a:
                c = a
            x[i, d] = c
            image[i, d] += int(k)
