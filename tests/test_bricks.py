"""A Px x Py x Pz grid of bricks: its geometry against explicit formulas, the auto grid
against counted ghosts, the messages of grids that do not fit, and on sub-communicators
of 8 ranks the halo at brick edges and corners and the MPI Cartesian neighbours."""
import itertools
import json
import re
import sys

import numpy as np
import pytest

from dd_sph import config
from dd_sph.decomposition import Bricks, choose_grid, factorisations, fitting_grids, most_ranks
from dd_sph.domain import Box
from dd_sph.errors import ConfigError, UserError
from mpirun import SCRIPTS, run_parallel

sys.path.insert(0, str(SCRIPTS.parent.parent / "benchmarks"))
from ghost_counts import counts  # noqa: E402  (ghosts counted image by image)

GRID = (3, 2, 4)


def test_ranks_are_laid_out_in_c_order_as_mpi_cart_create_numbers_them():
    box = Box.from_edges([3.0, 2.0, 4.0])
    dec = Bricks(box, GRID)
    for rank, (i, j, k) in enumerate(itertools.product(range(3), range(2), range(4))):
        assert (i * 2 + j) * 4 + k == rank
        assert dec.coords(np.array([rank]))[0].tolist() == [i, j, k]
        assert dec.rank_at([i, j, k]) == rank
        lo, hi = dec.bounds(rank)
        assert lo.tolist() == [i, j, k] and hi.tolist() == [i + 1, j + 1, k + 1]


@pytest.mark.parametrize("grid", [GRID, (1, 3, 1), (2, 1, 1), (1, 1, 1)])
@pytest.mark.parametrize("periodic", [(True, True, True), (False, True, False)])
def test_every_position_is_owned_by_the_brick_that_holds_it_and_neighbours_share_faces(periodic,
                                                                                    grid):
    box = Box.from_edges([7.0, 5.0, 9.0], (-1.0, 2.0, 0.5), periodic)
    dec = Bricks(box, grid)
    x = box.lo + np.random.default_rng(0).random((5000, 3)) * box.edges
    x = np.vstack([x, box.lo, np.nextafter(box.hi, -np.inf)])
    owner = dec.owner(x)
    for r, xi in zip(owner, x):
        lo, hi = dec.bounds(r)
        assert np.all((lo <= xi) & (xi < hi))
    for r in range(dec.nranks):  # looked up from a rank's point of view: the same owners
        assert np.array_equal(dec.owner_from(x, r), owner)
    for r in range(dec.nranks):
        lo, hi = dec.bounds(r)
        c = dec.coords(np.array([r]))[0]
        for d in range(3):
            rest = [e for e in range(3) if e != d]
            lower, upper = dec.neighbours(r, d)
            first, last = c[d] == 0, c[d] == dec.grid[d] - 1
            if lower < 0:  # only a wall closes the grid
                assert not periodic[d] and first
            else:  # its upper face is this lower one, or the box's across the seam
                nlo, nhi = dec.bounds(lower)
                assert nhi[d] == (box.hi[d] if first else lo[d])
                assert np.array_equal(nlo[rest], lo[rest])
            if upper < 0:
                assert not periodic[d] and last
            else:
                nlo, nhi = dec.bounds(upper)
                assert nlo[d] == (box.lo[d] if last else hi[d])
                assert np.array_equal(nlo[rest], lo[rest])


def test_a_wall_particle_beyond_a_face_belongs_to_the_brick_at_that_face():
    box = Box.from_edges([4.0, 4.0, 4.0], periodic=(False, False, True))
    dec = Bricks(box, (2, 2, 1))
    beyond = np.array([[-0.3, -0.2, 1.0], [4.2, 1.0, 1.0], [1.0, 4.5, 3.9], [4.1, 4.1, 0.0]])
    assert dec.owner(beyond).tolist() == [0, 2, 1, 3]
    assert all(dec.owner_from(beyond, r).tolist() == [0, 2, 1, 3] for r in range(4))


def test_factorisations_are_every_ordered_triple():
    assert sorted(factorisations(12)) == sorted(
        (a, b, c) for a in range(1, 13) for b in range(1, 13) for c in range(1, 13)
        if a * b * c == 12)


@pytest.mark.parametrize("edges,periodic,nranks", [
    ((30.0, 10.0, 10.0), (True, True, True), 4), ((10.0, 10.0, 10.0), (True, True, True), 8),
    ((20.0, 20.0, 6.0), (True, True, True), 4), ((24.0, 12.0, 12.0), (False, True, True), 6),
    ((16.0, 16.0, 16.0), (False, False, False), 12)])
def test_the_auto_grid_has_the_fewest_ghosts_counted_on_a_uniform_gas(edges, periodic, nranks):
    """Against ghosts counted image by image on 40 000 random positions, not the formula."""
    box = Box.from_edges(edges, periodic=periodic)
    x = np.random.default_rng(1).random((40000, 3)) * box.edges
    ghosts = {g: counts(x, Bricks(box, g), 2.0)[:, 1].sum() for g in fitting_grids(box, nranks, 2.0)}
    best = min(ghosts.values())
    auto = choose_grid(box, nranks, 2.0).grid
    assert ghosts[auto] <= best * 1.02, (auto, ghosts)


def test_a_cube_on_two_ranks_is_cut_along_x():
    box = Box.from_edges([10.0, 10.0, 10.0])
    assert choose_grid(box, 2, 2.8).grid == (2, 1, 1)
    assert choose_grid(box, 3, 2.8).grid == (3, 1, 1)
    assert choose_grid(box, 8, 2.8).grid == (2, 2, 2)


def test_auto_never_takes_a_grid_too_narrow_when_another_fits():
    # 8 ranks: (2, 2, 2) has least ghosts but bricks 2.5 along z < 2.8; (4, 2, 1) fits
    box = Box.from_edges([20.0, 10.0, 5.0])
    assert (2, 2, 2) not in fitting_grids(box, 8, 2.8)
    assert choose_grid(box, 8, 2.8).grid == (4, 2, 1)


def test_a_walled_dimension_of_one_brick_needs_no_width():
    box = Box.from_edges([12.0, 12.0, 1.0], periodic=(True, True, False))
    assert choose_grid(box, 4, 2.8).grid == (2, 2, 1)
    with pytest.raises(UserError, match="bricks of 0.5 along z"):
        choose_grid(box, 4, 2.8, (2, 1, 2))


def test_a_grid_of_another_rank_count_names_the_grids_that_fit():
    box = Box.from_edges([12.0, 6.0, 6.0])
    with pytest.raises(UserError) as e:
        choose_grid(box, 2, 2.8, (2, 2, 1))
    assert str(e.value) == (
        "decomposition.grid = [2, 2, 1] makes 4 bricks, but the job runs on 2 ranks: grids of "
        "this rank count that fit the box: [2, 1, 1], [1, 2, 1], [1, 1, 2] (or "
        "decomposition.grid = \"auto\"); slabs allow at most 4 ranks")


def test_too_narrow_bricks_name_the_grids_that_fit():
    box = Box.from_edges([12.0, 6.0, 6.0])
    with pytest.raises(UserError) as e:
        choose_grid(box, 4, 2.8, (1, 4, 1))
    assert str(e.value) == (
        "bricks of 1.5 along y (the grid [1, 4, 1]) are narrower than the ghost width 2.8 "
        "(cutoff + skin) on 4 ranks: grids of this rank count that fit the box: [4, 1, 1], "
        "[2, 2, 1], [2, 1, 2], [1, 2, 2] (or decomposition.grid = \"auto\"); slabs allow at "
        "most 4 ranks")  # (least ghosts first; [4, 1, 1] and [2, 2, 1] tie, x first)
    assert most_ranks(box, 2.8) == 4 * 2 * 2 and most_ranks(box, 2.8, slabs=True) == 4


def test_a_star_leaves_a_count_to_the_auto_choice_among_the_grids_that_fit():
    """LAMMPS' ``processors * 1 1``: the best fitting grid with the given counts."""
    box = Box.from_edges([10.0, 10.0, 30.0])
    assert choose_grid(box, 2, 2.8).grid == (1, 1, 2)  # (the long axis, by the box)
    assert choose_grid(box, 2, 2.8, ("*", 1, 1)).grid == (2, 1, 1)
    assert choose_grid(box, 3, 2.8, ("*", 1, 1)).grid == (3, 1, 1)
    assert choose_grid(box, 4, 2.8, ("*", "*", 1)).grid == (2, 2, 1)
    assert choose_grid(box, 4, 2.8, ("*", 1, "*")).grid == (1, 1, 4)
    assert choose_grid(box, 4, 2.8, ("*", "*", "*")).grid == choose_grid(box, 4, 2.8).grid
    assert choose_grid(box, 6, 2.8, (2, "*", "*")).grid == (2, 1, 3)


def test_a_star_grid_that_no_grid_fits_names_the_grids_that_do():
    box = Box.from_edges([10.0, 10.0, 30.0])
    with pytest.raises(UserError) as e:
        choose_grid(box, 3, 2.8, ("*", 2, 1))
    assert str(e.value) == (
        'decomposition.grid = ["*", 2, 1]: no grid of 3 ranks has these counts: grids of this '
        "rank count that fit the box: [1, 1, 3], [3, 1, 1], [1, 3, 1] (or decomposition.grid = "
        "\"auto\"); slabs allow at most 3 ranks")
    with pytest.raises(UserError, match=re.escape(
            'decomposition.grid = ["*", 1, 1]: no grid of 4 ranks with these counts has bricks '
            "at least the ghost width 2.8 (cutoff + skin) wide: grids")):
        choose_grid(box, 4, 2.8, ("*", 1, 1))  # (slabs 2.5 wide)


@pytest.mark.parametrize("grid,words", [
    ([0, 1, 1], "decomposition.grid = [0, 1, 1]: each count must be >= 1"),
    (["x", 1, 1], "decomposition.grid = ['x', 1, 1]: each count must be >= 1"),
    (["*", 0, 1], "decomposition.grid = ['*', 0, 1]: each count must be >= 1"),
    ([True, 1, 1], "decomposition.grid = [True, 1, 1]: expected a string or a list of 3 values"),
    ("slabs", "decomposition.grid = 'slabs': allowed values are 'auto'"),
    ([2, 1], "decomposition.grid = [2, 1]: expected a string or a list of 3 values"),
    (2, "decomposition.grid = 2: expected a string or a list of 3 values")])
def test_a_bad_grid_in_the_job_file_is_refused(grid, words):
    raw = {"lj": {"pairs": [{"types": [0, 0], "cutoff": 2.5}]}, "decomposition": {"grid": grid}}
    with pytest.raises(ConfigError, match=re.escape(words)):
        config.from_dict(raw)


def test_a_grid_reads_back_from_the_configuration_text():
    raw = {"lj": {"pairs": [{"types": [0, 0], "cutoff": 2.5}]}, "decomposition": {"grid": [1, 2, 1]}}
    cfg = config.from_dict(raw)
    assert cfg.decomposition.grid == (1, 2, 1)
    assert config.loads(config.to_toml(cfg).encode(), "text").decomposition.grid == (1, 2, 1)
    assert config.from_dict({"lj": raw["lj"]}).decomposition.grid == "auto"
    raw["decomposition"]["grid"] = ["*", 1, 1]
    cfg = config.from_dict(raw)
    assert cfg.decomposition.grid == ("*", 1, 1)
    assert config.loads(config.to_toml(cfg).encode(), "text").decomposition.grid == ("*", 1, 1)


def test_the_halo_at_brick_edges_and_corners_and_the_cartesian_neighbours_on_8_ranks(tmp_path):
    """tests/test_halo.py's checks (every ghost exactly the periodic images within the ghost
    width, forward and reverse through them; migration) on 9 grids up to [2, 2, 2] with
    periodic and walled faces, on sub-communicators of 8 ranks."""
    out = tmp_path / "done.json"
    r = run_parallel("halo_on_grids.py", [out], 8, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert len(json.loads(out.read_text())) == 9


def test_more_ranks_than_the_box_allows_names_the_most():
    box = Box.from_edges([13.44, 8.4, 8.4])  # 4 x 3 x 3 bricks of 2.8 at most
    with pytest.raises(UserError) as e:
        choose_grid(box, 37, 2.8)
    assert str(e.value) == ("bricks must be at least the ghost width 2.8 (cutoff + skin) wide: "
                            "this box allows at most 36 ranks (slabs along x: at most 4)")
    assert choose_grid(box, 36, 2.8).grid == (4, 3, 3)
