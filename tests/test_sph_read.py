"""SPH geometry from files (``fluid.read``, ``walls.read``): a geometry read back from the
particles of blocks runs as the blocks do, bit for bit by id, on 1, 2 and 3 ranks."""
import copy
import json

import numpy as np
import pytest

from dd_sph import config
from dd_sph.errors import UserError
from dd_sph.io import readers
from dd_sph.models.sph import SPH
from dd_sph.models.sph_files import close_pair
from dd_sph.simulation import Simulation

DX = 0.01
# a column beside an obstacle in a quasi-2D tank (periodic z)
BLOCKS = {"sph": {"k": 400.0, "mu": 0.001, "gravity": [0.0, -9.81, 0.0]},
          "fluid": {"dx": DX, "blocks": [{"lo": [0, 0, 0], "hi": [0.05, 0.08, 0.05]}]},
          "walls": {"obstacles": [{"lo": [0.12, 0, 0], "hi": [0.14, 0.03, 0.05]}]},
          "box": {"edges": [0.2, 0.1, 0.05], "periodic": [False, False, True]},
          "run": {"thermo_every": 0}}
FIELDS = ("x", "v", "rho", "p")


def block_particles():
    """The block job's particles as its model makes them: positions, fixed flags, and the
    number of the obstacle's."""
    cfg = config.from_dict(BLOCKS)
    ini = SPH(cfg).initial(cfg)
    return ini.x, ini.extra["fixed"], 2 * 3 * 5


def write_xyz(path, x, names, v=None):
    """A plain XYZ file (no Lattice), or with ``v`` an extended one with velocities."""
    with open(path, "w") as f:
        if v is None:
            f.write(f"{len(x)}\nparticles of a test\n")
        else:
            f.write(f"{len(x)}\nProperties=species:S:1:pos:R:3:velo:R:3\n")
        for k, (name, xi) in enumerate(zip(names, x)):
            row = [name, *map(repr, map(float, xi))]
            if v is not None:
                row += list(map(repr, map(float, v[k])))
            f.write(" ".join(row) + "\n")


def read_job(tmp_path):
    """The block job's fluid and obstacle written to files and read back."""
    x, fixed, n_obstacle = block_particles()
    fluid = x[fixed == 0]
    write_xyz(tmp_path / "fluid.xyz", fluid, ["fluid"] * len(fluid))
    write_xyz(tmp_path / "obstacle.xyz", x[-n_obstacle:], ["1"] * n_obstacle)
    raw = copy.deepcopy(BLOCKS)
    raw["fluid"] = {"dx": DX, "read": str(tmp_path / "fluid.xyz")}
    raw["walls"] = {"read": str(tmp_path / "obstacle.xyz")}
    return raw


def assert_same_steps(jobs, steps):
    """The jobs set up and run ``steps`` steps side by side: the same ids and x, v, rho and
    p by id, bit for bit, after the set-up and every step."""
    sims = [Simulation(config.from_dict(raw), out=None) for raw in jobs]
    for sim in sims:
        sim.setup()
    for step in range(steps + 1):
        got = [sim.gather() for sim in sims]
        for g in got[1:]:
            assert np.array_equal(g["id"], got[0]["id"])
            for k in FIELDS:
                assert np.array_equal(g[k], got[0][k]), (step, k)
        if step < steps:
            for sim in sims:
                sim.run(1)
    assert np.abs(got[0]["v"]).max() > 1e-3  # (the column has started to fall)
    return sims


def test_a_geometry_read_from_files_runs_as_the_same_geometry_from_blocks(tmp_path):
    assert_same_steps([BLOCKS, read_job(tmp_path)], 8)


def test_a_frame_of_fluid_and_walls_runs_as_the_blocks_it_was_written_from(tmp_path):
    """Frame 0 of the block job's trajectory holds fluid (species 0) and walls (1): read
    with walls.layers = 0 and the tank grown to the walls' box, it runs as the blocks."""
    raw = copy.deepcopy(BLOCKS)
    raw["run"]["steps"] = 0
    raw["output"] = {"dir": str(tmp_path), "every": 1}
    sim = Simulation(config.from_dict(raw), out=None).run_job()
    frame = tmp_path / "trajectory.0000.h5"
    snap = readers.read(frame, frame=0)
    assert sorted(set(snap.types.tolist())) == [0, 1]
    grown = copy.deepcopy(BLOCKS)
    grown["fluid"] = {"dx": DX, "read": str(frame), "frame": 0}
    grown["walls"] = {"layers": 0}
    grown["box"] = {"origin": sim.box.lo.tolist(), "edges": sim.box.edges.tolist(),
                    "periodic": [False, False, True]}
    assert_same_steps([BLOCKS, grown], 5)


def test_the_files_velocities_are_the_fluids(tmp_path):
    x, fixed, _ = block_particles()
    fluid = x[fixed == 0]
    v = np.random.default_rng(3).normal(scale=0.01, size=fluid.shape)
    write_xyz(tmp_path / "moving.xyz", fluid, ["0"] * len(fluid), v)
    raw = copy.deepcopy(BLOCKS)
    raw["fluid"] = {"dx": DX, "read": str(tmp_path / "moving.xyz")}
    sim = Simulation(config.from_dict(raw), out=None)
    every = sim.gather()
    assert np.array_equal(every["v"][:len(fluid)], v)
    assert not every["v"][len(fluid):].any()  # (walls at rest)


def test_one_two_and_three_ranks_run_a_read_geometry_as_the_blocks(tmp_path):
    from mpirun import run_parallel
    got = {}
    for name, raw, ranks in (("blocks", BLOCKS, (1,)), ("read", read_job(tmp_path), (1, 2, 3))):
        job = tmp_path / f"{name}.json"
        job.write_text(json.dumps(raw))
        for n in ranks:
            out = tmp_path / f"{name}{n}.npz"
            r = run_parallel("run_and_dump.py", [job, out, 20], n)
            assert r.returncode == 0, r.stderr[-3000:]
            got[name, n] = dict(np.load(out))
    ref = got["blocks", 1]
    for n in (1, 2, 3):
        other = got["read", n]
        assert np.array_equal(other["id"], ref["id"])
        for k in FIELDS:
            tol = 0.0 if n == 1 else 1e-9 * max(np.abs(ref[k]).max(), 1.0)
            assert np.abs(other[k] - ref[k]).max() <= tol, (n, k)


def test_hydrostatic_start_from_a_file_is_the_blocks(tmp_path):
    """fluid.hydrostatic with a file measures the depth from the highest particle plus
    dx/2: for one block, its top."""
    raw = copy.deepcopy(BLOCKS)
    raw["sph"]["density"] = "continuity"
    raw["fluid"]["hydrostatic"] = True
    read = read_job(tmp_path)
    read["sph"] = raw["sph"]
    read["fluid"]["hydrostatic"] = True
    a, b = (Simulation(config.from_dict(r), out=None).gather() for r in (raw, read))
    # (before the set-up: the density of the equation of state at the hydrostatic pressure)
    assert np.allclose(a["rho"], b["rho"], rtol=1e-14) and a["rho"].max() > 1001.8


def test_close_pairs_are_found_in_any_cell():
    rng = np.random.default_rng(1)
    x = rng.random((500, 3))
    x = x[np.argsort(x[:, 0])]
    d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(len(x)) * 9
    r = 0.5 * d.min() + 0.5 * np.sort(d.ravel())[2]  # between the closest pair and the next
    i, j = close_pair(x, r)
    assert d[i, j] < r and i < j
    assert close_pair(x, 0.99 * d.min()) is None


def test_a_fluid_particle_on_a_wall_particle_is_refused_naming_both_lines(tmp_path):
    raw = read_job(tmp_path)
    lines = (tmp_path / "obstacle.xyz").read_text().splitlines()
    lines[2] = "1 0.025 0.025 0.022"  # (a fluid site is at 0.025 0.025 0.025)
    (tmp_path / "obstacle.xyz").write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"the fluid particle at \[0.025, 0.025, 0.025\] \(.*fluid.xyz "
                                        r"line \d+\) is 0.3 dx from the wall particle at \[0.025, "
                                        r"0.025, 0.022\] \(.*obstacle.xyz line 3\): particles closer "
                                        "than dx/2 overlap"):
        Simulation(config.from_dict(raw), out=None)


def test_a_job_that_reads_files_writes_back_to_the_same_job():
    import tomllib
    for fluid, walls in (({"read": "f.xyz"}, {}), ({"read": "f.h5", "frame": 0}, {"layers": 0}),
                         ({"blocks": BLOCKS["fluid"]["blocks"]}, {"read": "w.data"})):
        raw = copy.deepcopy(BLOCKS)
        raw["fluid"] = {"dx": DX, **fluid}
        raw["walls"] = walls
        cfg = config.from_dict(raw)
        assert config.from_dict(tomllib.loads(config.to_toml(cfg))) == cfg
