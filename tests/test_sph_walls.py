"""Adami walls (no-slip, free-slip, moving), Morris viscosity, Wendland C2 and the
continuity equation with δ-SPH: the wall state against its equations, channel flows
against their series solutions, rank-count independence and restarts."""
from pathlib import Path

import numpy as np
import pytest

from dd_sph import config
from dd_sph.channel import couette, poiseuille
from dd_sph.errors import ConfigError
from dd_sph.models.sph_walls import SUMS, sph_wall_state, sph_wall_sums
from mpirun import run_python
from test_neighbour_lists import build
from test_sph import same_run_on_1_2_and_3_ranks
from test_sph_kernels import chunked_output, density, row_chunks_of

JOBS = Path(__file__).resolve().parents[1] / "jobs"
# the channel jobs at L / dx = 20 (5 x 20 x 5 fluid particles)
COARSE_CHANNEL = ["fluid.dx=5e-5", "box.edges=[2.5e-4, 1e-3, 2.5e-4]",
                  "fluid.blocks[0].hi=[2.5e-4, 1e-3, 2.5e-4]", "run.thermo_every=1000"]


def wall_state(x, v, mass, fixed, rho, p, h, g, rho0=1000.0, k=400.0, tait=False,
               wendland=False, chunks=1):
    """The wall state as the SPH stage makes it, on one rank without ghosts, its sums in
    ``chunks`` chunks."""
    nbr, nn, *_ = build(x, len(x), h, "sorted", np.zeros(3), np.full(3, 2.0))
    *_, (mixed, mixed_first) = density(x, mass, nbr, nn, h, fixed, wendland, mixed=True)
    *bounds_blocks, S_buf = chunked_output(row_chunks_of(mixed, mixed_first, len(x), chunks),
                                           (len(x), SUMS))
    S = S_buf[0]
    sph_wall_sums(x, v, rho, p, fixed, len(x), np.arange(len(x)), mixed, mixed_first, h, wendland, S,
                  *bounds_blocks, S_buf)
    p, rho, vw = p.copy(), rho.copy(), np.empty_like(v)
    sph_wall_state(S, fixed, v, len(x), np.asarray(g, float), rho0, k, tait, False, 0.0, p, rho, vw)
    return p, rho, vw, S


def kernel(r2, h, wendland):
    r = np.sqrt(r2)
    if wendland:
        return np.where(r < h, 21 / (2 * np.pi * h ** 3) * (1 - r / h) ** 4 * (1 + 4 * r / h), 0.0)
    return np.where(r2 < h * h, 315 / (64 * np.pi * h ** 9) * (h * h - r2) ** 3, 0.0)


@pytest.mark.parametrize("wendland, tait, chunks", [(False, False, 1), (True, True, 3)])
def test_wall_state_equals_adamis_sums(wendland, tait, chunks):
    """p_w = (sum_f p_f W + g . sum_f rho_f (x_w - x_f) W) / sum_f W, rho_w from the equation
    of state, v~_w = 2 u_w - sum_f v_f W / sum_f W (Adami et al. 2012, eqs. 22-27), summed
    with numpy over every fluid particle; walls without fluid near: p 0, rho0, u_w."""
    rng = np.random.default_rng(4)
    x = rng.random((700, 3)) * 2.0
    fixed = (x[:, 1] < 0.4).astype(np.int8)
    v = rng.normal(size=x.shape)
    v[fixed == 1] = [0.3, 0.0, -0.1]  # a moving floor
    mass = rng.uniform(0.9, 1.1, len(x))
    rho = rng.uniform(990.0, 1010.0, len(x))
    p = rng.uniform(0.0, 3000.0, len(x))
    h, g = 0.3, [0.5, -9.81, 0.2]
    pw, rhow, vw, S = wall_state(x, v, mass, fixed, rho, p, h, g, tait=tait, wendland=wendland,
                                 chunks=chunks)
    wall, fl = np.flatnonzero(fixed == 1), np.flatnonzero(fixed == 0)
    d = x[wall, None, :] - x[None, fl, :]
    W = kernel((d ** 2).sum(-1), h, wendland)
    sw = W.sum(1)
    wet = sw > 0
    assert 0 < (~wet).sum() < len(wall)  # walls deep in the floor have no fluid near
    expect_p = (W @ p[fl] + np.einsum("wf,f,wfd,d->w", W, rho[fl], d, g)) / np.where(wet, sw, 1)
    assert np.allclose(pw[wall][wet], expect_p[wet], rtol=1e-10, atol=1e-9)
    eos = (1000.0 * 400.0 / 7 * ((rhow / 1000.0) ** 7 - 1)) if tait else 400.0 * (rhow - 1000.0)
    assert np.allclose(eos[wall][wet], expect_p[wet], rtol=1e-9, atol=1e-6)
    expect_v = 2 * v[wall] - (W @ v[fl]) / np.where(wet, sw, 1)[:, None]
    assert np.allclose(vw[wall][wet], expect_v[wet], rtol=1e-10, atol=1e-12)
    assert np.all(pw[wall][~wet] == 0) and np.all(rhow[wall][~wet] == 1000.0)
    assert np.array_equal(vw[wall][~wet], v[wall][~wet]) and np.array_equal(vw[fl], v[fl])
    assert np.array_equal(pw[fl], p[fl]) and np.array_equal(rhow[fl], rho[fl])


def test_wall_pressure_of_a_hydrostatic_fluid_is_its_depth_below_the_surface():
    """For p_f = rho0 g (H - y_f) at uniform density the extrapolation is exact, whatever
    the particles' arrangement: the body-force term carries the fluid's pressure from the
    mean height of the fluid in the support down to the wall particle."""
    rng = np.random.default_rng(8)
    x = rng.random((900, 3)) * 2.0
    fixed = (x[:, 1] < 0.4).astype(np.int8)
    rho0, g, H = 1000.0, 9.81, 2.5
    rho = np.full(len(x), rho0)
    p = rho0 * g * (H - x[:, 1])
    pw, *_ = wall_state(x, np.zeros_like(x), np.ones(len(x)), fixed, rho, p, 0.3, [0, -g, 0])
    r2 = ((x[:, None, :] - x[None, fixed == 0, :]) ** 2).sum(-1)
    wet = (fixed == 1) & (r2 < 0.3 ** 2).any(1)
    assert wet.sum() > 50
    assert np.allclose(pw[wet], rho0 * g * (H - x[wet, 1]), rtol=1e-12)


def channel_run(tmp_path, job, nranks, extra=()):
    out = tmp_path / job
    sets = [a for s in [*COARSE_CHANNEL, f"output.dir=\"{out}\"", *extra] for a in ("--set", s)]
    r = run_python(["-m", "dd_sph", "run", JOBS / f"{job}.toml", *sets], nranks, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = np.loadtxt(out / "profile.csv", delimiter=",", skiprows=1)
    return r, rows


@pytest.mark.parametrize("job, nranks", [("poiseuille", 2), ("couette", 1)])
def test_channel_flow_follows_the_series_solution_at_every_frame(tmp_path, job, nranks):
    """Morris et al. (1997): a body-force-driven Poiseuille flow and a Couette flow started
    by the upper plate, from rest to steady state (1 s = 10 L^2 / (pi^2 nu)), every
    frame's layer profile against the series. Measured at L / dx = 20: largest deviation
    0.27 % (Poiseuille) and 0.04 % (Couette) of the steady maximum."""
    r, rows = channel_run(tmp_path, job, nranks)
    t, y, u, u_exact = rows.T
    cfg = config.load(JOBS / f"{job}.toml", COARSE_CHANNEL)
    nu, L = cfg.sph.mu / cfg.sph.rho0, cfg.box.edges[1]
    if job == "poiseuille":
        F = cfg.sph.gravity[0]
        ref = F * L * L / (8 * nu)
        assert all(np.allclose(u_exact[t == k], poiseuille(y[t == k], k, F, nu, L), rtol=1e-12,
                               atol=1e-12 * ref) for k in np.unique(t))
    else:
        ref = cfg.walls.moving[0].velocity[0]
        assert all(np.allclose(u_exact[t == k], couette(y[t == k], k, ref, nu, L), rtol=1e-12,
                               atol=1e-12 * ref) for k in np.unique(t))
    times = np.unique(t)
    assert len(times) > 10 and times[-1] == pytest.approx(1.0)
    assert np.unique(y).size == 20  # every layer of fluid
    for k in times:
        at = t == k
        assert np.abs(u[at] - u_exact[at]).max() < 0.01 * ref, (k, np.abs(u[at] - u_exact[at]).max() / ref)
    last = t == times[-1]
    steady = poiseuille(y[last], 1e9, F, nu, L) if job == "poiseuille" else ref * y[last] / L
    assert np.abs(u[last] - steady).max() < 0.01 * ref  # and steady
    assert "against Morris et al. (1997)" in r.stdout


def test_a_free_slip_wall_lets_the_fluid_slide():
    """The Poiseuille channel with a free-slip upper plate is half of a channel of width
    2 L: the profile F / (2 nu) y (2 L - y), zero shear at y = L."""
    cfg = config.load(JOBS / "poiseuille.toml",
                      [*COARSE_CHANNEL, "walls.free_slip=[\"y+\"]", "channel.flow=\"none\"",
                       "run.time=4.0", "output.dir=\"\"", "output.every=0", "checkpoint.every=0"])
    from dd_sph.simulation import Simulation
    sim = Simulation(cfg, out=None).run_job()
    p = sim.gather()
    fl = p["fixed"] == 0
    y, u = p["x"][fl, 1], p["v"][fl, 0]
    F, nu, L = cfg.sph.gravity[0], cfg.sph.mu / cfg.sph.rho0, cfg.box.edges[1]
    steady = F / (2 * nu) * y * (2 * L - y)
    # the slowest mode decays as exp(-pi^2 nu t / (4 L^2)): e^-9.9 after 4 s
    assert np.abs(u - steady).max() < 0.02 * steady.max(), np.abs(u - steady).max() / steady.max()


def small_tank(hydrostatic=False, **sph):
    """A lid-driven cavity with gravity, a free-slip side and an obstacle: every wall
    term at once (4 x 3.2 x 1.4 cm, 7 periodic layers in z)."""
    return {"sph": {"k": 400.0, "mu": 0.05, "kernel": "wendland_c2", "h_over_dx": 2.6,
                    "viscosity": "morris", **sph},
            "fluid": {"dx": 0.002, "blocks": [{"lo": [0, 0, 0], "hi": [0.04, 0.03, 0.014]}],
                      "hydrostatic": hydrostatic},
            "walls": {"model": "adami", "free_slip": ["x+"],
                      "moving": [{"face": "y+", "velocity": [0.5, 0.0, 0.0]}]},
            "box": {"edges": [0.04, 0.032, 0.014], "periodic": [False, False, True]}}


TANKS = {"summation": {}, "continuity": {"hydrostatic": True, "background_pressure": 50.0}}


@pytest.mark.parametrize("density", ["summation", "continuity"])
def test_every_wall_term_gives_the_same_run_on_1_2_and_3_ranks(tmp_path, density):
    one = same_run_on_1_2_and_3_ranks(tmp_path, small_tank(density=density, **TANKS[density]), 80)
    assert np.abs(one["v"]).max() > 1e-2  # the fluid has started to move


@pytest.mark.parametrize("density", ["summation", "continuity"])
def test_a_restart_of_the_wall_terms_is_bit_for_bit(tmp_path, capsys, density):
    from dd_sph.cli import main
    job = tmp_path / "job.toml"
    job.write_text(config.to_toml(config.from_dict(small_tank(density=density, **TANKS[density]))))
    common = ["--set", "output.every=20", "--set", "run.thermo_every=20", "--set", "checkpoint.every=40"]
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert main(["run", str(job), "--set", f"output.dir=\"{straight}\"", "--set", "run.steps=80",
                 *common]) == 0
    assert main(["run", str(job), "--set", f"output.dir=\"{split}\"", "--set", "run.steps=40",
                 *common]) == 0
    assert main(["run", str(job), "--set", f"output.dir=\"{split}\"", "--set", "run.steps=80",
                 *common, "--restart", str(split / "checkpoint.h5")]) == 0
    capsys.readouterr()
    import h5py
    with h5py.File(straight / "checkpoint.h5") as a, h5py.File(split / "checkpoint.h5") as b:
        for name in ("x", "v", "rho", "p"):
            assert np.array_equal(a[f"particles/{name}"][...], b[f"particles/{name}"][...]), name
        assert "slip" not in a["particles"] and "vw" not in a["particles"]  # set at each start
    assert (straight / "thermo.csv").read_text() == (split / "thermo.csv").read_text()


@pytest.mark.parametrize("job, override, words", [
    ("couette", ["channel.flow=\"poiseuille\""], "needs walls at rest and sph.gravity = [F, 0, 0]"),
    ("poiseuille", ["channel.flow=\"couette\""], "needs one [[walls.moving]] with face = \"y+\""),
    ("poiseuille", ["walls.free_slip=[\"y-\"]"], "channel.flow = 'poiseuille' needs a no-slip wall at y-"),
])
def test_a_channel_that_is_not_one_is_refused(job, override, words):
    with pytest.raises(ConfigError) as e:
        config.load(JOBS / f"{job}.toml", override)
    assert words in str(e.value)


def test_the_channel_jobs_compare_their_profiles_in_the_output_folder():
    for job in ("poiseuille", "couette"):
        cfg = config.load(JOBS / f"{job}.toml")
        assert cfg.channel.flow == job and cfg.output.dir and cfg.walls.model == "adami"
        assert cfg.sph.viscosity == "morris" and round(cfg.box.edges[1] / cfg.fluid.dx) == 40
