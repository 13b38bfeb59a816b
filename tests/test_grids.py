"""The same job on the grids [1,1,1], [2,1,1], [1,2,1], [1,1,2], [2,2,1], [2,1,2], [3,2,1]
and [2,2,2] (8 ranks, oversubscribed, each grid on its own sub-communicator:
tests/mpi_scripts/grids.py): the particles match one rank by id, and so do restarts of a
checkpoint written on one grid onto another. The granular column is in
tests/test_granular.py."""
import json

import numpy as np
import pytest

from mpirun import run_parallel
from test_decomposition import HOT_GAS, LJ, min_image

GRIDS = ["2x1x1", "1x2x1", "1x1x2", "2x2x1", "2x1x2", "3x2x1", "2x2x2"]
RESTARTS = [["1x1x1", "2x2x2"], ["2x2x2", "3x2x1"], ["2x1x2", "1x1x1"]]

# a 3D dam break: the column against the left wall of a tank with walls at x and y, six
# periodic layers deep (three per brick along z)
DAM_3D = {"sph": {"k": 400.0, "mu": 0.001, "gravity": [0.0, -9.81, 0.0]},
          "fluid": {"dx": 0.0028575, "blocks": [{"lo": [0, 0, 0], "hi": [0.05715, 0.1143, 0.017145]}]},
          "box": {"edges": [0.28575, 0.142875, 0.017145], "periodic": [False, False, True]}}


def on_grids(tmp_path, case):
    """Run ``case`` (see grids.py) on 8 ranks; returns ``{name: arrays}``."""
    spec = tmp_path / "case.json"
    spec.write_text(json.dumps(case))
    r = run_parallel("grids.py", [spec, tmp_path], 8, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return {f.stem: dict(np.load(f)) for f in tmp_path.glob("*.npz")}


def grid_of(name):
    return [int(k) for k in name.split("x")]


def pairs():
    return [f"{a}-to-{b}" for a, b in RESTARTS]


def restart_case(raw, steps, more):
    return {"raw": raw, "steps": steps, "more": more,
            "restarts": [[grid_of(a), grid_of(b)] for a, b in RESTARTS + [["1x1x1", "1x1x1"]]]}


@pytest.fixture(scope="module")
def lj(tmp_path_factory):
    return on_grids(tmp_path_factory.mktemp("lj_grids"), restart_case(LJ, 100, 50))


@pytest.fixture(scope="module")
def dam(tmp_path_factory):
    return on_grids(tmp_path_factory.mktemp("dam_grids"), restart_case(DAM_3D, 150, 50))


def assert_same(got, ref, edges=None):
    assert np.array_equal(got["id"], ref["id"])
    d = got["x"] - ref["x"]
    assert np.abs(min_image(d, edges) if edges is not None else d).max() < 1e-9
    assert np.abs(got["v"] - ref["v"]).max() < 1e-9


@pytest.mark.parametrize("grid", GRIDS)
def test_lj_on_a_grid_of_bricks_matches_one_rank_by_id(lj, grid):
    ref, got = lj["1x1x1"], lj[grid]
    assert got["grid"].tolist() == grid_of(grid)
    assert ref["builds"] > 2 and got["sent"] > 50  # rebuilds, and particles crossed bricks
    err = np.linalg.norm(got["f0"] - ref["f0"], axis=1)
    assert np.all(err <= 1e-12 * np.linalg.norm(ref["f0"], axis=1) + 1e-14)
    assert_same(got, ref, ref["edges"])
    assert np.allclose(got["energy"], ref["energy"], rtol=1e-10, atol=0)


@pytest.mark.parametrize("pair", pairs())
def test_lj_restarted_from_one_grid_onto_another_matches(lj, pair):
    ref, got = lj["1x1x1-to-1x1x1"], lj[pair]
    assert got["grid"].tolist() == grid_of(pair.split("-to-")[1])
    assert_same(got, ref, ref["edges"])


@pytest.mark.parametrize("grid", GRIDS)
def test_the_dam_break_with_walls_and_newton_pairs_on_a_grid_matches_one_rank(dam, grid):
    ref, got = dam["1x1x1"], dam[grid]
    assert got["grid"].tolist() == grid_of(grid)
    assert_same(got, ref)
    assert np.abs(ref["v"]).max() > 1e-3  # the column has started to fall


@pytest.mark.parametrize("pair", pairs())
def test_the_dam_break_restarted_from_one_grid_onto_another_matches(dam, pair):
    assert_same(dam[pair], dam["1x1x1-to-1x1x1"])


def test_a_hot_gas_on_2x2x2_bricks_keeps_every_id_over_1000_steps(tmp_path):
    """grids.py checks at every rebuild that each id is held once, in its owner's brick."""
    got = on_grids(tmp_path, {"raw": HOT_GAS, "steps": 1000, "grids": [[2, 2, 2]]})["2x2x2"]
    assert got["builds"] > 50
    assert got["sent"] > 500, got["sent"]  # many brick crossings, along every dimension
    assert np.array_equal(np.sort(got["id"]), np.arange(got["natoms"]))
