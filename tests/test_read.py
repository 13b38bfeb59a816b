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


def test_image_flags_are_ignored_and_positions_wrapped(tmp_path):
    path = lammps_file(tmp_path, ["7 1 12.0 1.0 1.0 1 0 0", "3 2 5.0 -1.0 5.0 0 -1 0"],
                       ["3 0.1 0.2 0.3", "7 -1 0 0"])
    sim = started({"read": str(path)}, run={"steps": 0})
    every = sim.gather()
    assert np.allclose(every["x"], [[5.0, 9.0, 5.0], [2.0, 1.0, 1.0]])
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
