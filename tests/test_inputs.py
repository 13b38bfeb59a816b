"""Every class of bad input stops before step 0 with a message naming the problem, exit 2."""
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dd_sph.cli import main

GOOD = """
[system]
lattice = "fcc"
density = 0.8442
cells = [4, 4, 4]
temperature = 1.0
[lj]
[[lj.pairs]]
types = [0, 0]
cutoff = 2.5
[run]
steps = 5
thermo_every = 5
"""

EXPLICIT = """
[system]
lattice = "none"
positions = [[1.0, 1.0, 1.0]]
[lj]
[[lj.pairs]]
types = [0, 0]
cutoff = 2.5
[run]
steps = 5
thermo_every = 5
"""


def job(tmp_path, text):
    path = tmp_path / "job.toml"
    path.write_text(textwrap.dedent(text))
    return str(path)


def run_cli(capsys, argv):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_good_job_runs(tmp_path, capsys):
    code, out, err = run_cli(capsys, ["run", job(tmp_path, GOOD)])
    assert code == 0, err
    assert "Step" in out and "Loop time" in out


@pytest.mark.parametrize("text, override, words", [
    (GOOD.replace("density", "densty"), [], ["unknown key 'system.densty'", "did you mean 'density'"]),
    (GOOD, ["system.cells=[4, 4]"], ["system.cells", "list of 3 values"]),
    (GOOD, ["system.density=\"high\""], ["system.density", "expected a number"]),
    (GOOD, ["run.steps=2.5"], ["run.steps", "expected an integer"]),
    (GOOD, ["system.density=-0.8"], ["system.density = -0.8", "must be > 0"]),
    (GOOD, ["neighbor.cell_list=\"octree\""], ["neighbor.cell_list = 'octree'", "'sorted', 'linked'"]),
    (GOOD, ["lj.pairs=[{types=[0, 0], cutoff=4.0}]"],
     ["cutoff + skin", "4.3", "more than half the periodic box", "along x"]),
    (GOOD, ["box.edges=[5.0, 5.0, 5.0]"], ["system.cells = [4, 4, 4]", "more than fits", "box.edges"]),
    (EXPLICIT, ["system.positions=[[1.0, 1.0, 1.0], [12.0, 1.0, 1.0]]", "box.edges=[10.0, 10.0, 10.0]"],
     ["particle 1", "[12.0, 1.0, 1.0]", "outside the box"]),
    (EXPLICIT, [], ["box.edges is missing"]),
    (GOOD, ["lj.pairs=[{types=[0, 1]}]"], ["no entry for types = [0, 0]"]),
    (GOOD, ["runn.steps=3"], ["unknown key 'runn'", "did you mean 'run'"]),
    (GOOD, ["balance.mode=\"counts\""], ["balance.mode = 'counts'", "'off', 'count', 'pairs', 'time'"]),
    (GOOD, ["balance.threshold=0.9"], ["balance.threshold = 0.9", "must be >= 1"]),
    (GOOD, ["balance.every=-2"], ["balance.every = -2", "must be >= 0"]),
    (GOOD, ["balance.treshold=1.2"], ["unknown key 'balance.treshold'", "did you mean 'threshold'"]),
    (GOOD, ["steps"], ["expected section.key=value"]),
    (GOOD, ["system.velocities=[[1.0, 0.0, 0.0]]"],
     ["system.velocities has no effect", "system.lattice = 'fcc'", "system.lattice = \"none\""]),
    (GOOD, ["system.seed=-1"], ["system.seed = -1", "0 .. 2^63 - 1"]),
    (GOOD, ["thermostat.seed=-5"], ["thermostat.seed = -5"]),
    (GOOD, ["integrator.dt=inf"], ["integrator.dt = inf", "finite"]),
    (GOOD, ["system.temperature=nan"], ["system.temperature = nan", "finite"]),
    (GOOD, ["lj.pairs[0].cutoff=-1.0"], ["lj.pairs[0].cutoff = -1.0", "must be > 0"]),
    (GOOD, ["lj.pairs[3].cutoff=2.0"], ["pairs has 1 entries, no [3]"]),
    (GOOD, ["lj.pairs=[{types=[0, 0]}, {types=[0, 0]}]"], ["already given"]),
    ("[system\n", [], ["not valid TOML"]),
])
def test_bad_input_is_refused_with_a_message(tmp_path, capsys, text, override, words):
    argv = ["run", job(tmp_path, text)] + [a for o in override for a in ("--set", o)]
    code, out, err = run_cli(capsys, argv)
    assert code == 2
    assert "Step" not in out  # stopped before step 0
    for w in words:
        assert w in err, err


def test_missing_job_file(capsys):
    code, _, err = run_cli(capsys, ["run", "no/such/job.toml"])
    assert code == 2 and "does not exist" in err


def test_override_reaches_into_arrays_of_tables(tmp_path, capsys):
    code, out, err = run_cli(capsys, ["run", job(tmp_path, GOOD), "--set", "lj.pairs[0].cutoff=1.5",
                                      "--set", "run.steps=1"])
    assert code == 0, err
    from dd_sph import config
    cfg = config.load(job(tmp_path, GOOD), ["lj.pairs[0].cutoff=1.5"])
    assert cfg.lj.pairs[0].cutoff == 1.5


def test_a_very_long_thermostat_time_is_harmless(tmp_path, capsys):
    code, out, err = run_cli(capsys, ["run", job(tmp_path, GOOD), "--set", "thermostat.kind=\"bussi\"",
                                      "--set", "thermostat.tau=1e300"])
    assert code == 0, err


def test_threads_option_on_the_command_line(tmp_path, capsys):
    code, out, _ = run_cli(capsys, ["run", job(tmp_path, GOOD), "--threads", "1"])
    assert code == 0 and "1 procs x 1 threads" in out


def test_override_changes_the_run(tmp_path, capsys):
    code, out, _ = run_cli(capsys, ["run", job(tmp_path, GOOD), "--set", "run.steps=3",
                                    "--set", "run.thermo_every=1"])
    assert code == 0
    assert "for 3 steps" in out


def test_overlapping_particles_stop_at_step_0_with_the_force(tmp_path, capsys):
    argv = ["run", job(tmp_path, EXPLICIT),
            "--set", "system.positions=[[2.0, 2.0, 2.0], [5.0, 5.0, 5.0], [2.0, 2.0, 2.0]]",
            "--set", "box.edges=[8.0, 8.0, 8.0]"]
    code, out, err = run_cli(capsys, argv)
    assert code == 2
    assert "non-finite force on particle 0 at step 0" in err
    assert "Step" not in out


def test_a_blow_up_during_the_run_names_particle_and_step():
    from conftest import make_config
    from dd_sph.errors import UserError
    from dd_sph.simulation import Simulation

    sim = Simulation(make_config(system={"cells": [4, 4, 4]}), out=None)
    sim.run(3)
    sim.p.v[5] = np.nan  # as if a force had overflowed
    with pytest.raises(UserError, match=f"non-finite position of particle {sim.p.id[5]} at step 4"):
        sim.run(1)


def test_particle_leaving_a_wall_is_named(tmp_path, capsys):
    argv = ["run", job(tmp_path, EXPLICIT),
            "--set", "system.positions=[[1.0, 4.0, 4.0], [6.0, 4.0, 4.0]]",
            "--set", "system.velocities=[[0.0, 0.0, 0.0], [40.0, 0.0, 0.0]]",
            "--set", "box.edges=[8.0, 8.0, 8.0]", "--set", "box.periodic=[false, true, true]",
            "--set", "run.steps=50"]
    code, out, err = run_cli(capsys, argv)
    assert code == 2
    assert "particle 1 left the non-periodic box through x+" in err


def test_command_line_exit_status_and_no_traceback(tmp_path):
    bad = job(tmp_path, GOOD.replace("density", "densty"))
    script = str(Path(sys.executable).parent / "dd-sph")
    for cmd in ([sys.executable, "-m", "dd_sph", "run", bad], [script, "run", bad]):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2
        assert "Traceback" not in r.stderr
        assert "unknown key 'system.densty'" in r.stderr


TANK = str(Path(__file__).resolve().parents[1] / "jobs" / "hydrostatic_tank.toml")


@pytest.mark.parametrize("override, words", [
    (["walls.layers=1"], ["walls.layers = 1", "thinner than the support", "at least 2 layers"]),
    (["walls.layers=-1"], ["walls.layers = -1: must be >= 0"]),
    (["walls.layers=0"], ["walls.layers = 0 makes no wall layers: the walls must then come from a file"]),
    (["walls.open=[\"top\"]"], ["walls.open = 'top'", "'y+'"]),
    (["box.edges=[0.205, 0.3, 0.05]"], ["box.edges[0] = 0.205", "not a whole number of fluid.dx"]),
    (["output.dir=\"\""], ["output.every = 500 but output.dir is empty"]),
    (["output.dir=\"\"", "output.every=0", "checkpoint.every=10"], ["checkpoint.every = 10 but output.dir"]),
    (["thermostat.kind=\"bussi\""], ["SPH runs have no thermostat"]),
    (["lj.shift=true"], ["both [lj] and [sph]"]),
    (["system.density=1.0"], ["[system] is for MD jobs"]),
    (["fluid.blocks=[]"], ["fluid.blocks is empty"]),
    (["fluid.blocks=[{lo=[0.0, 0.0, 0.0], hi=[0.005, 0.2, 0.05]}]"], ["fluid.blocks[0]", "at least fluid.dx"]),
    (["sph.h_over_dx=0.5"], ["sph.h_over_dx = 0.5", "must be > 1"]),
    (["sph.h_over_dx=1.0"], ["sph.h_over_dx = 1.0", "must be > 1"]),
    (["sph.eos=\"ideal\""], ["sph.eos = 'ideal'", "'linear', 'tait'"]),
    (["sph.pressure=\"mean\""], ["sph.pressure = 'mean'", "'monaghan', 'muller'"]),
    (["sph.k=-1.0"], ["sph.k = -1.0: must be > 0"]),
    (["sph.background_pressure=-1.0"], ["sph.background_pressure = -1.0: must be >= 0"]),
    (["tank.depth=-0.2"], ["tank.depth = -0.2: must be >= 0"]),
    (["fluid.hydrostatic=true"], ["fluid.hydrostatic", "has no effect: sph.density = \"summation\""]),
    (["sph.cfl=0.0"], ["sph.cfl = 0.0: must be > 0"]),
    (["dam_break.column_width=-0.05"], ["dam_break.column_width = -0.05: must be >= 0"]),
    (["sph.kernel=\"cubic\""], ["sph.kernel = 'cubic'", "'poly6_spiky', 'wendland_c2'"]),
    (["sph.viscosity=\"artificial\""], ["sph.viscosity = 'artificial'", "'morris', 'muller'"]),
    (["sph.kernel=\"wendland_c2\"", "sph.h_over_dx=2.6", "sph.viscosity=\"muller\""],
     ["sph.viscosity = \"muller\" needs sph.kernel = \"poly6_spiky\"", "use sph.viscosity = \"morris\""]),
    (["walls.model=\"mirror\""], ["walls.model = 'mirror'", "'adami', 'summation'"]),
    (["sph.density=\"integrated\""], ["sph.density = 'integrated'", "'summation', 'continuity'"]),
    (["sph.density=\"continuity\"", "sph.delta=-0.1"], ["sph.delta = -0.1: must be >= 0"]),
    (["walls.free_slip=[\"z+\"]"], ["walls.free_slip names 'z+'", "box.periodic makes z periodic"]),
    (["walls.free_slip=[\"y+\"]", "walls.open=[\"y+\"]"], ["walls.free_slip names 'y+'", "walls.open"]),
    (["walls.free_slip=[\"top\"]"], ["walls.free_slip = 'top'", "'y+'"]),
    (["walls.moving=[{face=\"y-\", velocity=[0.0, 0.1, 0.0]}]"],
     ["walls.moving[0].velocity = [0.0, 0.1, 0.0]", "through its face"]),
    (["walls.moving=[{face=\"z-\", velocity=[0.1, 0.0, 0.0]}]"], ["walls.moving names 'z-'", "periodic"]),
    (["walls.moving=[{face=\"y-\", velocity=[0.1, 0.0, 0.0]}, {face=\"x-\", velocity=[0.0, 0.1, 0.0]}]"],
     ["walls.moving[1] (x-) and walls.moving[0] (y-) meet at an edge"]),
    (["walls.moving=[{face=\"y+\", velocity=[0.1, 0.0, 0.0]}]", "walls.free_slip=[\"y+\"]"],
     ["walls.moving[0] moves the y+ wall, which walls.free_slip makes free-slip"]),
    (["walls.moving=[{face=\"y+\"}]"], ["velocity"]),
    (["channel.flow=\"poiseuille\""], ["channel.flow = 'poiseuille' needs box.periodic = [true, false"]),
    (["channel.flow=\"stokes\""], ["channel.flow = 'stokes'", "'poiseuille', 'couette'"]),
])
def test_bad_sph_input_is_refused_with_a_message(capsys, override, words):
    code, out, err = run_cli(capsys, ["run", TANK] + [a for o in override for a in ("--set", o)])
    assert code == 2
    assert "Step" not in out
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("text, override, words", [
    (GOOD.replace("[lj]", "[fluid]\ndx = 0.1\n[lj]"), [], ["[fluid] belongs to SPH jobs"]),
    (EXPLICIT, ["system.types=[3]", "box.edges=[8.0, 8.0, 8.0]"],
     ["uses type 3 but lj.pairs only covers types 0..0"]),
    (GOOD, ["run.steps.x=3"], ["steps is not a table"]),
    (GOOD, ["run.st-eps=3"], ["'st-eps' is not a key"]),
])
def test_more_bad_input_is_refused_with_a_message(tmp_path, capsys, text, override, words):
    argv = ["run", job(tmp_path, text)] + [a for o in override for a in ("--set", o)]
    code, out, err = run_cli(capsys, argv)
    assert code == 2
    for w in words:
        assert w in err, err


# ------------------------------------------------------------------ particle files
DATA_FILE = """LAMMPS data file

2 atoms
1 atom types

0 10 xlo xhi
0 10 ylo yhi
0 10 zlo zhi

Masses

1 1.0

Atoms # atomic

1 1 1.0 1.0 1.0
2 1 5.0 5.0 5.0
"""
XYZ_FILE = """2
Lattice="10 0 0 0 10 0 0 0 10" Properties=species:S:1:pos:R:3 pbc="T T T"
Ar 1.0 1.0 1.0
Ar 5.0 5.0 5.0
"""


def read_job(tmp_path, name, text, extra=""):
    """A job reading the particle file ``name`` holding ``text`` (None: no such file)."""
    if text is not None:
        (tmp_path / name).write_text(text)
    return job(tmp_path, f"""
        [system]
        read = "{tmp_path / name}"
        {extra}
        [lj]
        [[lj.pairs]]
        types = [0, 0]
        [run]
        steps = 1
        """)


@pytest.mark.parametrize("name, text, extra, words", [
    ("gone.data", None, "", ["gone.data does not exist"]),
    ("p.data", DATA_FILE.replace("2 atoms", "3 atoms"), "",
     ["p.data line 14: the Atoms section ends at the end of the file after 2 lines, but the "
      "header's atoms make it 3"]),
    ("p.data", DATA_FILE.replace("2 atoms", "1 atoms"), "",
     ["p.data line 17: expected a section", "(more atoms than the header's 1?)"]),
    ("p.data", DATA_FILE.split("Atoms")[0], "", ["p.data: no Atoms section"]),
    ("p.data", DATA_FILE.replace("0 10 zlo zhi\n", ""), "", ["p.data: the header has no 'zlo zhi' line"]),
    ("p.data", DATA_FILE.replace("2 1 5.0 5.0 5.0", "2 1 5.0 5.0"), "",
     ["p.data line 17: an Atoms row (atomic: id type x y z [ix iy iz]) has 5 or 8 columns, this line 4"]),
    ("p.data", DATA_FILE.replace("2 1 5.0", "2 2 5.0"), "",
     ["p.data line 17: atom type 2, but the header declares 1 atom types"]),
    ("p.data", DATA_FILE.replace("2 1 5.0", "1 1 5.0"), "", ["p.data line 17: atom id 1 is given twice (also on line 16)"]),
    ("p.data", DATA_FILE.replace("0 10 zlo zhi", "0 10 zlo zhi\n1.0 0.0 0.0 xy xz yz"), "",
     ["p.data line 9: a triclinic box (xy xz yz): only orthogonal boxes are read"]),
    ("p.data", DATA_FILE.replace("# atomic", "# full"), "", ["p.data line 14: atom style 'full'"]),
    ("p.data", DATA_FILE.replace("2 1 5.0 5.0 5.0", "2 1 5.0 5.0 5.0 0 1.5 0"), "",
     ["p.data line 17: the image flags '0 1.5 0' are not integers"]),
    ("p.data", DATA_FILE.replace("1 1 1.0 1.0 1.0", "1 1 11.0 1.0 1.0"),
     "[box]\nperiodic = [false, false, false]",
     ["p.data line 16: the particle at [11.0, 1.0, 1.0] is outside the box"]),
    ("p.data", DATA_FILE + "\nVelocities\n\n1 0 0 0\n3 0 0 0\n", "",
     ["p.data line 22: atom id 3 is not in the Atoms section"]),
    ("p.txt", DATA_FILE, "", ["system.read = ", "p.txt", "its suffix names no format"]),
    ("p.data", DATA_FILE, 'format = "pdb"', ["system.format = 'pdb'", "'lammps-data', 'extxyz', 'h5md'"]),
    ("p.data", DATA_FILE, "frame = 0", ["system.frame has no effect: a LAMMPS data file holds one"]),
    ("p.xyz", XYZ_FILE, "frame = 1",
     ["p.xyz holds 1 frame (0 .. 0, or -1 .. -1 from the end): there is no system.frame = 1"]),
    ("p.xyz", XYZ_FILE.replace('Lattice="10 0 0 0 10 0', 'Lattice="10 0 0 2 10 0'), "",
     ["p.xyz line 2: Lattice=", "is not orthorhombic"]),
    ("p.xyz", XYZ_FILE.replace("Ar 5.0 5.0 5.0", "Ar 5.0 5.0"), "",
     ["p.xyz line 4: Properties gives 4 columns, this line 3"]),
    ("p.xyz", XYZ_FILE.replace("2\n", "3\n", 1), "",
     ["p.xyz line 1: the frame declares 3 particles but the file ends after 2 more lines"]),
    ("p.xyz", XYZ_FILE.replace('pbc="T T T"', 'pbc="T F F"').replace("1.0 1.0 1.0", "1.0 -1.0 1.0"), "",
     ["p.xyz line 3: the particle at [1.0, -1.0, 1.0] is outside the box"]),
    ("p.xyz", XYZ_FILE, "[box]\nperiodic = [true, true, true]",
     ["box.periodic has no effect: a extxyz file says which axes are periodic"]),
    ("p.h5", "not HDF5\n", "", ["p.h5 is not a readable HDF5 file"]),
])
def test_a_bad_particle_file_is_refused_naming_the_file_and_line(tmp_path, capsys, name, text,
                                                                 extra, words):
    code, out, err = run_cli(capsys, ["run", read_job(tmp_path, name, text, extra)])
    assert code == 2
    assert "Step" not in out
    for w in words:
        assert w in err, err


FLUID_XYZ = """2
fluid particles
0 0.015 0.015 0.015
0 0.025 0.015 0.015
"""
WALL_XYZ = """2
Properties=species:S:1:pos:R:3
wall 0.065 0.005 0.015
wall 0.075 0.005 0.015
"""


def sph_read_job(tmp_path, fluid=FLUID_XYZ, walls=None, extra="", name="f.xyz", walls_extra=""):
    """An SPH job reading its fluid from ``name`` holding ``fluid`` (None: no such file)
    and, with ``walls``, its walls from w.xyz; ``extra``, ``walls_extra``: more lines of
    [fluid] and [walls]."""
    if fluid is not None:
        (tmp_path / name).write_text(fluid)
    lines = ["[sph]", "[fluid]", "dx = 0.01", f'read = "{tmp_path / name}"', extra, "[walls]",
             walls_extra]
    if walls is not None:
        (tmp_path / "w.xyz").write_text(walls)
        lines.append(f'read = "{tmp_path / "w.xyz"}"')
    lines += ["[box]", "edges = [0.1, 0.1, 0.05]", "periodic = [false, false, true]",
              "[run]", "steps = 1"]
    return job(tmp_path, "\n".join(lines) + "\n")


@pytest.mark.parametrize("fluid, walls, extra, words", [
    (None, None, "", ["gone.xyz does not exist"]),
    (FLUID_XYZ.replace("0.025 0.015", "0.125 0.015"), None, "",
     ["f.xyz line 4: the fluid particle at [0.125, 0.015, 0.015] is outside the tank [[0.0, 0.0, "
      "0.0], [0.1, 0.1, 0.05]) (box.origin to box.origin + box.edges; 1 fluid particles of "
      "fluid.read outside in all)"]),
    (FLUID_XYZ, WALL_XYZ.replace("0.065 0.005", "0.065 -0.045"), "",
     ["w.xyz line 3: the wall particle at [0.065, -0.045, 0.015] is outside the tank and its "
      "wall layers"]),
    (FLUID_XYZ, WALL_XYZ.replace("0.065 0.005", "0.017 0.015"), "",
     ["the fluid particle at [0.015, 0.015, 0.015] (", "f.xyz line 3) is 0.2 dx from the wall "
      "particle at [0.017, 0.015, 0.015] (", "w.xyz line 3): particles closer than dx/2 overlap"]),
    (FLUID_XYZ.replace("0 0.025", "0 0.018"), None, "",
     ["f.xyz line 3) is 0.3 dx from the fluid particle at [0.018, 0.015, 0.015] ("]),
    (FLUID_XYZ.replace("0 0.025", "2 0.025"), None, "",
     ["f.xyz line 4: species 2: a fluid.read file's species are 0 (fluid) and 1 (wall)"]),
    (FLUID_XYZ.replace("0 0.025", "sand 0.025").replace("0 0.015", "fluid 0.015"), None, "",
     ["f.xyz line 4: species 'sand': a fluid.read file's species are fluid (or 0) and wall (or 1)"]),
    (FLUID_XYZ, None, "frame = 1",
     ["f.xyz holds 1 frame (0 .. 0, or -1 .. -1 from the end): there is no fluid.frame = 1"]),
    (FLUID_XYZ, None, "[[fluid.blocks]]\nlo = [0, 0, 0]\nhi = [0.02, 0.02, 0.02]",
     ["fluid.blocks has no effect: fluid.read = ", "places the fluid; leave it out"]),
    (FLUID_XYZ, None, 'format = "pdb"', ["fluid.format = 'pdb'", "'lammps-data', 'extxyz', 'h5md'"]),
    (FLUID_XYZ.replace("2\n", "3\n", 1), None, "",
     ["f.xyz line 1: the frame declares 3 particles but the file ends after 2 more lines"]),
])
def test_a_bad_sph_particle_file_is_refused_naming_the_file_and_line(tmp_path, capsys, fluid,
                                                                     walls, extra, words):
    name = "gone.xyz" if fluid is None else "f.xyz"
    code, out, err = run_cli(capsys, ["run", sph_read_job(tmp_path, fluid, walls, extra, name)])
    assert code == 2, err
    assert "Step" not in out
    for w in words:
        assert w in err, err


def test_an_sph_job_whose_files_give_no_walls_to_close_its_faces_is_refused(tmp_path, capsys):
    code, out, err = run_cli(capsys, ["run", sph_read_job(tmp_path, walls_extra="layers = 0")])
    assert code == 2 and "Step" not in out
    assert ("walls.layers = 0 and the files give no wall particles: nothing closes the faces "
            "x-, x+, y-, y+") in err, err


GRAINS_XYZ = """2
Lattice="0.02 0 0 0 0.02 0 0 0 0.04" Properties=pos:R:3:Radius:R:1 pbc="T T F"
0.005 0.005 0.005 0.001
0.015 0.015 0.01 0.0015
"""


@pytest.mark.parametrize("text, extra, words", [
    (None, "", ["gone.xyz does not exist"]),
    (GRAINS_XYZ.replace(":Radius:R:1", "").replace(" 0.001\n", "\n").replace(" 0.0015\n", "\n"),
     "", ["g.xyz gives no radii: grains.read needs one per grain (a radius (or Radius) column in "
          "Properties)"]),
    (GRAINS_XYZ.replace("0.015 0.015 0.01 ", "0.015 0.015 0.05 "), "",
     ["g.xyz line 4: the grain at [0.015, 0.015, 0.05] is outside the box"]),
    (GRAINS_XYZ.replace(" 0.0015\n", " -0.0015\n"), "", ["g.xyz line 4: the radius -0.0015 is not > 0"]),
    (GRAINS_XYZ, "seed = 3", ["grains.seed has no effect: grains.read = ", "places the grains"]),
    (GRAINS_XYZ, "frame = 2", ["there is no grains.frame = 2"]),
])
def test_a_bad_grain_file_is_refused_naming_the_file(tmp_path, capsys, text, extra, words):
    name = "gone.xyz" if text is None else "g.xyz"
    if text is not None:
        (tmp_path / name).write_text(text)
    path = job(tmp_path, "\n".join([
        "[granular]", "[grains]", f'read = "{tmp_path / name}"', extra,
        "[box]", "edges = [0.02, 0.02, 0.04]", "periodic = [true, true, false]",
        "[run]", "steps = 1"]) + "\n")
    code, out, err = run_cli(capsys, ["run", path])
    assert code == 2, err
    assert "Step" not in out
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("fluid, walls, words", [
    ({"read": "f.txt"}, {}, "fluid.read = 'f.txt': its suffix names no format"),
    ({"blocks": [{"lo": [0, 0, 0], "hi": [0.02, 0.02, 0.02]}], "format": "extxyz"}, {},
     "fluid.format has no effect without fluid.read"),
    ({"blocks": [{"lo": [0, 0, 0], "hi": [0.02, 0.02, 0.02]}]}, {"frame": 0},
     "walls.frame has no effect without walls.read"),
    ({"read": "f.data", "frame": 0}, {}, "fluid.frame has no effect: a LAMMPS data file holds one"),
    ({"blocks": [{"lo": [0, 0, 0], "hi": [0.02, 0.02, 0.02]}]}, {"layers": 0},
     "walls.layers = 0 makes no wall layers: the walls must then come from a file"),
    ({}, {}, "or the particles' file as fluid.read"),
])
def test_an_sph_file_key_that_cannot_act_is_refused(fluid, walls, words):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    with pytest.raises(ConfigError, match=re.escape(words)):
        config.from_dict({"sph": {}, "fluid": {"dx": 0.01, **fluid}, "walls": walls,
                          "box": {"edges": [0.1, 0.1, 0.05]}})


@pytest.mark.parametrize("tables, words", [
    ({"sph": {}}, "[sph] needs [fluid]"),
    ({"sph": {}, "fluid": {"blocks": [{"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1]}]}},
     "an SPH job needs the tank's inner size"),
])
def test_an_sph_job_without_its_sections_is_refused(tables, words):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    with pytest.raises(ConfigError, match=re.escape(words)):
        config.from_dict(tables)


# ------------------------------------------------------------------ reading the job file
def test_job_bytes_parse_like_the_file(tmp_path):
    from dd_sph import config
    path = job(tmp_path, GOOD)
    data = config.read_job(path)
    assert isinstance(data, bytes)
    assert config.loads(data, path, ["run.steps=7"]) == config.load(path, ["run.steps=7"])
    assert config.loads(b"\xef\xbb\xbf" + data, path) == config.load(path)  # a UTF-8 byte-order mark


def test_a_job_file_that_cannot_be_read_is_named_with_the_cause(tmp_path, monkeypatch):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    with pytest.raises(ConfigError, match=f"job file {re.escape(str(tmp_path))} is a directory: "
                                          "give the TOML file"):
        config.read_job(tmp_path)
    with pytest.raises(ConfigError, match="job file no/such.toml does not exist"):
        config.read_job("no/such.toml")
    with pytest.raises(ConfigError, match="job file .*job.toml/x.toml cannot be read: Not a directory"):
        config.read_job(Path(job(tmp_path, GOOD)) / "x.toml")

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))
    monkeypatch.setattr(Path, "read_bytes", denied)
    with pytest.raises(ConfigError, match="job file locked.toml cannot be read: Permission denied"):
        config.read_job("locked.toml")


@pytest.mark.parametrize("data, words", [
    ("[run]\n# résumé\nsteps = 5\n".encode("latin-1"),
     "job file j.toml is not UTF-8 text (byte 0xe9 at offset 9): save it as UTF-8"),
    (b"[run]\nsteps = 5\x00\n", "job file j.toml is not valid TOML"),
    (b"[run]\nsteps = \"\x01\"\n", "job file j.toml is not valid TOML: Illegal character"),
    (b"v = " + b"[" * 100000, "job file j.toml is not valid TOML: its arrays or tables nest too deeply"),
    (b"", "job file j.toml names no system: give [system] and [lj] (MD), [sph] with [fluid], or "
          "[granular] with [grains]"),
    (b"[run]\nsteps = 5\n[box]\nedges = [5.0, 5.0, 5.0]\n", "job file j.toml names no system"),
    (GOOD.replace("0.8442", "1" + "0" * 400).encode(), "system.density = 1000"),
])
def test_undecodable_or_empty_job_bytes_are_refused(data, words):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    with pytest.raises(ConfigError) as err:
        config.loads(data, "j.toml")
    assert words in str(err.value)
    assert "\n" not in str(err.value)


def test_a_job_naming_no_system_is_refused_on_the_command_line(tmp_path, capsys):
    code, out, err = run_cli(capsys, ["run", job(tmp_path, "# nothing yet\n")])
    assert code == 2 and "names no system" in err and "job.toml" in err


# ------------------------------------------------------------------ keys of another law or mode
GRANULAR = str(Path(__file__).resolve().parents[1] / "jobs" / "granular_column.toml")
HOOKE = ["granular.model=\"hooke\"", "granular.young=1.0e7"]


@pytest.mark.parametrize("path, override, words", [
    (None, ["output.dir=\"out\"", "dam_break.column_width=0.05"],
     "[dam_break] belongs to SPH jobs; this job has no [sph] section"),
    (GRANULAR, ["dam_break.column_width=0.05"], "[dam_break] does not belong to a granular job"),
    (TANK, ["integrator.dt=1e-4", "sph.viscous=0.1"],
     "sph.viscous has no effect: integrator.dt = 0.0001 fixes the time step"),
    (TANK, ["thermostat.seed=3"], "thermostat.seed belongs to MD jobs (the Bussi thermostat); this job is sph"),
    (GRANULAR, [*HOOKE[:1], "granular.young=1.0e7"],
     "granular.young belongs to model = 'hertz'; this job has granular.model = 'hooke'"),
    (GRANULAR, ["granular.stiffness=1000.0"],
     "granular.stiffness belongs to model = 'hooke'; this job has granular.model = 'hertz'"),
    (GRANULAR, ["granular.damping=0.0"], "granular.damping belongs to model = 'hooke'"),
    (TANK, ["run.steps=100"], "run.steps has no effect: run.time = 1.5 sets the length of the run"),
    (None, ["system.lattice=\"none\"", "system.positions=[[1.0, 1.0, 1.0]]"],
     "system.density has no effect with system.lattice = \"none\""),
    (None, ["system.types=[]"], "system.types has no effect: system.lattice = 'fcc' places the particles"),
    (GRANULAR, ["grains.blocks=[]", "grains.positions=[[0.005, 0.005, 0.005]]"],
     "grains.jitter has no effect: there are no [[grains.blocks]]"),
    (None, ["output.h5md_units=false"],
     "output.h5md_units has no effect: an MD job runs in reduced units and writes none"),
])
def test_a_key_that_would_do_nothing_is_refused(tmp_path, path, override, words):
    """Refused whatever its value, the default one too: whoever wrote it expects it to act."""
    from dd_sph import config
    from dd_sph.errors import ConfigError
    with pytest.raises(ConfigError) as err:
        config.load(path or job(tmp_path, GOOD), override)
    assert words in str(err.value), str(err.value)


def test_explicit_velocities_leave_no_temperature_to_give(tmp_path):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    sets = ["system.velocities=[[0.0, 0.0, 0.0]]", "box.edges=[8.0, 8.0, 8.0]"]
    assert config.load(job(tmp_path, EXPLICIT), sets).system.velocities == ((0.0, 0.0, 0.0),)
    with pytest.raises(ConfigError, match="system.temperature has no effect: the given "
                                          "system.velocities are used as they are"):
        config.load(job(tmp_path, EXPLICIT), [*sets, "system.temperature=1.0"])


def test_the_overrides_that_switch_every_file_off_load_every_job(tmp_path):
    """The benchmarks' and tests' "no files" overrides fit every job, the dam break's
    comparison of its front too (without output.dir it is printed, not written)."""
    from conftest import NO_FILES
    from dd_sph import config
    for path in sorted(Path(GRANULAR).parent.glob("*.toml")):
        assert config.load(path, NO_FILES).output.dir == ""
    assert config.load(job(tmp_path, GOOD), NO_FILES).law == "lj"


@pytest.mark.parametrize("old, new", [("integrator.cfl=0.3", "sph.cfl"),
                                      ("integrator.viscous=0.1", "sph.viscous"),
                                      ("integrator.force=0.2", "sph.force"),
                                      ("output.front_column_width=0.05", "dam_break.column_width")])
def test_a_key_that_moved_names_its_new_place(old, new):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    table, key = new.split(".")
    with pytest.raises(ConfigError, match=rf"^{old.split('=')[0]} is now {new}: give it as "
                                          rf"{key} in the \[{table}\] table$"):
        config.load(TANK, [old])


# ------------------------------------------------------------------ blocks and the tank
@pytest.mark.parametrize("path, override, words", [
    (GRANULAR, ["grains.blocks=[{}]"], "grains.blocks[0].lo is missing: give the lower corner [x, y, z]"),
    (GRANULAR, ["grains.blocks=[{lo=[0.0, 0.0, 0.0]}]"], "grains.blocks[0].hi is missing"),
    (TANK, ["fluid.blocks=[{hi=[0.1, 0.1, 0.05]}]"], "fluid.blocks[0].lo is missing"),
    (TANK, ["walls.obstacles=[{lo=[0.0, 0.0, 0.0]}]"], "walls.obstacles[0].hi is missing"),
    (TANK, ["fluid.blocks[0].lo=[0.0, 0.2, 0.0]", "fluid.blocks[0].hi=[0.1, 0.1, 0.05]"],
     "fluid.blocks[0] = [0.0, 0.2, 0.0]..[0.1, 0.1, 0.05]: lo must be below hi along y"),
    (GRANULAR, ["grains.blocks[0].hi=[0.0, 0.0126, 0.06]"], "lo must be below hi along x"),
    (TANK, ["fluid.blocks=[{lo=[0.0, 0.0, 0.0], hi=[0.1, 0.1, 0.05]}, {lo=[0.0, 0.0, 0.0], "
            "hi=[0.1, 0.1, 0.05]}]"], "fluid.blocks[1] overlaps fluid.blocks[0]"),
    (TANK, ["walls.obstacles=[{lo=[1.0, 1.0, 0.0], hi=[1.1, 1.1, 0.05]}]"],
     "walls.obstacles[0] = [1.0, 1.0, 0.0]..[1.1, 1.1, 0.05] is not inside the tank"),
    (TANK, ["walls.obstacles=[{lo=[0.15, -0.02, 0.0], hi=[0.18, 0.05, 0.05]}]"],
     "walls.obstacles[0] = [0.15, -0.02, 0.0]..[0.18, 0.05, 0.05] is not inside the tank"),
    (TANK, ["walls.obstacles=[{lo=[0.15, 0.0, 0.0], hi=[0.155, 0.05, 0.05]}]"],
     "walls.obstacles[0] = [0.15, 0.0, 0.0]..[0.155, 0.05, 0.05]: each edge must be at least "
     "fluid.dx = 0.01"),
    (TANK, ["walls.obstacles=[{lo=[0.15, 0.0, 0.0], hi=[0.18, 0.05, 0.05]}, "
            "{lo=[0.17, 0.0, 0.0], hi=[0.19, 0.05, 0.05]}]"], "walls.obstacles[1] overlaps walls.obstacles[0]"),
    (TANK, ["walls.open=[\"z+\"]"], "walls.open = 'z+' has no effect: box.periodic makes z periodic"),
])
def test_bad_blocks_are_refused_before_set_up(path, override, words):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    with pytest.raises(ConfigError) as err:
        config.load(path, override)
    assert words in str(err.value), str(err.value)


def test_an_obstacle_on_the_tank_floor_and_walls_is_inside(tmp_path):
    from dd_sph import config
    cfg = config.load(TANK, ["walls.obstacles=[{lo=[0.15, 0.0, 0.0], hi=[0.2, 0.05, 0.05]}]"])
    assert len(cfg.walls.obstacles) == 1


def test_the_reference_marks_required_keys():
    from dd_sph import config
    ref = config.reference()
    assert "| `blocks[].lo` | 3 numbers | required | lower corner [x, y, z] |" in ref
    assert "| `obstacles[].hi` | 3 numbers | required |" in ref


# ------------------------------------------------------------------ writing the job back
@pytest.mark.parametrize("folder", ["a\nb", 'say "hi"', "back\\slash\\", "\\u00e9 is not é",
                                    "日本/データ", "tab\there\r\b\f", "\x01\x1f\x7f end", "'single'"])
def test_every_string_survives_a_trip_through_toml(tmp_path, folder):
    import tomllib
    from dd_sph import config
    cfg = config.from_dict({"system": {}, "output": {"dir": folder}})
    text = config.to_toml(cfg)
    path = tmp_path / "back.toml"
    path.write_text(text, encoding="utf-8")
    assert config.from_dict(tomllib.loads(path.read_text(encoding="utf-8"))) == cfg
    assert config.load(path) == cfg


def test_every_character_is_written_as_toml_reads_it():
    import tomllib
    from dd_sph import config
    text = "".join(map(chr, range(0x80))) + "é日本\u2028\U0001F600"
    assert tomllib.loads(f"v = {config._toml_string(text)}")["v"] == text


@pytest.mark.parametrize("name", ["dam_break", "granular_column", "hydrostatic_tank", "lj_liquid_nvt",
                                  "lj_melt"])
def test_every_shipped_job_is_written_back_to_itself(name):
    """to_toml leaves out the keys that do nothing, which a file may not give."""
    import tomllib
    from dd_sph import config
    cfg = config.load(Path(TANK).parent / f"{name}.toml")
    assert config.from_dict(tomllib.loads(config.to_toml(cfg))) == cfg


def test_a_nul_in_the_output_folder_is_refused():
    from dd_sph import config
    from dd_sph.errors import ConfigError
    with pytest.raises(ConfigError, match="output.dir = 'a\\\\x00b': a folder name cannot hold a NUL"):
        config.from_dict({"system": {}, "output": {"dir": "a\x00b"}})


@pytest.mark.parametrize("tables, words", [
    ({"fluid": {"blocks": [{"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1]}]}}, "[fluid] belongs to SPH jobs"),
    ({"grains": {"positions": [[0.1, 0.1, 0.1]]}}, "[grains] belongs to granular jobs"),
    ({"run": {"steps": 5}}, "the job names no system"),
    ({"lj": {}}, None),
    ({"system": {}}, None),
])
def test_a_job_names_its_system_by_a_law_or_its_particles(tables, words):
    from dd_sph import config
    from dd_sph.errors import ConfigError
    if words is None:
        assert config.from_dict(tables).law == "lj"
        return
    with pytest.raises(ConfigError, match=re.escape(words)):
        config.from_dict(tables)


@pytest.mark.parametrize("job, off", [("lj_liquid_nvt.toml", 'thermostat.kind="none"'),
                                      ("dam_break.toml", 'balance.mode="off"')])
def test_a_feature_of_a_job_file_can_be_switched_off_with_set(job, off):
    """Its settings (thermostat.tau, balance.threshold) then stay in the file unused."""
    from dd_sph import config
    jobs = Path(__file__).resolve().parents[1] / "jobs"
    cfg = config.load(jobs / job, [off])
    assert cfg.thermostat.kind == "none" and cfg.balance.mode == "off"


# ------------------------------------------------------------------ tabulated potentials
TABLE_JOB = """
[system]
lattice = "fcc"
density = 0.8442
cells = [4, 4, 4]
[table]
[[table.pairs]]
types = [0, 0]
file = "lj.table"
keyword = "LJ"
[run]
steps = 5
thermo_every = 5
"""


TABLE_PAIR = TABLE_JOB.replace('lattice = "fcc"\ndensity = 0.8442\ncells = [4, 4, 4]',
                              'lattice = "none"\npositions = [[1.0, 1.0, 1.0], [1.5, 1.0, 1.0]]\n'
                              '[box]\nedges = [8.0, 8.0, 8.0]')


def lj_table(n=6, declared=None, lines=None):
    """A small Lennard-Jones section LJ in LAMMPS' format; ``lines`` replaces data lines."""
    r = np.linspace(0.9, 2.5, n)
    rows = [f"{k + 1} {x:.6f} {4 * (x ** -12 - x ** -6):.6f} {24 * (2 * x ** -13 - x ** -7):.6f}"
            for k, x in enumerate(r)]
    for k, text in (lines or {}).items():
        rows[k] = text
    return "\n".join(["# Lennard-Jones", "", "LJ", f"N {declared or n}", ""] + rows) + "\n"


@pytest.mark.parametrize("text, table, override, words", [
    (TABLE_JOB, None, [], ["table.pairs[0].file = 'lj.table': no such table file", "current directory"]),
    (TABLE_JOB, lj_table(lines={1: "2 1.22 abc 3.0"}), [],
     ["table file lj.table line 7", "expected 'index r energy force'", "2 1.22 abc 3.0"]),
    (TABLE_JOB, lj_table(lines={2: "3 1.0 0.0 0.0"}), [],
     ["table file lj.table line 8", "r = 1 does not exceed r = 1.22 of line 7", "increase strictly"]),
    (TABLE_JOB, lj_table(), ["table.pairs[0].keyword=\"LJ_CUT\""],
     ["table.pairs[0].keyword = 'LJ_CUT'", "no such section", "its sections: LJ"]),
    (TABLE_JOB, lj_table(declared=8), [], ["table file lj.table line 4", "declares N 8 but holds 6 data lines"]),
    (TABLE_JOB, lj_table(declared=4), [], ["declares N 4 but holds more data lines"]),
    (TABLE_JOB, lj_table().replace("N 6", "N six"), [], ["line 4", "expected 'N n [R rlo rhi"]),
    (TABLE_JOB, lj_table(), ["table.pairs[0].cutoff=3.0"],
     ["table.pairs[0].cutoff = 3 is beyond the last r = 2.5", "section LJ"]),
    (TABLE_JOB, lj_table(), ["table.style=\"cubic\""], ["table.style = 'cubic'", "'linear', 'spline'"]),
    (TABLE_JOB, lj_table(), ["table.n=1"], ["table.n = 1", "at least 2 points"]),
    (TABLE_JOB, lj_table(), ["table.pairs[0].types=[1, 1]"], ["table.pairs has no entry for types = [0, 0]"]),
    (TABLE_JOB, lj_table(), ["lj.shift=true"], ["both [lj] and [table] are given"]),
    (TABLE_PAIR, lj_table(), [], ["non-finite force on particle 0 at step 0"]),  # r < r_1
])
def test_a_bad_table_is_refused_with_a_message(tmp_path, capsys, monkeypatch, text, table, override,
                                               words):
    monkeypatch.chdir(tmp_path)  # (the job's relative table path is read from here)
    if table is not None:
        (tmp_path / "lj.table").write_text(table)
    sets = [a for o in override for a in ("--set", o)]
    code, out, err = run_cli(capsys, ["run", job(tmp_path, text)] + sets)
    assert code == 2, err
    assert "Step" not in out
    for w in words:
        assert w in err, err


# ------------------------------------------------------------------ pair laws in Python
PAIR_JOB = TABLE_JOB.replace('''[table]
[[table.pairs]]
types = [0, 0]
file = "lj.table"
keyword = "LJ"''', '''[pair]
function = "laws.py:lj"
[[pair.pairs]]
types = [0, 0]
params = [1.0, 1.0]
cutoff = 2.5''')

LAWS = '''
import math


def lj(r2, p):
    s6 = (p[1] * p[1] / r2) ** 3
    return 4.0 * p[0] * s6 * (s6 - 1.0), 24.0 * p[0] * s6 * (2.0 * s6 - 1.0) / r2


def untyped(r2, p):
    return "energy", r2


def raises(r2, p):
    if r2 < 1.0:
        raise ValueError("too close")
    return 0.0, 0.0


def log_well(r2, p):
    return math.log(r2 - 1.0), 0.0


def overflows(r2, p):
    return math.exp(1.0 / r2), 0.0


def hole(r2, p):
    if 1.2345 < r2 < 1.2346:
        return 0.0, math.nan
    return 0.0, 0.0
'''


@pytest.mark.parametrize("text, override, words", [
    (PAIR_JOB, ["pair.function=\"nowhere.py:lj\""],
     ["pair.function = 'nowhere.py:lj': no such file nowhere.py", "current directory"]),
    (PAIR_JOB, ["pair.function=\"laws.py:ljj\""],
     ["laws.py has no function 'ljj'", "it defines: hole, lj, log_well"]),
    (PAIR_JOB, ["pair.function=\"laws.py:untyped\""],
     ["pair.function = 'laws.py:untyped' does not compile under Numba"]),
    (PAIR_JOB, ["pair.function=\"laws.py:raises\""],
     ["pair.function = 'laws.py:raises' raised ValueError: too close at r = 0.0025",
      "pair.pairs[0] (types [0, 0]"]),
    (PAIR_JOB, ["pair.function=\"laws.py:log_well\""],
     ["pair.function = 'laws.py:log_well' returned energy nan", "at r = 0.0025"]),
    (PAIR_JOB, ["pair.function=\"laws.py:overflows\""],
     ["pair.function = 'laws.py:overflows' returned energy inf", "finite for 0 < r <= cutoff"]),
    (PAIR_JOB, ["pair.function=\"unregistered\""],
     ["pair.function = 'unregistered': no pair law of that name is registered"]),
    (PAIR_JOB, ["pair.function=\"laws.py\""], ["pair.function = 'laws.py'", "expected \"file.py:name\""]),
    (PAIR_JOB, ["pair.pairs=[{types=[0, 0], params=[1.0, 1.0], cutoff=2.5}, {types=[0, 1], "
                "params=[1.0], cutoff=2.5}, {types=[1, 1], params=[1.0, 1.0], cutoff=2.5}]"],
     ["pair.pairs[1].params has 1 values but pair.pairs[0].params has 2"]),
    (PAIR_JOB, ["pair.pairs=[{types=[0, 0], params=[1.0, 1.0]}]"], ["pair.pairs[0].cutoff is missing"]),
    (PAIR_JOB, ["pair.pairs[0].cutoff=0.0"], ["pair.pairs[0].cutoff = 0.0: must be > 0"]),
    (PAIR_JOB.replace('lattice = "fcc"\ndensity = 0.8442\ncells = [4, 4, 4]',
                      'lattice = "none"\npositions = [[1.0, 1.0, 1.0], [2.111085, 1.0, 1.0]]\n'
                      '[box]\nedges = [8.0, 8.0, 8.0]'), ["pair.function=\"laws.py:hole\""],
     ["non-finite force on particle 0 at step 0"]),  # r^2 = 1.234510: in the law's hole
])
def test_a_bad_pair_law_is_refused_with_a_message(tmp_path, capsys, monkeypatch, text, override,
                                                  words):
    monkeypatch.chdir(tmp_path)  # (the job's relative file is read from here)
    (tmp_path / "laws.py").write_text(LAWS)
    sets = [a for o in override for a in ("--set", o)]
    code, out, err = run_cli(capsys, ["run", job(tmp_path, text)] + sets)
    assert code == 2, err
    assert "Step" not in out
    for w in words:
        assert w in err, err
