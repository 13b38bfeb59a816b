"""The Taylor–Green vortex: the initial field against the Navier–Stokes solution, the
decay-rate fit, the run's kinetic-energy decay against 4 nu k^2 (Taylor & Green 1937),
rank-count independence and the refused set-ups."""
from pathlib import Path

import numpy as np
import pytest

from dd_sph import config
from dd_sph.errors import ConfigError
from dd_sph.taylor_green import decay_rate, exact_rate, initial_field, report_decay
from mpirun import run_python
from test_sph import same_run_on_1_2_and_3_ranks

JOB = Path(__file__).resolve().parents[1] / "jobs" / "taylor_green.toml"
# the job at L / dx = 40 (40 x 40 x 7 particles)
COARSE = ["fluid.dx=0.025", "box.edges=[1.0, 1.0, 0.175]", "fluid.blocks[0].hi=[1.0, 1.0, 0.175]",
          "run.thermo_every=50", "output.every=0", "checkpoint.every=0"]


def test_the_initial_field_is_the_decaying_solution_of_navier_stokes():
    """Divergence-free, and with nu lap u = -2 nu k^2 u its pressure balances the
    advection: (u . grad) u = -grad p / rho0, by central differences."""
    L, U, rho0, e = 1.0, 1.3, 1000.0, 1e-5
    rng = np.random.default_rng(3)
    x = rng.uniform(0, L, (50, 3))
    k = 2 * np.pi / L

    def at(dx, dy):
        return initial_field(x + [dx, dy, 0.0], (0.0, 0.0, 0.0), L, U, rho0)

    (v, _), (vxp, pxp), (vxm, pxm), (vyp, pyp), (vym, pym) = (
        at(0, 0), at(e, 0), at(-e, 0), at(0, e), at(0, -e))
    ddx, ddy = (vxp - vxm) / (2 * e), (vyp - vym) / (2 * e)
    assert np.abs(ddx[:, 0] + ddy[:, 1]).max() < 1e-8
    advection = v[:, [0]] * ddx + v[:, [1]] * ddy
    grad_p = np.column_stack([(pxp - pxm) / (2 * e), (pyp - pym) / (2 * e)])
    assert np.allclose(advection[:, :2], -grad_p / rho0, atol=1e-7)
    lap = (vxp + vxm + vyp + vym - 4 * v) / (e * e)
    assert np.allclose(lap[:, :2], -2 * k * k * v[:, :2], atol=1e-3 * U * k * k)
    assert exact_rate(0.01, L) == pytest.approx(2 * 0.01 * 2 * k * k)  # 2 nu |k|^2


def test_the_decay_rate_is_the_slope_of_ln_ke():
    t = np.linspace(0.0, 2.0, 41)
    assert decay_rate(t, 7.0 * np.exp(-1.5 * t)) == pytest.approx(1.5, rel=1e-12)


def test_a_run_without_a_decay_says_so(tmp_path):
    import io
    out = io.StringIO()
    rate, _ = report_decay(out, tmp_path, [0.0, 0.1, 0.2], [1.0, np.inf, 0.5], 0.01, 1.0)
    assert np.isnan(rate) and "no decay rate: the kinetic energy is inf at t = 0.1 s" in out.getvalue()
    assert len(np.loadtxt(tmp_path / "decay.csv", delimiter=",", skiprows=1)) == 3


def test_the_vortex_decays_at_the_rate_of_the_navier_stokes_solution(tmp_path):
    """Re = 100, 2 s (ln KE falls by 3.2). The fitted rate against 4 nu k^2 = 1.579 1/s
    measured +1.81 % at L / dx = 50 (the job), +1.95 % at L / dx = 40 (here) and +8.9 %
    at L / dx = 25."""
    out = tmp_path / "tg"
    sets = [a for s in [*COARSE, f"output.dir=\"{out}\""] for a in ("--set", s)]
    r = run_python(["-m", "dd_sph", "run", JOB, *sets], 2, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    t, ke, ke_exact = np.loadtxt(out / "decay.csv", delimiter=",", skiprows=1).T
    assert t[-1] == pytest.approx(2.0) and len(t) > 20
    rate = decay_rate(t, ke)
    assert abs(rate / exact_rate(0.01, 1.0) - 1) < 0.03, rate
    assert np.allclose(ke_exact, ke[0] * np.exp(-exact_rate(0.01, 1.0) * t), rtol=1e-12)
    assert "Taylor-Green vortex: kinetic energy decay rate" in r.stdout


def test_the_vortex_is_the_same_on_1_2_and_3_ranks(tmp_path):
    raw = {"sph": {"k": 100.0, "mu": 10.0, "density": "continuity", "alpha": 0.0,
                   "clamp_negative": False, "background_pressure": 1000.0,
                   "gravity": [0.0, 0.0, 0.0]},
           "fluid": {"dx": 0.05, "blocks": [{"lo": [0, 0, 0], "hi": [1.0, 1.0, 0.25]}]},
           "box": {"edges": [1.0, 1.0, 0.25], "periodic": [True, True, True]},
           "taylor_green": {"velocity": 1.0}}
    one = same_run_on_1_2_and_3_ranks(tmp_path, raw, 40)
    assert np.abs(one["v"]).max() > 0.5


@pytest.mark.parametrize("override, words", [
    (["box.periodic=[true, false, true]"], "needs box.periodic = [true, true, ...]"),
    (["box.edges=[1.0, 0.5, 0.14]", "fluid.blocks[0].hi=[1.0, 0.5, 0.14]"], "needs a square in x-y"),
    (["fluid.blocks[0].hi=[1.0, 0.5, 0.14]"], "needs [[fluid.blocks]] that fill the box"),
    (["taylor_green.velocity=-1.0"], "taylor_green.velocity = -1.0: must be >= 0"),
])
def test_a_vortex_that_is_not_one_is_refused(override, words):
    with pytest.raises(ConfigError) as e:
        config.load(JOB, override)
    assert words in str(e.value)
