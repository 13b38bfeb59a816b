"""``dd-sph plot``: snapshots, observables, the dam-break front and a movie."""
import struct
from pathlib import Path

import pytest

from dd_sph import config
from dd_sph.bench import COARSE_DAM
from dd_sph.cli import main
from dd_sph.plot import SERIES_PX, SNAPSHOT_PX
from dd_sph.simulation import Simulation

JOBS = Path(__file__).resolve().parents[1] / "jobs"


def png_size(path):
    head = Path(path).read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def write_run(folder, job, sets):
    cfg = config.load(JOBS / job, [*sets, f'output.dir="{folder}"', "checkpoint.every=0"])
    Simulation(cfg, out=None).run_job()
    return folder


@pytest.fixture(scope="module")
def dam(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dam")
    return write_run(folder, "dam_break.toml", [*COARSE_DAM, "run.time=0.0", "run.steps=60",
                                                "output.every=20", "run.thermo_every=20"])


@pytest.fixture(scope="module")
def grains(tmp_path_factory):
    folder = tmp_path_factory.mktemp("grains")
    return write_run(folder, "granular_column.toml", ["run.time=0.0", "run.steps=40",
                                                      "output.every=20", "run.thermo_every=20"])


def test_dam_break_pictures(dam, tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["plot", str(dam), "--out", str(out), "--color", "pressure"]) == 0
    shots = sorted(out.glob("snapshot_*.png"))
    assert [p.name for p in shots] == [f"snapshot_{s:09d}.png" for s in (0, 20, 40, 60)]
    for p in shots:
        assert png_size(p) == SNAPSHOT_PX and p.stat().st_size > 10000
    assert png_size(out / "observables.png") == SERIES_PX
    assert (out / "front.png").stat().st_size > 10000 and (out / "front.csv").exists()
    assert capsys.readouterr().out.count("wrote ") == 6


@pytest.mark.parametrize("color", ["speed", "rank", "species"])
def test_granular_snapshots_in_any_colour_and_a_movie(grains, tmp_path, color):
    out = tmp_path / color
    args = ["plot", str(grains / "trajectory.0000.h5"), "--out", str(out), "--color", color,
            "--frames", "0", "-1"]
    assert main(args + (["--movie"] if color == "speed" else [])) == 0
    assert sorted(p.name for p in out.glob("snapshot_*.png")) == [
        "snapshot_000000000.png", "snapshot_000000040.png"]
    assert png_size(out / "snapshot_000000040.png") == SNAPSHOT_PX
    if color == "speed":
        movie = next(out.glob("movie.*"))
        assert movie.suffix in (".gif", ".mp4") and movie.stat().st_size > 10000


@pytest.mark.parametrize("args, words", [
    (["no/such/folder"], ["no/such/folder does not exist"]),
    (["GRAINS", "--color", "density"], ["--color density", "no density"]),
    (["GRAINS", "--frames", "7"], ["--frames 7", "3 frames"]),
])
def test_plot_bad_input_exits_2_with_a_message(grains, args, words, capsys):
    args = [str(grains) if a == "GRAINS" else a for a in args]
    assert main(["plot", *args, "--out", str(grains / "bad")]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


def test_a_3d_box_is_cut_to_a_slice(tmp_path):
    folder = write_run(tmp_path / "lj", "lj_melt.toml", ["system.cells=[6, 6, 6]",
                                                         "run.steps=10", "output.every=10"])
    from dd_sph.plot import Trajectory, _in_slice, _slice_note, plane_axes

    traj = Trajectory(folder)
    h, v, depth = plane_axes(traj)
    assert (h, v, depth) == (0, 1, 2)  # a cube, no gravity: x across, y up, z cut
    x = traj.frame(0)["position"]
    shown = _in_slice(traj, x, depth)
    assert 0 < shown.sum() < 0.3 * len(x)  # a slice: here a spacing either side of the middle
    assert "slice z" in _slice_note(traj, depth)
    assert main(["plot", str(folder), "--out", str(tmp_path / "p")]) == 0
    assert png_size(tmp_path / "p" / "snapshot_000000010.png") == SNAPSHOT_PX


def test_a_snapshot_draws_every_fluid_particle_where_it_is_in_its_colour(dam):
    """The dam break's last frame: the coloured markers are the fluid particles of the file
    at their (x, y), coloured by their pressure; the walls are drawn apart, in grey."""
    import h5py
    import numpy as np

    from dd_sph.plot import Trajectory, _draw_frame, _figure, _pyplot, _walls

    traj = Trajectory(dam)
    data = traj.frame(len(traj.steps) - 1)
    with h5py.File(sorted(dam.glob("trajectory.*.h5"))[-1], "r") as f:
        x = f["particles/all/position/value"][-1]
        p = f["particles/all/pressure/value"][-1]
        fluid = f["particles/all/species"][:] == 0
    assert np.array_equal(_walls(traj, data), ~fluid)
    plt = _pyplot()
    fig, ax = _figure(plt, SNAPSHOT_PX)
    sc, _ = _draw_frame(ax, traj, data, ~fluid, "pressure", (0.0, p.max()), (0, 1, 2), fig)
    assert np.array_equal(sc.get_offsets(), x[fluid][:, :2])  # quasi-2D: all of them
    assert np.array_equal(sc.get_array(), p[fluid])
    grey = [c for c in ax.collections if c is not sc]
    assert len(grey) == 1 and len(grey[0].get_offsets()) == (~fluid).sum()
    plt.close(fig)


def test_front_csv_is_the_thermo_rows_front_on_martin_and_moyce_axes(dam, tmp_path):
    """front.csv against thermo.csv: T = t sqrt(2 g / a), Z = front / a (a = 2.25 in)."""
    import numpy as np

    assert main(["plot", str(dam), "--out", str(tmp_path)]) == 0
    front = np.loadtxt(tmp_path / "front.csv", delimiter=",", skiprows=1)
    rows = np.genfromtxt(dam / "thermo.csv", delimiter=",", names=True)
    a = 0.05715
    assert np.allclose(front[:, 0], rows["time"]) and np.allclose(front[:, 2], rows["front"])
    assert np.allclose(front[:, 1], rows["time"] * np.sqrt(2 * 9.81 / a), rtol=1e-12)
    assert np.allclose(front[:, 3], rows["front"] / a, rtol=1e-12)


def test_colour_by_rank_shows_the_bricks_of_a_2x2x1_grid(tmp_path):
    """The frame written at step 0 of a dam break on [2, 2, 1]: each particle's rank is
    the brick that holds it (four quadrants of the picture), and the snapshot draws it."""
    import h5py
    import numpy as np

    from dd_sph.decomposition import Bricks
    from dd_sph.domain import Box
    from mpirun import run_python

    sets = [*COARSE_DAM, "run.time=0.0", "run.steps=20", "output.every=20", "checkpoint.every=0",
            "decomposition.grid=[2, 2, 1]", "balance.mode=\"off\"", f'output.dir="{tmp_path}"']
    r = run_python(["-m", "dd_sph", "run", JOBS / "dam_break.toml",
                    *[a for s in sets for a in ("--set", s)]], 4, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(tmp_path / "trajectory.0000.h5", "r") as f:
        x = f["particles/all/position/value"][0]
        rank = f["particles/all/rank/value"][0]
        lo, edges = f["particles/all/box/offset/value"][0], f["particles/all/box/edges/value"][0]
    bricks = Bricks(Box.from_edges(edges, lo, (False, False, True)), (2, 2, 1))
    assert np.array_equal(rank, bricks.owner(x))  # (equal bricks: balance is off here)
    assert sorted(set(rank.tolist())) == [0, 1, 2, 3]
    out = tmp_path / "plots"
    assert main(["plot", str(tmp_path), "--out", str(out), "--color", "rank", "--frames", "0"]) == 0
    assert png_size(out / "snapshot_000000000.png") == SNAPSHOT_PX
