"""Water at rest with the walls of Adami, Hu & Adams (2012) and the continuity equation:
the tank report against hydrostatics, and the settled tank at a coarse resolution."""
from pathlib import Path

import numpy as np
import pytest

from dd_sph import config
from dd_sph.errors import ConfigError
from dd_sph.tank import frame_row
from mpirun import run_python

JOB = Path(__file__).resolve().parents[1] / "jobs" / "settled_tank.toml"
# the job at dx = H / 10 (10 x 10 x 7 fluid particles)
COARSE = ["fluid.dx=0.02", "box.edges=[0.2, 0.3, 0.14]", "fluid.blocks[0].hi=[0.2, 0.2, 0.14]",
          "output.every=1000", "run.thermo_every=5000"]


def test_a_hydrostatic_lattice_at_rest_is_reported_exact():
    dx, H, rho0, g = 0.01, 0.2, 1000.0, 9.81
    y = np.repeat((np.arange(20) + 0.5) * dx, 30)
    row = frame_row(1.5, y, np.zeros((len(y), 3)), rho0 * g * (H - y), H, rho0, g, dx)
    assert row[:4] == (1.5, 0.0, 0.0, 0.5 * dx) and row[4] == pytest.approx(1.0, rel=1e-12)
    v = np.zeros((len(y), 3))
    v[0, 1] = 3.0 * np.sqrt(g * H)
    row = frame_row(1.5, y, v, rho0 * g * (H - y), H, rho0, g, dx)
    assert row[2] == pytest.approx(3.0) and row[1] == pytest.approx(3.0 / np.sqrt(len(y)))


def test_the_settled_tank_keeps_hydrostatic_pressure_and_its_fluid_out_of_the_walls(tmp_path):
    """6 s at H / dx = 10. Measured: bottom pressure 0.6 to 0.8 % above rho0 g d from
    4 s on (up to 1.2 % while the lattice rearranges under the load), the lowest
    particle 0.31 dx above the floor or more, rms speed 1.2e-3 to 2.6e-3 sqrt(g H) after
    2.5 s (at the job's H / dx = 20: 7e-4 to 1.3e-3)."""
    out = tmp_path / "tank"
    sets = [a for s in [*COARSE, f"output.dir=\"{out}\""] for a in ("--set", s)]
    r = run_python(["-m", "dd_sph", "run", JOB, *sets], 2, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    t, rms, top, low, ratio = np.loadtxt(out / "tank.csv", delimiter=",", skiprows=1).T
    assert t[-1] == pytest.approx(6.0) and len(t) > 10
    assert np.all(low > 0.2 * 0.02)  # nothing into the floor's wall
    assert np.all(np.abs(ratio - 1.0) < 0.02), ratio
    assert np.all(np.abs(ratio[t > 4.0] - 1.0) < 0.01), ratio
    assert np.all(rms[t > 2.5] < 4e-3), rms
    assert "Fluid at rest against hydrostatics" in r.stdout


def test_a_tank_without_a_floor_is_refused():
    with pytest.raises(ConfigError) as e:
        config.load(JOB, ["sph.gravity=[1.0, -9.81, 0.0]"])
    assert "tank.depth = 0.2 needs sph.gravity along minus one axis" in str(e.value)
