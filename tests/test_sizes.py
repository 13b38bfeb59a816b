"""Particle counts known before set-up equal what set-up makes; jobs too big stop at once."""
import time

import pytest

from conftest import make_config
from dd_sph import setups, sizes
from dd_sph.errors import UserError
from dd_sph.models import LJ, SPH
from dd_sph.simulation import Simulation

DAM = dict(sph={}, fluid={"dx": 0.01, "blocks": [{"lo": [0.1, -0.2, 0.3], "hi": [0.2, 0.0, 0.35]},
                                                   {"lo": [0.2, -0.2, 0.3], "hi": [0.3, -0.15, 0.35]}]},
           walls={"layers": 3, "open": ["y+"],
                  "obstacles": [{"lo": [0.4, -0.2, 0.3], "hi": [0.43, -0.16, 0.35]}]},
           box={"edges": [0.5, 0.3, 0.05], "origin": [0.1, -0.2, 0.3],
                "periodic": [False, False, True]})
GRAINS = dict(granular={}, grains={"radius": [0.001, 0.0012], "spacing": 0.0026,
                                   "blocks": [{"lo": [0.0, 0.0, 0.0], "hi": [0.02, 0.013, 0.03]},
                                              {"lo": [0.0, 0.013, 0.0], "hi": [0.02, 0.03, 0.011]}],
                                   "positions": [[0.01, 0.01, 0.045], [0.015, 0.02, 0.045]]},
              box={"edges": [0.03, 0.03, 0.05], "periodic": [True, True, False]})


@pytest.mark.parametrize("lattice", ["fcc", "bcc", "sc"])
@pytest.mark.parametrize("cells", [(2, 2, 2), (3, 5, 2), (7, 2, 4)])
def test_a_lattice_is_counted_as_made(lattice, cells):
    cfg = make_config(system={"lattice": lattice, "cells": list(cells)},
                      lj={"pairs": [{"types": [0, 0], "cutoff": 0.9}]}, neighbor={"skin": 0.1})
    assert sizes.count(cfg) == len(setups.lattice(lattice, cfg.system.density, cells)[0])
    assert sizes.count(cfg) == Simulation(cfg, out=None).natoms


def test_explicit_particles_are_counted():
    cfg = make_config(system={"lattice": "none", "positions": [[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]]},
                      box={"edges": [8.0, 8.0, 8.0]})
    assert sizes.count(cfg) == 2


def test_an_sph_tank_is_counted_as_made():
    """Two fluid blocks, walls with an open face and a periodic axis, an obstacle, an origin
    off zero: fluid, walls and obstacle each as the simulation makes them."""
    cfg = make_config(**DAM)
    sim = Simulation(cfg, out=None)
    fluid, walls, obstacle = (n for _, _, n in sizes.parts(cfg))
    assert fluid == sim.model.n_fluid
    assert obstacle == 3 * 4 * 5
    assert fluid + walls + obstacle == sizes.count(cfg) == sim.natoms


def test_grains_are_counted_as_made():
    cfg = make_config(**GRAINS)
    blocks, explicit = (n for _, _, n in sizes.parts(cfg))
    assert explicit == 2
    assert blocks + explicit == sizes.count(cfg) == Simulation(cfg, out=None).natoms


@pytest.mark.parametrize("tables, words", [
    (dict(system={"cells": [100000, 100000, 100000]}),
     ["4.00e+15 particles", "system.cells = [100000, 100000, 100000]", "bytes"]),
    ({**DAM, "walls": {"layers": 100000}}, ["wall 2.0e+11 from walls.layers = 100000", "bytes"]),
    ({**GRAINS, "grains": {"radius": [1e-9, 1e-9], "blocks": GRAINS["grains"]["blocks"]}},
     ["grains of blocks 1.2e+21 from grains.radius = [1e-09, 1e-09]", "more than the 2^62",
      "bytes per rank"]),
])
def test_a_job_too_big_for_the_node_is_refused_at_once(tables, words):
    cfg = make_config(**tables)
    start = time.perf_counter()
    with pytest.raises(UserError) as err:
        sizes.check_fits(cfg, nranks=4, ranks_on_node=4)
    assert time.perf_counter() - start < 0.2
    for w in words:
        assert w in str(err.value), str(err.value)


def test_the_set_up_or_the_share_decides_what_a_rank_needs():
    cfg = make_config(system={"cells": [20, 20, 20]})  # 32000 atoms
    setup, run = sizes.bytes_per_rank(cfg, 1)
    assert setup == 32000 * LJ.setup_bytes_per_particle
    assert 500 * 32000 < run < 600 * 32000  # r_c = 2.5, skin 0.3: about 39 pairs an atom
    assert sizes.bytes_per_rank(cfg, 8)[1] == pytest.approx(run / 8, rel=1e-3)
    sizes.check_fits(cfg, 1, 1, available=run)
    with pytest.raises(UserError, match=r"which need about .* bytes on this node .* per rank: "
                                        r"32000 particles a rank .*: use more nodes"):
        sizes.check_fits(cfg, 1, 2, available=run)
    with pytest.raises(UserError, match="every rank makes the whole system at set-up, about 250 "
                                        "bytes a particle.*more ranks do not help"):
        sizes.check_fits(cfg, 8, 8, available=8 * setup - 1)


def test_sph_pairs_grow_with_the_support():
    base = make_config(**DAM)
    wide = make_config(**{**DAM, "sph": {"h_over_dx": 3.0}})
    n = sizes.count(base)
    per_base, per_wide = (sizes.bytes_per_rank(c, 1)[1] / n for c in (base, wide))
    pairs = 0.5 * 4 / 3 * 3.141592653589793 * 2.4 ** 3  # h = 2 dx, skin 0.2 h
    assert per_base == pytest.approx(SPH.run_bytes_per_particle + SPH.bytes_per_pair * pairs, abs=1)
    assert per_wide == pytest.approx(SPH.run_bytes_per_particle + SPH.bytes_per_pair * pairs * 3.375,
                                     abs=1)


def test_the_walls_set_up_costs_their_whole_box():
    """A little fluid in a big closed tank: the walls are cut from a lattice over the whole
    outer box, which is what set-up costs."""
    cfg = make_config(sph={}, fluid={"dx": 0.01, "blocks": [{"lo": [0, 0, 0], "hi": [0.02, 0.02, 0.02]}]},
                      box={"edges": [1.0, 1.0, 1.0], "periodic": [False, False, False]})
    assert sizes.bytes_per_rank(cfg, 1)[0] >= SPH.wall_site_bytes * 106 ** 3


def test_available_memory_is_known_here():
    assert sizes.available_memory() > 0


def test_a_count_beyond_any_float_is_refused_too():
    cfg = make_config(granular={}, grains={"radius": [1e-300, 1e-300],
                                           "blocks": [{"lo": [0.0, 0.0, 0.0], "hi": [1e10, 1e10, 1e10]}]},
                      box={"edges": [1e10, 1e10, 2e10], "periodic": [True, True, False]})
    with pytest.raises(UserError, match=r"the job makes more than 1e\+308 particles \(grains of "
                                        r"blocks more than 1e\+308 from grains.radius"):
        sizes.check_fits(cfg, 1, 1)


def test_without_proc_meminfo_the_free_pages_are_available(monkeypatch):
    def missing(*args, **kwargs):
        raise FileNotFoundError(2, "No such file or directory")
    monkeypatch.setattr(sizes, "open", missing, raising=False)
    monkeypatch.setattr(sizes.os, "sysconf", {"SC_AVPHYS_PAGES": 1000, "SC_PAGE_SIZE": 4096}.get)
    assert sizes.available_memory() == 4096000
