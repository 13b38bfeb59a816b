"""H5MD trajectory, XDMF, checkpoints and restarts (also after kill -9, onto other rank counts)."""
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

from mpirun import SCRIPTS, run_python

JOBS = Path(__file__).resolve().parents[1] / "jobs"
SMALL_LJ = ["system.cells=[8, 5, 5]", "output.every=20", "checkpoint.every=100",
            "run.steps=200", "run.thermo_every=50"]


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
    """(segment, step) of every frame in every segment, in order."""
    out = []
    for path in sorted(Path(folder).glob("trajectory.*.h5")):
        with h5py.File(path, "r") as f:
            out += [(path.name, int(s)) for s in f["particles/all/position/step"][:]]
    return out


def frames_until_damaged(folder):
    out = []
    for path in sorted(Path(folder).glob("trajectory.*.h5")):
        try:
            with h5py.File(path, "r") as f:
                out += [(path.name, int(s)) for s in f["particles/all/position/step"][:]]
        except OSError:
            break  # the segment being written at the kill
    return out


def final_state(folder):
    """x, v (rows by id) and box edges of the last checkpoint."""
    with h5py.File(Path(folder) / "checkpoint.h5", "r") as f:
        assert np.array_equal(f["particles/id"][:], np.arange(len(f["particles/id"])))
        return f["particles/x"][:], f["particles/v"][:], f.attrs["box_hi"] - f.attrs["box_lo"]


def min_image(d, L):
    return d - np.round(d / L) * L


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    folder = tmp_path_factory.mktemp("straight")
    dd_sph(folder, 1)
    return folder


def test_h5md_step_and_time_are_the_positions_and_the_author_is_the_users(straight):
    """The box's and every particle element's step and time are hard links to the
    position's (H5MD 1.1: elements of the same frames may share them); the author is the
    login name; reduced LJ units declare no units module."""
    import getpass
    with h5py.File(straight / "trajectory.0000.h5", "r") as f:
        clock = f["particles/all/position"]
        for name in ("box/edges", "box/offset", "velocity", "image", "rank"):
            for ds in ("step", "time"):
                assert f[f"particles/all/{name}/{ds}"] == clock[ds], (name, ds)
        assert list(clock["step"]) == [0, 20, 40, 60, 80, 100]  # (a checkpoint ends the segment)
        assert f["h5md/author"].attrs["name"] == getpass.getuser()
        assert "modules" not in f["h5md"]


def test_an_si_trajectory_declares_the_units_module_and_its_author(tmp_path):
    sets = ["run.time=0.0", "run.steps=4", "output.every=2", "checkpoint.every=0",
            "output.author=\"A. Adami\""]
    dd_sph(tmp_path, 2, sets, job="hydrostatic_tank.toml")
    with h5py.File(tmp_path / "trajectory.0000.h5", "r") as f:
        assert list(f["h5md/modules/units"].attrs["version"]) == [1, 0]
        assert f["h5md/author"].attrs["name"] == "A. Adami"
        assert f["particles/all/position/value"].attrs["unit"] == "m"
        assert f["particles/all/box/edges/time"].attrs["unit"] == "s"
        assert list(f["particles/all/density/step"]) == [0, 2, 4]


def test_h5md_layout(straight):
    with h5py.File(straight / "trajectory.0000.h5", "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "dd_sph" and "name" in f["h5md/author"].attrs
        box = f["particles/all/box"]
        assert box.attrs["dimension"] == 3 and list(box.attrs["boundary"]) == ["periodic"] * 3
        assert box["edges/value"].shape[1:] == (3,) and set(box["edges"]) == {"step", "time", "value"}
        for name in ("position", "velocity", "image"):
            g = f[f"particles/all/{name}"]
            assert set(g) == {"step", "time", "value"} and g["value"].shape[1] == 800
            assert g["value"].chunks is not None and g["value"].maxshape[0] is None
            assert "unit" not in g["value"].attrs  # reduced LJ units have none
        for name in ("id", "species", "mass"):  # time-independent: one dataset, once
            ds = f[f"particles/all/{name}"]
            assert isinstance(ds, h5py.Dataset) and ds.shape == (800,) and "unit" not in ds.attrs
        assert f["particles/all/image/value"].dtype == np.int32
        assert np.array_equal(f["particles/all/id"][:], np.arange(800))  # rows by id
        for name in ("kinetic_energy", "potential_energy", "total_energy", "temperature", "pressure"):
            assert f[f"observables/{name}/value"].shape == f["particles/all/position/step"].shape
        assert "[system]" in f["parameters/config"][()].decode()
    assert frames(straight) == ([("trajectory.0000.h5", s) for s in range(0, 101, 20)]
                                + [("trajectory.0001.h5", s) for s in range(120, 201, 20)])


LAST_FRAME_CASES = {  # job, its settings, extra environment
    "lj": ("lj_melt.toml", [*SMALL_LJ, "run.steps=30"], {}),
    "lj-gathered": ("lj_melt.toml", [*SMALL_LJ, "run.steps=30"], {"DD_SPH_SERIAL_IO": "1"}),
    "sph": ("dam_break.toml", ["fluid.dx=0.0028575", "run.time=0.0", "run.steps=30",
                               "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
                               "box.edges=[0.28575, 0.142875, 0.0142875]", "output.every=10",
                               "checkpoint.every=0"], {}),
}


@pytest.mark.parametrize("case, nranks", [("lj", 1), ("lj", 2), ("lj", 3), ("lj-gathered", 2),
                                          ("sph", 3)])
def test_the_last_frame_holds_the_state_it_was_written_from(tmp_path, case, nranks):
    """Row k of every field is particle k: the file against the run's own state gathered
    by id (``gather_by_id``, not the all-to-all that arranges parallel frames), with
    parallel HDF5 and gathered on rank 0, for LJ and for SPH's density and pressure."""
    job, sets, env = LAST_FRAME_CASES[case]
    args = [SCRIPTS / "frame_and_state.py", JOBS / job, tmp_path / "state.npz",
            f"output.dir=\"{tmp_path}\"", *sets]
    r = run_python(args, nranks, timeout=180, **env)
    assert r.returncode == 0, r.stderr[-3000:]
    state = np.load(tmp_path / "state.npz")
    with h5py.File(sorted(tmp_path.glob("trajectory.*.h5"))[-1], "r") as f:
        p = f["particles/all"]
        assert p["position/step"][-1] == 30
        for name, field in (("id", "id"), ("species", "type"), ("mass", "mass")):
            assert np.array_equal(p[name][:], state[field]), name
        assert np.array_equal(p["velocity/value"][-1], state["v"])
        if case == "sph":  # (summed again by the final checkpoint's rebuild: round-off)
            for name, field in (("density", "rho"), ("pressure", "p")):
                assert np.allclose(p[f"{name}/value"][-1], state[field], rtol=1e-12,
                                   atol=1e-9), name
        # (the checkpoint after the last frame wraps the positions into the box, counting
        # the images crossed: the unwrapped positions are the same)
        edges = p["box/edges/value"][-1]
        d = min_image(p["position/value"][-1] - state["x"], edges)
        assert np.abs(d).max() < 1e-12
        unwrapped = p["position/value"][-1] + p["image/value"][-1] * edges
        assert np.abs(unwrapped - (state["x"] + state["image"] * edges)).max() < 1e-9


def test_sph_trajectory_has_si_units_and_law_fields(tmp_path):
    extra = ["fluid.dx=0.0028575", "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
             "box.edges=[0.28575, 0.142875, 0.0142875]", "run.time=0.003", "output.every=20"]
    dd_sph(tmp_path, 2, extra, job="dam_break.toml")
    with h5py.File(tmp_path / "trajectory.0000.h5", "r") as f:
        p = f["particles/all"]
        assert p["position/value"].attrs["unit"] == "m" and p["pressure/value"].attrs["unit"] == "Pa"
        assert p["density/value"].attrs["unit"] == "kg m-3" and p["position/time"].attrs["unit"] == "s"
        assert list(p["box"].attrs["boundary"]) == ["none", "none", "periodic"]
        assert set(np.unique(p["species"][:])) == {0, 1}  # fluid and wall
        assert p["mass"].attrs["unit"] == "kg"
        assert f["observables/surge_front/value"][0] == pytest.approx(0.05715)
        # the largest density in kg m-3 (the thermo row prints it over rho0)
        assert f["observables/density_max"]["value"].attrs["unit"] == "kg m-3"
        assert f["observables/density_max/value"][0] == pytest.approx(1000.0, rel=0.05)
        for name in ("kinetic_energy", "potential_energy", "total_energy", "pressure"):
            assert name in f["observables"]
        assert p["position/time"][-1] == pytest.approx(0.003, rel=1e-12)  # lands on run.time


@pytest.mark.parametrize("nranks", [2, 3])
def test_the_file_does_not_depend_on_the_rank_count(straight, tmp_path, nranks):
    dd_sph(tmp_path, nranks)
    for seg in ("trajectory.0000.h5", "trajectory.0001.h5"):
        with h5py.File(straight / seg, "r") as a, h5py.File(tmp_path / seg, "r") as b:
            names = []  # (every link: the hard-linked step and time under each name)
            a.visit_links(lambda n: names.append(n) if isinstance(a[n], h5py.Dataset) else None)
            assert len(names) > 30
            for name in names:
                x, y = a[name][()], b[name][()]
                if name.endswith(("position/value", "velocity/value")):
                    d = x - y
                    if "position" in name:
                        d = min_image(d, a["particles/all/box/edges/value"][0])
                    assert np.abs(d).max() < 1e-9, name
                elif name.startswith("observables") and name.endswith("value"):
                    assert np.allclose(x, y, rtol=1e-10, atol=1e-12), name
                elif name == "particles/all/rank/value":  # the owner: the one thing that differs
                    assert not x.any() and np.unique(y).tolist() == list(range(nranks))
                elif name == "parameters/config":  # the same job, but for its output folder
                    strip = lambda t: [ln for ln in t.decode().splitlines() if not ln.startswith("dir =")]
                    assert strip(x) == strip(y)
                else:  # ids, species, masses, steps, times, box, parameters: exactly
                    assert np.array_equal(x, y), name


def test_xdmf_points_at_every_frame(straight):
    root = ET.parse(straight / "trajectory.xmf").getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    listed = frames(straight)
    assert len(grids) == len(listed)
    per_segment = {}
    for g, (seg, step) in zip(grids, listed):
        assert float(g.find("Time").get("Value")) == pytest.approx(step * 0.005)
        names = {a.get("Name") for a in g.findall("Attribute")}
        assert {"velocity", "image", "id", "species", "mass"} <= names
        k = per_segment.setdefault(seg, 0)
        per_segment[seg] += 1
        slabs = [d for d in g.iter("DataItem") if d.get("ItemType") == "HyperSlab"]
        assert len(slabs) == 4  # position, velocity, image, rank
        for a in g.findall("Attribute"):  # the time-independent ones: the dataset whole
            if a.get("Name") in ("id", "species", "mass"):
                data = a.find("DataItem")
                assert data.get("ItemType") is None and data.text == f"{seg}:/particles/all/{a.get('Name')}"
        for slab in slabs:
            select, data = list(slab)
            assert int(select.text.split()[0]) == k  # the hyperslab picks this grid's frame
            fname, dset = data.text.split(":")
            assert fname == seg
            with h5py.File(straight / fname, "r") as f:
                assert list(f[dset].shape) == [int(n) for n in data.get("Dimensions").split()]
                assert f[dset].shape[1:] == tuple(int(n) for n in slab.get("Dimensions").split())


def test_restart_is_bit_for_bit_on_the_same_rank_count(straight, tmp_path):
    dd_sph(tmp_path, 1, ["run.steps=100"])
    dd_sph(tmp_path, 1, restart=tmp_path / "checkpoint.h5")  # on to step 200
    assert frames(tmp_path) == frames(straight)  # no gap, no duplicate
    xa, va, _ = final_state(straight)
    xb, vb, _ = final_state(tmp_path)
    assert np.array_equal(xa, xb) and np.array_equal(va, vb)
    assert ((tmp_path / "thermo.csv").read_text().splitlines()
            == (straight / "thermo.csv").read_text().splitlines())


@pytest.mark.parametrize("thermostat", [False, True])
def test_restart_onto_another_rank_count_continues_the_run(straight, tmp_path, thermostat):
    extra = ["thermostat.kind=\"bussi\"", "thermostat.temperature=1.0"] if thermostat else []
    if thermostat:  # the thermostat's random stream continues from the checkpoint too
        straight = tmp_path / "straight"
        dd_sph(straight, 1, extra)
    dd_sph(tmp_path, 1, ["run.steps=100", *extra])
    dd_sph(tmp_path, 2, extra, restart=tmp_path / "checkpoint.h5")  # to step 200 on 2 ranks
    assert frames(tmp_path) == frames(straight)
    xa, va, L = final_state(straight)
    xb, vb, _ = final_state(tmp_path)
    assert np.abs(min_image(xa - xb, L)).max() < 1e-9 and np.abs(va - vb).max() < 1e-9


@pytest.mark.parametrize("when, at", [("frame", 140), ("checkpoint", 200)])
def test_a_two_rank_run_killed_ends_as_if_never_killed(straight, tmp_path, when, at):
    """Killed (SIGKILL, the whole job) just after the frame of step 140, in the middle of a
    segment, or just before the checkpoint of step 200 is renamed into place: the restart
    from the last complete checkpoint (step 100 either way) ends as the run that was never
    killed, every frame once, the thermo rows not doubled."""
    crash = tmp_path / "crash"
    args = [SCRIPTS / "killed_at.py", when, at, JOBS / "lj_melt.toml", "--quiet",
            "--set", f"output.dir=\"{crash}\""]
    args += [a for s in SMALL_LJ for a in ("--set", s)]
    r = run_python(args, 2, timeout=240)
    assert r.returncode != 0  # killed
    with h5py.File(crash / "checkpoint.h5", "r") as f:
        assert int(f.attrs["step"]) == 100
    steps = [s for _, s in frames_until_damaged(crash)]
    assert steps[:6] == list(range(0, 101, 20))  # nothing before the checkpoint lost
    dd_sph(crash, 2, restart=crash / "checkpoint.h5")
    assert frames(crash) == frames(straight)  # every frame exactly once
    xa, va, L = final_state(straight)
    xb, vb, _ = final_state(crash)
    assert np.abs(min_image(xa - xb, L)).max() < 1e-9 and np.abs(va - vb).max() < 1e-9
    rows = [r.split(",")[0] for r in (crash / "thermo.csv").read_text().splitlines()[1:]]
    assert rows == [str(s) for s in range(0, 201, 50)]  # rows past the checkpoint not doubled


@pytest.mark.parametrize("damage, words", [
    ("truncate", "not a readable HDF5 file"),
    ("text", "not a readable HDF5 file"),
    ("directory", "is a directory"),
    ("drop_x", "/particles/x is missing"),
    ("bad_ids", "ids are not 0 .."),
    ("bad_type", "holds particle types 0..5 but lj.pairs only covers types 0..0"),
    ("not_ours", "is not a dd_sph checkpoint"),
])
def test_a_damaged_checkpoint_is_refused_with_a_message(straight, tmp_path, damage, words):
    bad = tmp_path / "bad.h5"
    data = (straight / "checkpoint.h5").read_bytes()
    bad.write_bytes(data[: len(data) // 3] if damage == "truncate" else data)
    if damage == "text":
        bad.write_text("step,time\n1,2\n")
    elif damage == "directory":
        bad = tmp_path
    elif damage != "truncate":
        with h5py.File(bad, "r+") as f:
            if damage == "drop_x":
                del f["particles/x"]
            elif damage == "bad_ids":
                f["particles/id"][0] = 7
            elif damage == "bad_type":
                f["particles/type"][3] = 5
            else:
                del f.attrs["format"]
    args = ["-m", "dd_sph", "run", JOBS / "lj_melt.toml", "--restart", bad]
    args += [a for s in SMALL_LJ for a in ("--set", s)]
    r = run_python(args, 1, timeout=120)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("other, words", [
    (["system.density=0.5"], "was written for the box"),
    (["system.cells=[8, 5, 6]"], "holds 800 particles but this job makes 960"),
    (["box.periodic=[false, true, true]"], "was written for the box"),
])
def test_a_checkpoint_of_another_job_is_refused(straight, other, words):
    args = ["-m", "dd_sph", "run", JOBS / "lj_melt.toml", "--restart", straight / "checkpoint.h5"]
    args += [a for s in [*SMALL_LJ, *other] for a in ("--set", s)]
    r = run_python(args, 2, timeout=120)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr


def test_an_unusable_output_folder_stops_every_rank(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    args = ["-m", "dd_sph", "run", JOBS / "lj_melt.toml", "--set", f"output.dir=\"{blocker}/out\""]
    args += [a for s in SMALL_LJ for a in ("--set", s)]
    r = run_python(args, 2, timeout=60)
    assert r.returncode == 2 and f"cannot write {blocker}/out: Not a directory" in r.stderr


def test_a_failing_run_leaves_an_error_checkpoint_that_a_restart_refuses(tmp_path):
    from dd_sph import config
    from dd_sph.errors import UserError
    from dd_sph.simulation import Simulation

    cfg = config.load(JOBS / "lj_melt.toml", SMALL_LJ + [f"output.dir=\"{tmp_path}\""])
    sim = Simulation(cfg, out=None)
    sim.run(100)
    sim.p.v[3] = np.inf
    with pytest.raises(UserError):
        sim.run(5)
    assert (tmp_path / "checkpoint_error.h5").exists() and (tmp_path / "checkpoint.h5").exists()
    assert [s for _, s in frames(tmp_path)] == list(range(0, 101, 20))  # segments closed
    with pytest.raises(UserError, match="non-finite x of particle"):
        Simulation(cfg, out=None, restart=tmp_path / "checkpoint_error.h5")
    Simulation(cfg, out=None, restart=tmp_path / "checkpoint.h5").run(5)  # the last good one


def test_gathered_output_without_parallel_hdf5_writes_the_same_layout(straight, tmp_path):
    r = dd_sph(tmp_path, 2, DD_SPH_SERIAL_IO="1")
    assert r.stderr.count("WARNING: h5py has no MPI support") == 1
    assert frames(tmp_path) == frames(straight)
    with h5py.File(tmp_path / "trajectory.0000.h5", "r") as f:
        assert np.array_equal(f["particles/all/id"][:], np.arange(800))


def test_info_describes_trajectory_and_checkpoint(straight, tmp_path, capsys):
    from dd_sph.cli import main
    assert main(["info", str(straight / "trajectory.0000.h5")]) == 0
    out = capsys.readouterr().out
    assert "6 frames, 800 particles, steps 0..100" in out and "[system]" in out
    assert main(["info", str(straight / "checkpoint.h5")]) == 0
    assert "step 200" in capsys.readouterr().out
    assert main(["info", str(straight / "thermo.csv")]) == 2
    partial = tmp_path / "partial.h5"
    with h5py.File(partial, "w") as f:
        f.create_group("h5md")
        f.create_group("particles/all/position")
    assert main(["info", str(partial)]) == 2
    assert "incomplete" in capsys.readouterr().err
