"""How well any two cut planes can share a checkpoint's particles out on the grid 2 x 2 x 1:
the imbalance (largest brick's count over the mean) of the checkpoint's own planes, of the
planes dd_sph's balancer places on that state, and the least over every pair of planes at
the 0.5 % quantiles of x and y (a brute force, numpy only).

usage: python benchmarks/plane_limit.py CHECKPOINT.h5
"""
import sys

import h5py
import numpy as np

from dd_sph.balance import climbed_planes, work_histogram

GRID = (2, 2, 1)


def imbalance(x, cuts):
    c = [np.clip(np.searchsorted(cuts[d], x[:, d], side="right") - 1, 0, GRID[d] - 1)
         for d in range(3)]
    w = np.bincount(np.ravel_multi_index(tuple(c), GRID), minlength=4)
    return w.max() / w.mean()


def main(path):
    with h5py.File(path, "r") as f:
        x = f["particles/x"][...]
        lo, hi = f.attrs["box_lo"], f.attrs["box_hi"]
        own = [f[f"decomposition/cuts_{'xyz'[d]}"][...] for d in range(3)]
    work = work_histogram(x, lo, hi, GRID)
    planes = climbed_planes(work, GRID)
    placed = [lo[d] + (hi[d] - lo[d]) * np.asarray(planes[d]) / work.shape[d] for d in range(3)]
    z = np.array([lo[2], hi[2]])
    best = min(imbalance(x, [np.array([lo[0], a, hi[0]]), np.array([lo[1], b, hi[1]]), z])
               for a in np.quantile(x[:, 0], np.linspace(0.005, 0.995, 199))
               for b in np.quantile(x[:, 1], np.linspace(0.005, 0.995, 199)))
    print(f"{len(x)} particles: the checkpoint's planes {imbalance(x, own):.4f}, placed on this "
          f"state {imbalance(x, placed):.4f}, the best of every pair of planes {best:.4f}")


if __name__ == "__main__":
    main(sys.argv[1])
