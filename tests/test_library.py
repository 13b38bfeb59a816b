"""dd_sph as a library: runs that continue one trajectory, callbacks, thermo columns."""
from pathlib import Path

import h5py
import numpy as np
import pytest

from dd_sph import config
from dd_sph.errors import UserError
from dd_sph.simulation import Simulation

from conftest import NO_FILES

JOBS = Path(__file__).resolve().parents[1] / "jobs"
LJ = ["system.cells=[4, 4, 4]", "output.every=25", "checkpoint.every=0", "run.thermo_every=50"]
DAM = ["fluid.dx=0.0028575", "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
       "box.edges=[0.28575, 0.142875, 0.0142875]", "run.time=0.0", "output.every=10",
       "checkpoint.every=0", "run.thermo_every=10", "sph.density=\"continuity\""]


def datasets(folder):
    """{segment/name: data} of every dataset of every trajectory segment."""
    out = {}
    for path in sorted(Path(folder).glob("trajectory.*.h5")):
        with h5py.File(path, "r") as f:
            f.visititems(lambda name, obj: out.__setitem__(f"{path.name}/{name}", obj[()])
                         if isinstance(obj, h5py.Dataset) else None)
    return out


@pytest.mark.parametrize("job, sets, chunks", [("lj_melt.toml", LJ, [100] * 5),
                                               ("dam_break.toml", DAM, [7, 13, 20, 10])])
def test_runs_in_a_row_write_the_trajectory_of_one_run(tmp_path, job, sets, chunks):
    """sim.run(100) five times gives the trajectory and the end state of sim.run(500)."""
    def make(name):
        return Simulation(config.load(JOBS / job, [*sets, f"output.dir=\"{tmp_path / name}\""]),
                          out=None)
    with make("whole") as whole:
        whole.run(sum(chunks))
    with make("chunks") as parts:
        for n in chunks:
            parts.run(n)
    a, b = datasets(tmp_path / "whole"), datasets(tmp_path / "chunks")
    assert len(a) > 20 and a.keys() == b.keys()
    for name in a:
        if not name.endswith("parameters/config"):  # (names its own output folder)
            assert np.array_equal(a[name], b[name]), name
    assert sorted(p.name for p in (tmp_path / "chunks").glob("trajectory.*.h5")) == [
        "trajectory.0000.h5"]  # one segment
    with h5py.File(tmp_path / "chunks/trajectory.0000.h5") as f:
        steps = f["particles/all/position/step"][:]
    every = 25 if job == "lj_melt.toml" else 10
    assert steps.tolist() == list(range(0, sum(chunks) + 1, every))  # no repeat, no gap
    with h5py.File(tmp_path / "whole/checkpoint.h5") as fa, \
            h5py.File(tmp_path / "chunks/checkpoint.h5") as fb:
        for k in ("x", "v", "image"):
            assert np.array_equal(fa[f"particles/{k}"][()], fb[f"particles/{k}"][()]), k
    assert [t.step for t in parts.history] == sorted({t.step for t in parts.history})


def test_callbacks_see_local_and_gathered_particles_and_the_row():
    sim = Simulation(config.load(JOBS / "lj_melt.toml", LJ[:1] + NO_FILES), out=None)
    seen = []
    sim.add_callback(lambda s, p, row: seen.append(("local", s.step, row.step, len(p["x"]),
                                                    p["x"].flags.writeable)), every=10)
    sim.add_callback(lambda s, p, row: seen.append(("gathered", s.step, row.temp,
                                                    p["id"].tolist())),
                     every=25, particles="gathered")
    sim.add_callback(lambda s, p, row: seen.append(("none", s.step, p)), every=30, particles=None)
    sim.run(60)
    assert [e[1] for e in seen if e[0] == "local"] == [10, 20, 30, 40, 50, 60]
    assert all(e[1] == e[2] and e[3] == 256 and not e[4] for e in seen if e[0] == "local")
    gathered = [e for e in seen if e[0] == "gathered"]
    assert [e[1] for e in gathered] == [25, 50]
    assert all(e[2] > 0 and e[3] == list(range(256)) for e in gathered)
    assert [e[1:] for e in seen if e[0] == "none"] == [(30, None), (60, None)]


def test_a_thermo_column_of_the_users_the_mean_squared_displacement(tmp_path):
    """MSD from the image flags (unwrapped positions) as a thermo column, against the
    trajectory's frames unwrapped the same way."""
    sets = [*LJ, f"output.dir=\"{tmp_path}\"", "run.thermo_every=25"]
    sim = Simulation(config.load(JOBS / "lj_melt.toml", sets), out=None)
    start = sim.gather()
    x0 = start["x"] + start["image"] * sim.box.edges

    def msd(s, p):
        d = p["x"] + p["image"] * s.box.edges - x0[p["id"]]
        return float((d * d).sum()) / s.natoms

    sim.add_thermo("msd", msd, header="MSD", fmt=".6g")
    with sim:
        sim.run(200)
    rows = {t.step: t.msd for t in sim.history}
    assert rows[0] == 0.0 and 0 < rows[100] < rows[200]
    head, *lines = (tmp_path / "thermo.csv").read_text().splitlines()
    assert head.split(",")[-1] == "msd" and float(lines[-1].split(",")[-1]) == rows[200]
    with h5py.File(tmp_path / "trajectory.0000.h5") as f:
        p = f["particles/all"]
        for k, step in enumerate(p["position/step"][:]):
            x = p["position/value"][k] + p["image/value"][k] * p["box/edges/value"][k]
            assert np.mean(np.sum((x - x0) ** 2, axis=1)) == pytest.approx(rows[step], rel=1e-9)


def test_the_hooks_refuse_what_cannot_work(tmp_path):
    sim = Simulation(config.load(JOBS / "lj_melt.toml", LJ[:1] + NO_FILES), out=None)
    with pytest.raises(UserError, match="the key must be a new name"):
        sim.add_thermo("temp", lambda s, p: 0.0)
    with pytest.raises(UserError, match="reduce = "):
        sim.add_thermo("x2", lambda s, p: 0.0, reduce="mean")
    with pytest.raises(UserError, match="not a format of a number"):
        sim.add_thermo("x2", lambda s, p: 0.0, fmt="%d")
    with pytest.raises(UserError, match="whole number of steps >= 1"):
        sim.add_callback(print, every=0)
    with pytest.raises(UserError, match="choose \"local\""):
        sim.add_callback(print, every=1, particles="all")
    sim.run(2)
    with pytest.raises(UserError, match="added before the first run"):
        sim.add_thermo("x2", lambda s, p: 0.0)
    sim.close()
    with pytest.raises(UserError, match="this Simulation is closed"):
        sim.run(1)
