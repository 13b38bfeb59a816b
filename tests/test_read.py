"""Jobs that start from a file (``[system] read``): a LAMMPS data file against LAMMPS'
own step-0 thermo, extended XYZ, a frame of a trajectory against the checkpoint of the
same step, per-type masses and numpy arrays in ``config.from_dict``."""
import re
from pathlib import Path

import numpy as np
import pytest

from dd_sph import config
from dd_sph.errors import ConfigError, UserError
from dd_sph.io import readers
from dd_sph.simulation import Simulation

DATA = Path(__file__).parent / "data"
MELT = DATA / "lj_melt_lammps"
TWO_TYPES = {"pairs": [{"types": [0, 0]}, {"types": [1, 1]}]}


def lammps_thermo(log):
    """The step-0 row of the ``run 0`` in a LAMMPS log: {column: value}."""
    lines = log.read_text().splitlines()
    head = max(k for k, line in enumerate(lines) if line.split()[:1] == ["Step"])
    return dict(zip(lines[head].split(), map(float, lines[head + 1].split())))


def started(system, lj=TWO_TYPES, **tables):
    """The simulation of a job with ``system`` and ``lj``, set up (forces at step 0)."""
    cfg = config.from_dict({"system": system, "lj": lj, **tables})
    sim = Simulation(cfg, out=None)
    sim.setup()
    return sim


# ------------------------------------------------------------------ LAMMPS data files
def test_a_lammps_data_file_gives_lammps_step_0_thermo():
    """in.melt (LAMMPS 22 Jul 2025) wrote melt.data after 50 steps of a two-type melt and
    printed, reading it back, the thermo row of log.lammps: dd_sph reads the same file
    to the same energies, pressure and temperature."""
    ref = lammps_thermo(MELT / "log.lammps")
    t = started({"read": str(MELT / "melt.data")}).observe()
    assert t.natoms == 256
    for ours, theirs in (("epair", "PotEng"), ("ke", "KinEng"), ("etotal", "TotEng"),
                         ("press", "Press"), ("temp", "Temp")):
        assert t.values[ours] == pytest.approx(ref[theirs], rel=1e-9), ours


def test_lammps_ids_in_any_order_are_numbered_in_ascending_id(tmp_path):
    text = (MELT / "melt.data").read_text().splitlines()
    start = text.index("Atoms # atomic") + 2
    atoms = text[start:start + 256]
    rng = np.random.default_rng(1)
    shuffled = [atoms[k] for k in rng.permutation(256)]
    path = tmp_path / "shuffled.data"
    path.write_text("\n".join(text[:start] + shuffled + text[start + 256:]) + "\n")
    a, b = readers.read(MELT / "melt.data"), readers.read(path)
    assert np.array_equal(b.ids, np.arange(1, 257))
    for k in ("x", "v", "types", "mass"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    first = int(np.argmax([line.split()[0] == "1" for line in shuffled]))
    assert b.lines[0] == start + 1 + first  # where id 1 is in the file


def test_masses_come_per_type_from_the_masses_section():
    snap = readers.read(MELT / "melt.data")
    assert set(np.unique(snap.types)) == {0, 1}
    assert np.array_equal(snap.mass, np.where(snap.types == 0, 1.0, 2.0))
    sim = started({"read": str(MELT / "melt.data")})
    every = sim.gather()
    assert np.array_equal(every["mass"], snap.mass)


def test_a_mass_given_beside_the_files_masses_is_refused():
    with pytest.raises(UserError, match="system.mass is given, but .*melt.data gives the masses"):
        started({"read": str(MELT / "melt.data"), "mass": 1.0})


def lammps_file(tmp_path, atoms, velocities=None, masses=True, header=""):
    """A small data file of two types in a 10^3 box."""
    lines = ["title", "", f"{len(atoms)} atoms", "2 atom types", header,
             "0 10 xlo xhi", "0 10 ylo yhi", "0 10 zlo zhi", ""]
    if masses:
        lines += ["Masses", "", "1 1.0", "2 3.0", ""]
    lines += ["Atoms # atomic", ""] + atoms + [""]
    if velocities is not None:
        lines += ["Velocities", ""] + velocities
    path = tmp_path / "small.data"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_positions_are_wrapped_and_the_image_flags_count_the_images(tmp_path):
    path = lammps_file(tmp_path, ["7 1 12.0 1.0 1.0 1 0 0", "3 2 5.0 -1.0 5.0 0 -1 0"],
                       ["3 0.1 0.2 0.3", "7 -1 0 0"])
    sim = started({"read": str(path)}, run={"steps": 0})
    every = sim.gather()
    assert np.allclose(every["x"], [[5.0, 9.0, 5.0], [2.0, 1.0, 1.0]])
    # the file's flags plus the images crossed by wrapping: the unwrapped positions stay
    assert np.array_equal(every["image"], [[0, -2, 0], [2, 0, 0]])
    assert np.array_equal(every["v"], [[0.1, 0.2, 0.3], [-1.0, 0.0, 0.0]])
    assert np.array_equal(every["type"], [1, 0]) and np.array_equal(every["mass"], [3.0, 1.0])


def test_a_file_without_velocities_gets_the_temperature(tmp_path):
    atoms = [f"{k + 1} {1 + k % 2} {1 + 2 * (k % 5)} {1 + 2 * (k // 5 % 5)} {1 + 2 * (k // 25)}"
             for k in range(125)]
    sim = started({"read": str(lammps_file(tmp_path, atoms)), "temperature": 0.7})
    assert sim.observe().temp == pytest.approx(0.7, rel=1e-12)


def test_the_file_decides_the_box_and_the_job_the_periodicity(tmp_path):
    path = lammps_file(tmp_path, ["1 1 1.0 1.0 1.0", "2 1 4.0 1.0 1.0"])
    sim = started({"read": str(path)}, box={"periodic": [False, True, True]})
    assert np.array_equal(sim.box.edges, [10.0, 10.0, 10.0])
    assert sim.box.periodic == (False, True, True)
    with pytest.raises(ConfigError, match="box.edges has no effect: the box comes from "
                                          "system.read"):
        config.from_dict({"system": {"read": str(path)}, "box": {"edges": [5.0, 5.0, 5.0]}})


def test_a_particle_outside_a_non_periodic_box_names_its_line(tmp_path):
    path = lammps_file(tmp_path, ["1 1 1.0 1.0 1.0", "2 1 12.0 1.0 1.0"])
    with pytest.raises(UserError, match=re.escape(f"{path} line 18: the particle at "
                                                  "[12.0, 1.0, 1.0] is outside the box")):
        started({"read": str(path)}, box={"periodic": [False, True, True]})


# ------------------------------------------------------------------ per-type masses, numpy
def test_system_mass_takes_one_mass_per_type():
    lj = {"pairs": [{"types": [0, 0]}, {"types": [1, 1]}]}
    system = {"lattice": "none", "positions": [[1.0, 1.0, 1.0], [4.0, 4.0, 4.0], [7.0, 1.0, 1.0]],
              "types": [1, 0, 1], "mass": [1.5, 4.0], "velocities": [[0.0] * 3] * 3}
    sim = started(system, lj, box={"edges": [9.0, 9.0, 9.0]})
    assert np.array_equal(sim.gather()["mass"], [4.0, 1.5, 4.0])
    with pytest.raises(UserError, match=re.escape("system.mass = [1.5] gives 1 mass but the "
                                                  "particles have types 0..1: give one per type")):
        started({**system, "mass": [1.5]}, lj, box={"edges": [9.0, 9.0, 9.0]})
    with pytest.raises(ConfigError, match=re.escape("system.mass[1] = -4.0: must be > 0")):
        config.from_dict({"system": {**system, "mass": [1.5, -4.0]}, "lj": lj})


def test_numpy_arrays_and_scalars_are_taken_where_lists_and_numbers_are():
    x = np.random.default_rng(3).random((5, 3)) * 8.0
    cfg = config.from_dict({"system": {"lattice": "none", "positions": x,
                                       "types": np.array([0, 1, 0, 1, 1], dtype=np.int32),
                                       "mass": np.array([1.0, 2.0]),
                                       "temperature": np.float32(0.5), "seed": np.int64(9)},
                            "lj": TWO_TYPES, "box": {"edges": np.full(3, 8.0)},
                            "run": {"steps": np.int64(3)}})
    assert cfg.system.positions == tuple(map(tuple, x.tolist()))
    assert cfg.system.types == (0, 1, 0, 1, 1) and cfg.system.mass == (1.0, 2.0)
    assert cfg.run.steps == 3 and type(cfg.run.steps) is int and cfg.system.seed == 9
    assert cfg.box.edges == (8.0, 8.0, 8.0) and config.from_dict(
        {"system": {"lattice": "none", "positions": x.tolist(), "types": [0, 1, 0, 1, 1],
                    "mass": [1.0, 2.0], "temperature": 0.5, "seed": 9},
         "lj": TWO_TYPES, "box": {"edges": [8.0] * 3}, "run": {"steps": 3}}) == cfg
    with pytest.raises(ConfigError, match="run.steps = 2.5: expected an integer"):
        config.from_dict({"system": {}, "run": {"steps": np.float64(2.5)}})


# ------------------------------------------------------------------ extended XYZ
def write_extxyz(path, frames):
    """``frames``: (species names, x, v, masses, lattice edges, pbc) each, as ASE writes them."""
    with open(path, "w") as f:
        for names, x, v, m, edges, pbc in frames:
            lattice = " ".join(repr(float(a)) for a in np.diag(edges).ravel())
            flags = " ".join("T" if p else "F" for p in pbc)
            f.write(f"{len(x)}\nLattice=\"{lattice}\" Properties=species:S:1:pos:R:3:velo:R:3:"
                    f"masses:R:1 pbc=\"{flags}\" energy=-1.5\n")
            for s, xi, vi, mi in zip(names, x, v, m):
                f.write(" ".join([s, *map(repr, map(float, xi)), *map(repr, map(float, vi)),
                                  repr(float(mi))]) + "\n")


def test_an_extended_xyz_file_round_trips(tmp_path):
    rng = np.random.default_rng(5)
    edges = np.array([8.0, 9.0, 10.0])
    x, v = rng.random((20, 3)) * edges, rng.normal(size=(20, 3))
    names = rng.choice(["Kr", "Ar"], 20)
    m = np.where(names == "Ar", 39.948, 83.798)
    path = tmp_path / "two.xyz"
    write_extxyz(path, [(names, x + 1.0, v, m, edges, (True, False, True)),
                        (names, x, v, m, edges, (True, True, False))])
    snap = readers.read(path)  # the last frame
    assert np.array_equal(snap.x, x) and np.array_equal(snap.v, v) and np.array_equal(snap.mass, m)
    assert np.array_equal(snap.types, np.where(names == "Ar", 0, 1))  # the sorted names
    assert np.array_equal(snap.hi - snap.lo, edges) and snap.periodic == (True, True, False)
    first = readers.read(path, frame=-2)
    assert np.array_equal(first.x, x + 1.0) and first.periodic == (True, False, True)
    assert np.array_equal(readers.read(path, frame=0).x, first.x)
    sim = started({"read": str(path)})
    every = sim.gather()
    assert np.array_equal(every["x"], x) and np.array_equal(every["v"], v)
    assert sim.box.periodic == (True, True, False)


def test_integer_species_are_the_types_as_given(tmp_path):
    path = tmp_path / "ints.xyz"
    path.write_text('3\nLattice="5 0 0 0 5 0 0 0 5" Properties=species:S:1:pos:R:3\n'
                    "2 1 1 1\n0 2 2 2\n2 3 3 3\n")
    assert np.array_equal(readers.read(path).types, [2, 0, 2])
    assert readers.read(path).v is None and readers.read(path).periodic == (True, True, True)


# ------------------------------------------------------------------ a frame of a trajectory
NVE = ["system.cells=[6, 4, 4]", "run.thermo_every=0"]


def lj_job(folder, *sets):
    return config.load(Path(__file__).resolve().parents[1] / "jobs" / "lj_melt.toml",
                       [*NVE, f'output.dir="{folder}"', *sets])


def test_a_run_from_its_own_trajectory_frame_is_the_restart_from_its_checkpoint(tmp_path):
    """10 steps with a frame and a checkpoint at step 10; then on to step 20 from the
    checkpoint and from the frame: the same positions, images and velocities, bit for bit,
    at the same step and time."""
    first = tmp_path / "first"
    Simulation(lj_job(first, "run.steps=10", "output.every=10"), out=None).run_job()
    a = Simulation(lj_job(tmp_path / "a", "run.steps=20", "output.every=0"), out=None,
                   restart=first / "checkpoint.h5").run_job()
    segment = first / "trajectory.0000.h5"
    snap = readers.read(segment)
    assert snap.step == 10 and snap.time == pytest.approx(0.05, rel=1e-14)
    b = Simulation(config.from_dict({"system": {"read": str(segment)}, "lj": {},
                                     "neighbor": {"skin": 0.3}, "integrator": {"dt": 0.005},
                                     "run": {"steps": 20, "thermo_every": 0}}),
                   out=None).run_job()
    ga, gb = a.gather(), b.gather()
    for sim, g in ((a, ga), (b, gb)):  # (a's checkpoint at its end wrapped its positions)
        sim.box.wrap(g["x"], g["image"])
    assert a.step == b.step == 20 and a.time == b.time
    for k in ("x", "image", "v", "type", "mass"):
        assert np.array_equal(ga[k], gb[k]), k
    assert a.history[-1].values["etotal"] == b.history[-1].values["etotal"]


def test_a_frame_is_chosen_and_time_independent_elements_are_read(tmp_path):
    import h5py
    Simulation(lj_job(tmp_path, "run.steps=10", "output.every=5"), out=None).run_job()
    segment = tmp_path / "trajectory.0000.h5"
    frames = [readers.read(segment, "h5md", k) for k in (0, 1, 2, -1, -3)]
    assert [s.step for s in frames] == [0, 5, 10, 10, 0]
    assert np.array_equal(frames[0].x, frames[4].x) and not np.array_equal(frames[0].x, frames[1].x)
    fixed = tmp_path / "fixed.h5"
    fixed.write_bytes(segment.read_bytes())
    with h5py.File(fixed, "r+") as f:  # id, species and mass as time-dependent elements
        group = f["particles/all"]
        for name in ("id", "species", "mass"):
            value = group[name][()]
            del group[name]
            element = group.create_group(name)
            element["value"] = np.stack([value[::-1] if name == "id" else value] * 3)
        group["position/value"][1] = group["position/value"][1][::-1]
    snap = readers.read(fixed, frame=1)  # (rows in the order of the frame's ids)
    assert np.array_equal(snap.ids, np.arange(384)) and np.array_equal(snap.x, frames[1].x)
    assert np.array_equal(snap.image, frames[1].image[::-1])
    with pytest.raises(UserError, match=re.escape(f"{segment} holds 3 frames (0 .. 2, or -1 .. -3 "
                                                  "from the end): there is no system.frame = -4")):
        readers.read(segment, frame=-4)


def test_a_checkpoint_is_one_frame_to_start_from(tmp_path):
    sim = Simulation(lj_job(tmp_path, "run.steps=10", "output.every=0"), out=None).run_job()
    snap = readers.read(tmp_path / "checkpoint.h5")
    every = sim.gather()
    assert snap.step == 10 and np.array_equal(snap.x, every["x"]) and np.array_equal(snap.v, every["v"])
    assert snap.periodic == (True, True, True)
    with pytest.raises(UserError, match="holds 1 frame .* no system.frame = 1"):
        readers.read(tmp_path / "checkpoint.h5", frame=1)


# ------------------------------------------------------------------ ranks
def write_lammps_data(path, x, v, types, masses, lo, hi, ids):
    """A LAMMPS data file (atomic) as write_data writes it, atoms in the order given."""
    x, v, types, lo, hi, ids = (np.asarray(a).tolist() for a in (x, v, types, lo, hi, ids))
    lines = ["made for a test", "", f"{len(x)} atoms", f"{len(masses)} atom types", ""]
    lines += [f"{a!r} {b!r} {d}lo {d}hi" for a, b, d in zip(lo, hi, "xyz")]
    lines += ["", "Masses", ""] + [f"{t + 1} {m!r}" for t, m in enumerate(masses)]
    lines += ["", "Atoms # atomic", ""]
    lines += [f"{i} {t + 1} {a!r} {b!r} {c!r} 0 0 0" for i, t, (a, b, c) in zip(ids, types, x)]
    lines += ["", "Velocities", ""] + [f"{i} {a!r} {b!r} {c!r}" for i, (a, b, c) in zip(ids, v)]
    path.write_text("\n".join(lines) + "\n")


def test_one_two_and_three_ranks_run_a_read_file_alike(tmp_path):
    import json
    from dd_sph import setups
    from mpirun import run_parallel
    x, a = setups.lattice("fcc", 0.8442, (6, 4, 4))
    rng = np.random.default_rng(11)
    x = x + rng.normal(scale=0.02, size=x.shape)
    n = len(x)
    ids = rng.permutation(np.arange(1, n + 1) * 3)  # any ids, in any order
    types = rng.integers(0, 2, n)
    write_lammps_data(tmp_path / "melt.data", x, rng.normal(size=(n, 3)), types, [1.0, 2.5],
                      np.zeros(3), np.array([6, 4, 4]) * a, ids)
    job = tmp_path / "job.json"
    job.write_text(json.dumps({"system": {"read": str(tmp_path / "melt.data")}, "lj": TWO_TYPES,
                               "run": {"thermo_every": 0}}))
    results = []
    for nranks in (1, 2, 3):
        out = tmp_path / f"out{nranks}.npz"
        r = run_parallel("run_and_dump.py", [job, out, 20], nranks)
        assert r.returncode == 0, r.stderr
        results.append(np.load(out))
    assert results[2]["grid"].tolist() == [3, 1, 1]
    for other in results[1:]:
        assert np.array_equal(other["id"], results[0]["id"])
        assert np.allclose(other["x"], results[0]["x"], rtol=0, atol=1e-10)
        assert np.allclose(other["v"], results[0]["v"], rtol=0, atol=1e-10)


def test_a_job_that_reads_a_file_writes_back_to_the_same_job():
    import tomllib
    for system in ({"read": str(MELT / "melt.data")},
                   {"read": "a.xyz", "frame": 2, "mass": [1.0, 2.0]},
                   {"read": "b.h5", "format": "h5md", "frame": 0}):
        cfg = config.from_dict({"system": system, "lj": TWO_TYPES})
        assert config.from_dict(tomllib.loads(config.to_toml(cfg))) == cfg


# ------------------------------------------------------------------ grains
def grains_job(folder, grains, steps, **tables):
    """Elastic Hooke grains falling onto the floor of a box periodic in x and y: without a
    dashpot the contacts do not feel the predicted velocities, which a frame does not hold."""
    return config.from_dict({
        "granular": {"model": "hooke", "stiffness": 1000.0, "gravity": [0.0, 0.0, -9.81]},
        "grains": grains, "box": {"edges": [0.02, 0.02, 0.04], "periodic": [True, True, False]},
        "integrator": {"dt": 2e-5}, "output": {"dir": str(folder), "every": 0},
        "run": {"steps": steps, "thermo_every": 0}, **tables})


BLOCK = {"radius": [0.0008, 0.0012], "seed": 7,
         "blocks": [{"lo": [0.0, 0.0, 0.0], "hi": [0.02, 0.02, 0.02]}]}


def test_a_granular_run_from_its_own_frame_is_the_restart_from_its_checkpoint(tmp_path):
    """500 steps with a frame and a checkpoint at the end; then on to step 1000 from the
    checkpoint and from the frame (grains.read): the same positions, images, velocities
    and radii, bit for bit, at the same step and time."""
    first = tmp_path / "first"
    made = Simulation(grains_job(first, BLOCK, 500, output={"dir": str(first), "every": 500}),
                      out=None).run_job()
    row = made.history[-1].values
    assert row["contacts"] + row["wall_contacts"] > 0  # (the lowest grains have landed)
    a = Simulation(grains_job(tmp_path / "a", BLOCK, 1000), out=None,
                   restart=first / "checkpoint.h5").run_job()
    segment = first / "trajectory.0000.h5"
    b = Simulation(grains_job(tmp_path / "b", {"read": str(segment)}, 1000), out=None).run_job()
    c = Simulation(grains_job(tmp_path / "c", {"read": str(first / "checkpoint.h5")}, 1000),
                   out=None).run_job()
    ga, gb, gc = a.gather(), b.gather(), c.gather()
    for sim, g in ((a, ga), (b, gb), (c, gc)):
        sim.box.wrap(g["x"], g["image"])
    assert a.step == b.step == c.step == 1000 and a.time == b.time == c.time
    for k in ("x", "image", "v", "radius", "mass"):
        assert np.array_equal(ga[k], gb[k]), k
        assert np.array_equal(ga[k], gc[k]), k


def test_grains_read_from_an_ovito_extended_xyz_file_keep_its_radii(tmp_path):
    path = tmp_path / "grains.xyz"
    path.write_text('2\nLattice="0.02 0 0 0 0.02 0 0 0 0.04" Origin="0 0 0" '
                    'Properties=pos:R:3:Radius:R:1:velo:R:3 pbc="T T F"\n'
                    "0.005 0.005 0.005 0.001 0 0 -0.5\n0.015 0.015 0.01 0.0015 0.1 0 0\n")
    sim = Simulation(grains_job(tmp_path, {"read": str(path)}, 0), out=None)
    every = sim.gather()
    assert np.array_equal(every["radius"], [0.001, 0.0015])
    assert np.array_equal(every["v"], [[0, 0, -0.5], [0.1, 0, 0]])
    assert sim.model.cutoff == 0.003
    import tomllib
    cfg = grains_job(tmp_path, {"read": str(path), "frame": 0}, 0)
    assert config.from_dict(tomllib.loads(config.to_toml(cfg))) == cfg
