"""The box: ``[lo, hi)`` with a periodic flag per axis (the decomposition into ranks'
regions is in decomposition.py)."""
from dataclasses import dataclass

import numpy as np

from .errors import UserError
from .kernels.periodic import wrap_periodic


@dataclass(frozen=True)
class Box:
    """Orthorhombic box ``[lo, hi)`` with per-axis periodicity."""

    lo: np.ndarray
    hi: np.ndarray
    periodic: tuple

    @classmethod
    def from_edges(cls, edges, origin=(0.0, 0.0, 0.0), periodic=(True, True, True)):
        lo = np.asarray(origin, dtype=np.float64)
        return cls(lo, lo + np.asarray(edges, dtype=np.float64), tuple(bool(p) for p in periodic))

    @property
    def edges(self):
        return self.hi - self.lo

    @property
    def volume(self):
        return float(np.prod(self.edges))

    def wrap(self, x, image):
        """Map positions into ``[lo, hi)`` along the periodic axes, in place, and count the
        images crossed in ``image`` (so ``x + image * edges`` is unchanged)."""
        if any(self.periodic):
            wrap_periodic(x, image, self.lo, self.hi, self.edges,
                          np.array(self.periodic, dtype=np.bool_))

    def check_range(self, rng, what):
        """Refuse an interaction range that a periodic axis cannot hold twice."""
        for d in range(3):
            if self.periodic[d] and 2.0 * rng > self.edges[d]:
                raise UserError(
                    f"{what} = {rng:g} is more than half the periodic box edge along "
                    f"{'xyz'[d]} ({self.edges[d]:g}): make the box at least {2 * rng:g} wide "
                    f"or the cutoff/skin smaller")
