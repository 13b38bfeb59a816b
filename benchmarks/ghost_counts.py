"""Ghosts per rank over locals per rank, slabs against the auto grid of bricks, counted on
the real initial positions of LAMMPS' ``bench/in.lj`` (fcc, rho* = 0.8442, r_c = 2.5,
skin 0.3: ghost width 2.8).

usage: python benchmarks/ghost_counts.py [--cells 40 63] [--ranks 8 27 64]
       python benchmarks/ghost_counts.py --jobs     (the largest rank count of each job)

A rank's ghosts are every periodic image within the ghost width of its brick that is not
its own particle (what the halo delivers: tests/test_halo.py checks it against the same
enumeration). Along each dimension an image count ``m_d`` per particle (1 inside the
brick's extent along d, plus the images across its faces) multiplies into the count of
the widened brick, from which the locals are taken away. Nothing is timed.
"""
import argparse
from pathlib import Path

import numpy as np

from dd_sph import config
from dd_sph.decomposition import choose_grid, most_ranks
from dd_sph.errors import UserError
from dd_sph.models import make_model

WIDTH = 2.8  # cutoff 2.5 + skin 0.3
JOBS = Path(__file__).resolve().parents[1] / "jobs"


def lattice(cells):
    cfg = config.from_dict({"system": {"cells": [cells] * 3},
                            "lj": {"pairs": [{"types": [0, 0], "cutoff": 2.5}]}})
    made = make_model(cfg).initial(cfg)
    return made.x, made.box


def images(c, lo, hi, edge, width, periodic):
    """Per coordinate: how many of its images (periodic ones too along a periodic
    dimension) lie in ``[lo - width, hi + width)``."""
    return sum(((c + k * edge >= lo - width) & (c + k * edge < hi + width)).astype(np.int64)
               for k in ((-1, 0, 1) if periodic else (0,)))


def counts(x, dec, width):
    """``(locals, ghosts)`` per rank."""
    out = []
    for r in range(dec.nranks):
        lo, hi = dec.bounds(r)
        m = np.ones(len(x), dtype=np.int64)
        for d in range(3):
            m *= images(x[:, d], lo[d], hi[d], dec.box.edges[d], width, dec.box.periodic[d])
        local = int(np.count_nonzero(dec.owner(x) == r))
        out.append((local, int(m.sum()) - local))
    return np.array(out)


def row(x, box, nranks, grid):
    try:
        dec = choose_grid(box, nranks, WIDTH, grid)
    except UserError:
        return None
    c = counts(x, dec, WIDTH)
    return dec.grid, c[:, 1].mean() / c[:, 0].mean(), (c[:, 1] / c[:, 0]).max()


def largest_per_job():
    """Each job's box and ghost width (cutoff + skin): the most slabs and bricks."""
    print("| job | box | ghost width | slabs at most | bricks at most (grid) |")
    print("| --- | --- | --- | --- | --- |")
    for job in sorted(JOBS.glob("*.toml")):
        cfg = config.load(job)
        model = make_model(cfg)
        box = model.initial(cfg).box
        skin = cfg.neighbor.skin if cfg.neighbor.skin is not None else model.default_skin
        w = model.cutoff + skin
        per = [max(int(box.edges[d] / (w * (1.0 - 1e-9))), 1) for d in range(3)]
        print(f"| {job.name} | {' x '.join(f'{e:.4g}' for e in box.edges)} | {w:.4g} | "
              f"{most_ranks(box, w, slabs=True)} | {most_ranks(box, w)} ({per}) |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", type=int, nargs="+", default=[40, 63])
    ap.add_argument("--ranks", type=int, nargs="+", default=[8, 27, 64])
    ap.add_argument("--jobs", action="store_true", help="the largest rank count of each job")
    args = ap.parse_args(argv)
    if args.jobs:
        return largest_per_job()
    print("| atoms | ranks | slabs: ghosts/locals (max) | auto grid | bricks: ghosts/locals (max) |")
    print("| --- | --- | --- | --- | --- |")
    for cells in args.cells:
        x, box = lattice(cells)
        for n in args.ranks:
            slabs = row(x, box, n, (n, 1, 1))
            bricks = row(x, box, n, "auto")
            s = (f"{slabs[1]:.3f} ({slabs[2]:.3f})" if slabs else
                 f"too thin (at most {most_ranks(box, WIDTH, slabs=True)} slabs)")
            b = f"{list(bricks[0])} | {bricks[1]:.3f} ({bricks[2]:.3f})" if bricks else "- | -"
            print(f"| {len(x)} | {n} | {s} | {b} |")
        print(f"| {len(x)} | largest | {most_ranks(box, WIDTH, slabs=True)} slabs | "
              f"{most_ranks(box, WIDTH)} bricks | |")


if __name__ == "__main__":
    main()
