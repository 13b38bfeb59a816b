"""H5MD trajectory, XDMF, checkpoints and restarts (also after kill -9, onto other rank counts)."""
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

from mpirun import run_python

JOBS = Path(__file__).resolve().parents[1] / "jobs"
SMALL_LJ = ["system.cells=[8, 5, 5]", "output.every=10", "checkpoint.every=50",
            "run.steps=100", "run.thermo_every=50"]


def dd_sph(folder, nranks, extra=(), restart=None, job="lj_melt.toml", timeout=300, **env):
    sets = SMALL_LJ if job == "lj_melt.toml" else []
    args = ["-m", "dd_sph", "run", JOBS / job, "--set", f"output.dir=\"{folder}\""]
    args += [a for s in [*sets, *extra] for a in ("--set", s)]
    if restart:
        args += ["--restart", restart]
    r = run_python(args, nranks, timeout=timeout, **env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def frames(folder):
    """(segment, step) of every frame in every readable segment, in order."""
    out = []
    for path in sorted(Path(folder).glob("trajectory.*.h5")):
        with h5py.File(path, "r") as f:
            out += [(path.name, int(s)) for s in f["particles/all/position/step"][:]]
    return out


def last_positions(folder):
    path = sorted(Path(folder).glob("trajectory.*.h5"))[-1]
    with h5py.File(path, "r") as f:
        return (f["particles/all/position/value"][-1], f["particles/all/id/value"][-1],
                f["particles/all/box/edges/value"][-1])


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    folder = tmp_path_factory.mktemp("straight")
    dd_sph(folder, 1)
    return folder


def test_h5md_layout(straight):
    with h5py.File(straight / "trajectory.0000.h5", "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == b"dd_sph" and "name" in f["h5md/author"].attrs
        box = f["particles/all/box"]
        assert box.attrs["dimension"] == 3 and list(box.attrs["boundary"]) == [b"periodic"] * 3
        assert box["edges/value"].shape[1:] == (3,)
        for name in ("position", "velocity", "id", "species", "mass"):
            g = f[f"particles/all/{name}"]
            assert set(g) == {"step", "time", "value"} and g["value"].shape[1] == 800
            assert g["value"].chunks is not None and g["value"].maxshape[0] is None
            assert "unit" not in g["value"].attrs  # reduced LJ units have none
        assert np.array_equal(f["particles/all/id/value"][0], np.arange(800))  # rows by id
        for name in ("kinetic_energy", "potential_energy", "total_energy", "temperature", "pressure"):
            assert f[f"observables/{name}/value"].shape == f["particles/all/position/step"].shape
        assert "[system]" in f["parameters/config"][()].decode()
    assert frames(straight) == [(f"trajectory.{k:04d}.h5", s) for k, s in
                                [(0, 0), (0, 10), (0, 20), (0, 30), (0, 40), (0, 50), (1, 60),
                                 (1, 70), (1, 80), (1, 90), (1, 100)]]


def test_sph_trajectory_has_si_units_and_law_fields(tmp_path):
    extra = ["fluid.dx=0.0028575", "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
             "box.edges=[0.28575, 0.142875, 0.0142875]", "run.time=0.003", "output.every=20"]
    dd_sph(tmp_path, 2, extra, job="dam_break.toml")
    with h5py.File(tmp_path / "trajectory.0000.h5", "r") as f:
        p = f["particles/all"]
        assert p["position/value"].attrs["unit"] == b"m" and p["pressure/value"].attrs["unit"] == b"Pa"
        assert p["density/value"].attrs["unit"] == b"kg m-3" and p["position/time"].attrs["unit"] == b"s"
        assert list(p["box"].attrs["boundary"]) == [b"none", b"none", b"periodic"]
        assert set(np.unique(p["species/value"][0])) == {0, 1}  # fluid and wall
        assert f["observables/surge_front/value"][0] == pytest.approx(0.05715)


@pytest.mark.parametrize("nranks", [2, 3])
def test_the_file_does_not_depend_on_the_rank_count(straight, tmp_path, nranks):
    dd_sph(tmp_path, nranks)
    with h5py.File(straight / "trajectory.0001.h5", "r") as a, \
            h5py.File(tmp_path / "trajectory.0001.h5", "r") as b:
        for name in ("id", "species", "mass"):
            assert np.array_equal(a[f"particles/all/{name}/value"][:], b[f"particles/all/{name}/value"][:])
        assert np.array_equal(a["particles/all/position/step"][:], b["particles/all/position/step"][:])
        d = a["particles/all/position/value"][:] - b["particles/all/position/value"][:]
        L = a["particles/all/box/edges/value"][0]
        d -= np.round(d / L) * L
        assert np.abs(d).max() < 1e-9


def test_xdmf_points_at_every_frame(straight):
    root = ET.parse(straight / "trajectory.xmf").getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    assert len(grids) == len(frames(straight))
    for g in grids:
        names = {a.get("Name") for a in g.findall("Attribute")}
        assert {"velocity", "id", "species", "mass"} <= names
        for item in g.iter("DataItem"):
            if item.get("Format") == "HDF":
                fname, dset = item.text.split(":")
                with h5py.File(straight / fname, "r") as f:
                    assert list(f[dset].shape) == [int(n) for n in item.get("Dimensions").split()]


@pytest.mark.parametrize("thermostat", [False, True])
def test_restart_onto_another_rank_count_continues_the_run(straight, tmp_path, thermostat):
    extra = ["thermostat.kind=\"bussi\"", "thermostat.temperature=1.0"] if thermostat else []
    if thermostat:  # the thermostat's random stream continues from the checkpoint too
        straight = tmp_path / "straight"
        dd_sph(straight, 1, extra)
    dd_sph(tmp_path, 1, ["run.steps=50", *extra])
    dd_sph(tmp_path, 2, extra, restart=tmp_path / "checkpoint.h5")  # to step 100 on 2 ranks
    assert frames(tmp_path) == frames(straight)  # no gap, no duplicate
    xa, ia, L = last_positions(straight)
    xb, ib, _ = last_positions(tmp_path)
    assert np.array_equal(ia, ib)
    d = xa - xb
    d -= np.round(d / L) * L
    assert np.abs(d).max() < 1e-9
    rows = (tmp_path / "thermo.csv").read_text().splitlines()
    steps = [int(r.split(",")[0]) for r in rows[1:]]
    assert steps == sorted(set(steps))  # appended, no step twice


def test_a_run_killed_at_any_moment_loses_nothing_before_its_checkpoint(straight, tmp_path):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    args = [sys.executable, "-m", "dd_sph", "run", str(JOBS / "lj_melt.toml"),
            "--set", f"output.dir=\"{tmp_path}\""]
    for s in ["system.cells=[8, 5, 5]", "output.every=10", "checkpoint.every=50",
              "run.steps=80000", "run.thermo_every=800"]:
        args += ["--set", s]
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ckpt = tmp_path / "checkpoint.h5"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            if ckpt.exists():
                with h5py.File(ckpt, "r") as f:
                    if f.attrs["step"] >= 150:
                        break
            time.sleep(0.05)
        time.sleep(0.37)  # somewhere between two checkpoints, mid-write or not
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with h5py.File(ckpt, "r") as f:
        at = int(f.attrs["step"])
    readable = [s for _, s in frames_until_damaged(tmp_path)]
    assert readable[: at // 10 + 1] == list(range(0, at + 1, 10))
    # continue on 2 ranks to step 100 past the checkpoint... of the original 100-step job:
    # compare with the straight run only if the checkpoint is before step 100
    dd_sph(tmp_path, 2, [f"run.steps={at + 50}"], restart=ckpt)
    got = [s for _, s in frames(tmp_path)]
    assert got == list(range(0, at + 51, 10))


def frames_until_damaged(folder):
    out = []
    for path in sorted(Path(folder).glob("trajectory.*.h5")):
        try:
            with h5py.File(path, "r") as f:
                out += [(path.name, int(s)) for s in f["particles/all/position/step"][:]]
        except OSError:
            break  # the segment being written at the kill
    return out


@pytest.mark.parametrize("damage, words", [
    ("truncate", "not a readable HDF5 file"),
    ("drop_x", "/particles/x is missing"),
    ("bad_ids", "ids are not 0 .."),
    ("not_ours", "is not a dd_sph checkpoint"),
])
def test_a_damaged_checkpoint_is_refused_with_a_message(straight, tmp_path, damage, words):
    bad = tmp_path / "bad.h5"
    data = (straight / "checkpoint.h5").read_bytes()
    bad.write_bytes(data[: len(data) // 3] if damage == "truncate" else data)
    if damage != "truncate":
        with h5py.File(bad, "r+") as f:
            if damage == "drop_x":
                del f["particles/x"]
            elif damage == "bad_ids":
                f["particles/id"][0] = 7
            else:
                del f.attrs["format"]
    args = ["-m", "dd_sph", "run", JOBS / "lj_melt.toml", "--restart", bad]
    args += [a for s in SMALL_LJ for a in ("--set", s)]
    r = run_python(args, 1, timeout=120)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr


def test_a_failing_run_leaves_an_error_checkpoint_that_a_restart_refuses(tmp_path, capsys):
    from dd_sph import config
    from dd_sph.errors import UserError
    from dd_sph.simulation import Simulation

    cfg = config.load(JOBS / "lj_melt.toml", SMALL_LJ + [f"output.dir=\"{tmp_path}\""])
    sim = Simulation(cfg, out=None)
    sim.run(20)
    sim.p.v[3] = np.inf
    with pytest.raises(UserError):
        sim.run(5)
    assert (tmp_path / "checkpoint_error.h5").exists() and (tmp_path / "checkpoint.h5").exists()
    with pytest.raises(UserError, match="non-finite x of particle"):
        Simulation(cfg, out=None, restart=tmp_path / "checkpoint_error.h5")
    Simulation(cfg, out=None, restart=tmp_path / "checkpoint.h5").run(5)  # the last good one


def test_gathered_output_without_parallel_hdf5_writes_the_same_layout(straight, tmp_path):
    r = dd_sph(tmp_path, 2, DD_SPH_SERIAL_IO="1")
    assert r.stderr.count("WARNING: h5py has no MPI support") == 1
    assert frames(tmp_path) == frames(straight)
    with h5py.File(tmp_path / "trajectory.0000.h5", "r") as f:
        assert np.array_equal(f["particles/all/id/value"][0], np.arange(800))


def test_info_describes_trajectory_and_checkpoint(straight, capsys):
    from dd_sph.cli import main
    assert main(["info", str(straight / "trajectory.0000.h5")]) == 0
    out = capsys.readouterr().out
    assert "6 frames, 800 particles, steps 0..50" in out and "[system]" in out
    assert main(["info", str(straight / "checkpoint.h5")]) == 0
    assert "step 100" in capsys.readouterr().out
    assert main(["info", str(straight / "thermo.csv")]) == 2
