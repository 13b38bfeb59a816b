"""Granular contacts against analytic collisions, a bounce, published restitution series,
the column job on 1, 2 and 3 ranks, and its bad inputs."""
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from dd_sph import config
from dd_sph.cli import main
from dd_sph.collisions import drop, head_on
from dd_sph.errors import UserError
from dd_sph.models.granular import granular_forces, hooke_gamma_rel
from dd_sph.simulation import Simulation
from mpirun import run_parallel, run_python

JOBS = Path(__file__).resolve().parents[1] / "jobs"
RHO, R = 2500.0, 1.0e-3
M = RHO * 4.0 / 3.0 * math.pi * R ** 3
Y, NU = 1.0e7, 0.25
E_STAR = Y / (2.0 * (1.0 - NU ** 2))  # two spheres of one material


def collide(law, v0, dt, r1=R, r2=R):
    return head_on({"density": RHO, **law}, v0, dt, r1, r2, density=RHO)


def hooke_reference(K, gamma, meff):
    """e = exp(-pi beta / omega), t_c = pi / omega, beta = gamma / (2 m_eff)."""
    beta = gamma / (2.0 * meff)
    omega = math.sqrt(K / meff - beta ** 2)
    return math.exp(-math.pi * beta / omega), math.pi / omega


def hertz_time(meff, reff, v0):
    """Undamped Hertz contact time 2.8683 (m_eff^2 / (R_eff E*^2 v0))^(1/5)."""
    return 2.8683 * (meff ** 2 / (reff * E_STAR ** 2 * v0)) ** 0.2


# -------------------------------------------------------------------- spring-dashpot
@pytest.mark.parametrize("gamma, r2", [(0.0, R), (2.0e-3, R), (1.0e-2, R), (2.0e-3, 1.5 * R)])
def test_spring_dashpot_collision_matches_the_damped_oscillator(gamma, r2):
    K = 1000.0
    m2 = RHO * 4.0 / 3.0 * math.pi * r2 ** 3
    meff = M * m2 / (M + m2)
    e_ref, tc_ref = hooke_reference(K, gamma, meff)
    law = {"model": "hooke", "stiffness": K, "damping": gamma}
    e, tc = collide(law, 0.5, tc_ref / 50, r2=r2)
    assert abs(e / e_ref - 1) < 0.005, (e, e_ref)
    assert abs(tc / tc_ref - 1) < 0.005, (tc, tc_ref)


@pytest.mark.parametrize("e_target, per_contact", [(0.9, 50), (0.5, 50), (0.2, 100)])
def test_spring_dashpot_given_a_restitution_reaches_it_for_any_pair(e_target, per_contact):
    K = 1000.0
    for r2 in (R, 0.7 * R):
        m2 = RHO * 4.0 / 3.0 * math.pi * r2 ** 3
        meff = M * m2 / (M + m2)
        tc = math.pi / math.sqrt(K / meff) * math.sqrt(1 + (math.log(e_target) / math.pi) ** 2)
        e, t = collide({"model": "hooke", "stiffness": K, "restitution": e_target}, 0.4,
                       tc / per_contact, r2=r2)
        assert abs(e / e_target - 1) < 0.005, (r2, e)
        assert abs(t / tc - 1) < 0.005, (r2, t, tc)


def plain_verlet_restitution(K, gamma, v0, dt, gap=0.2e-3):
    """The same collision by plain velocity Verlet (with the same dashpot weight): the
    dashpot sees v(t + dt/2)."""
    x = np.array([[0.0, 0, 0], [2 * R + gap, 0, 0]])
    v = np.array([[0.5 * v0, 0, 0], [-0.5 * v0, 0, 0]])
    radius, mass, f = np.full(2, R), np.full(2, M), np.zeros((2, 3))
    nbr, first = np.array([1], dtype=np.uint32), np.array([0, 1, 1], dtype=np.uint32)
    walls, zero = np.zeros(6, dtype=np.bool_), np.zeros(3)

    def force():
        granular_forces(x, v, radius, mass, 2, nbr, first, False, K, gamma, 0.0, 0.0, 0.0, 0.0,
                        dt, walls, zero, zero, zero, f)

    force()
    while True:
        v += 0.5 * dt * f / M
        x += dt * v
        force()
        v += 0.5 * dt * f / M
        if x[1, 0] - x[0, 0] > 2 * R + gap:  # back apart: free flight
            return (v[1, 0] - v[0, 0]) / v0


@pytest.mark.parametrize("kernel", [0, 1])
def test_the_first_half_step_in_one_pass_is_the_three_updates_to_the_bit(kernel):
    """Half-kick, drift and predicted velocity in one loop, serial or threaded (``kernel``):
    the same numbers as the three updates one after the other, and the step's scan of
    the new positions."""
    from dd_sph.integrate import _FIRST_HALF
    rng = np.random.default_rng(11)
    x, v, f = (rng.normal(size=(500, 3)) for _ in range(3))
    mass, dt = rng.uniform(0.5, 2.0, 500), 1e-3
    s = (0.5 * dt / mass)[:, None]
    v_want = v + s * f
    x_want, vt_want = x + dt * v_want, v_want + s * f
    vt, x0 = np.zeros_like(v), x.astype(np.float32)
    most = ((x_want[:400] - x0[:400]) ** 2).sum(axis=1).max()
    assert _FIRST_HALF[kernel](x, v, vt, f, mass, x0, 400, dt, True) == (400, 400, most)
    assert np.array_equal(v[:400], v_want[:400]) and np.array_equal(x[:400], x_want[:400])
    assert np.array_equal(vt[:400], vt_want[:400]) and not vt[400:].any()


def test_the_predicted_velocity_makes_the_damped_step_second_order():
    """Halving dt cuts the restitution error about fourfold; plain velocity Verlet, with
    the half-step velocity in the dashpot, is first order: its error only halves, and it
    is several times larger at the same dt. Worst case over where in a step the contact
    starts and ends (six fractional steps per contact)."""
    K = 1000.0
    gamma = hooke_gamma_rel(0.5) * math.sqrt(0.5 * K * M)
    e_ref, tc = hooke_reference(K, gamma, 0.5 * M)
    law = {"model": "hooke", "stiffness": K, "damping": gamma}
    ours, plain = [], []
    for n in (50, 100):
        dts = [tc / (n + k / 6) for k in range(6)]
        ours.append(max(abs(collide(law, 0.5, dt)[0] - e_ref) for dt in dts))
        plain.append(max(abs(plain_verlet_restitution(K, gamma, 0.5, dt) - e_ref) for dt in dts))
    assert ours[0] / ours[1] > 3.0, ours
    assert 1.5 < plain[0] / plain[1] < 2.8, plain
    assert plain[1] > 3 * ours[1], (plain, ours)
    assert ours[0] < 0.005 * e_ref


# -------------------------------------------------------------------- Hertz
@pytest.mark.parametrize("v0", [0.1, 0.3, 1.0])
def test_undamped_hertz_contact_time(v0):
    tc = hertz_time(0.5 * M, 0.5 * R, v0)
    e, t = collide({"model": "hertz", "young": Y, "poisson": NU}, v0, tc / 50)
    assert abs(t / tc - 1) < 0.01, (t, tc)
    assert abs(e - 1) < 1e-3  # elastic


def test_hertz_with_a_restitution_keeps_it_over_a_decade_of_impact_speed():
    """One dt for every speed (as in a real run): 1/50 of the contact time at 1 m/s."""
    dt = hertz_time(0.5 * M, 0.5 * R, 1.0) / 50
    law = {"model": "hertz", "young": Y, "poisson": NU, "restitution": 0.6}
    es = [collide(law, v0, dt)[0] for v0 in (0.1, 0.3, 1.0)]
    assert max(es) / min(es) - 1 < 0.01, es
    assert all(abs(e / 0.6 - 1) < 0.01 for e in es), es


def test_brilliantov_restitution_follows_the_published_series():
    """Viscoelastic Hertz: e = 1 - C1 b + C2 b^2 - ..., b = 3/2 A (k / m_eff)^(2/5) v0^(1/5),
    C1 = 1.15344, C2 = 0.79826 (Ramirez, Pöschel, Brilliantov & Schwager, Phys. Rev. E 60,
    4465, 1999): e falls with impact speed."""
    A = 2.0e-6
    meff, k = 0.5 * M, 4.0 / 3.0 * E_STAR * math.sqrt(0.5 * R)
    law = {"model": "hertz", "young": Y, "poisson": NU, "dissipation": A}
    got = {}
    for v0 in (0.1, 1.0):
        b = 1.5 * A * (k / meff) ** 0.4 * v0 ** 0.2
        series = 1 - 1.15344 * b + 0.79826 * b * b
        got[v0] = collide(law, v0, hertz_time(meff, 0.5 * R, v0) / 100)[0]
        assert abs(got[v0] / series - 1) < 0.002, (v0, got[v0], series, b)
    assert got[1.0] < got[0.1] - 0.005


# -------------------------------------------------------------------- walls and gravity
@pytest.mark.parametrize("law", [{"model": "hooke", "stiffness": 2000.0, "restitution": 0.7},
                                 {"model": "hertz", "young": Y, "poisson": NU, "restitution": 0.7}])
def test_a_dropped_grain_bounces_to_e_squared_of_its_height(law):
    g, h0 = 9.81, 0.03  # drop height of the grain's lowest point above the floor
    if law["model"] == "hooke":
        dt = math.pi * math.sqrt(M / law["stiffness"]) / 50
    else:
        dt = hertz_time(M, R, math.sqrt(2 * g * h0)) / 50  # wall: m_eff = m, R_eff = R
    top = drop({"density": RHO, **law}, h0, dt, radius=R, density=RHO, g=g)
    assert abs(top / (0.7 ** 2 * h0) - 1) < 0.01, top / h0


def test_grain_energy_is_conserved_without_damping():
    """Elastic Hertz grains bouncing in a closed box under gravity: KE + PE stays put."""
    cfg = config.load(JOBS / "granular_column.toml", [
        "granular.restitution=1.0", "run.time=0.0", "run.steps=10000", "run.thermo_every=1000",
        "output.dir=\"\"", "output.every=0", "checkpoint.every=0"])
    sim = Simulation(cfg, out=None).run(10000)
    e = np.array([t.ke + t.pe for t in sim.history])
    assert sim.history[-1].contacts > 100
    ke = max(t.ke for t in sim.history)
    assert np.abs(e - e[0]).max() < 1e-3 * ke, (e - e[0], ke)


# -------------------------------------------------------------------- the column job
def column(folder, nranks, steps, restart=None, every=0):
    args = ["-m", "dd_sph", "run", JOBS / "granular_column.toml", "--set", "run.time=0.0",
            "--set", f"run.steps={steps}", "--set", f"output.dir=\"{folder}\"",
            "--set", "output.every=0", "--set", f"checkpoint.every={every}"]
    if restart:
        args += ["--restart", restart]
    r = run_python(args, nranks, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(Path(folder) / "checkpoint.h5", "r") as f:
        return {k: f[f"particles/{k}"][:] for k in ("id", "x", "v", "radius")}


@pytest.fixture(scope="module")
def mid_collapse(tmp_path_factory):
    """The column at 0.1 s, collapsing: about 1800 contacts, grains crossing the slabs."""
    tmp = tmp_path_factory.mktemp("column")
    column(tmp / "start", 1, 20000)
    return tmp


@pytest.mark.parametrize("nranks", [2, 3])
def test_column_continues_the_same_on_1_2_and_3_ranks(mid_collapse, nranks):
    ckpt = mid_collapse / "start" / "checkpoint.h5"
    ref = column(mid_collapse / "r1", 1, 20200, restart=ckpt)
    got = column(mid_collapse / f"r{nranks}", nranks, 20200, restart=ckpt)
    assert np.array_equal(ref["id"], got["id"]) and np.array_equal(ref["id"], np.arange(1674))
    assert np.abs(got["x"] - ref["x"]).max() < 1e-9
    assert np.abs(got["v"] - ref["v"]).max() < 1e-9
    rows = [np.atleast_1d(np.genfromtxt(mid_collapse / f"r{n}" / "thermo.csv", delimiter=",",
                                        names=True))[-1] for n in (1, nranks)]
    assert rows[0]["step"] == rows[1]["step"] == 20200
    assert rows[0]["contacts"] > 1000  # half-counted across slab faces, summed over ranks
    for key in ("contacts", "wall_contacts"):
        assert rows[0][key] == rows[1][key]
    for key in ("ke", "pe", "overlap"):
        assert rows[1][key] == pytest.approx(rows[0][key], rel=1e-9)


@pytest.fixture(scope="module")
def column_grids(mid_collapse):
    """The collapsing column restarted from its 1-rank checkpoint onto the 8 grids of
    tests/test_grids.py, 200 steps each."""
    from test_grids import on_grids
    case = {"job": str(JOBS / "granular_column.toml"), "set": ["run.time=0.0"], "steps": 200,
            "restart": str(mid_collapse / "start" / "checkpoint.h5")}
    (mid_collapse / "grids").mkdir()
    return on_grids(mid_collapse / "grids", case)


@pytest.mark.parametrize("grid", ["2x1x1", "1x2x1", "1x1x2", "2x2x1", "2x1x2", "3x2x1", "2x2x2"])
def test_the_column_restarted_onto_a_grid_of_bricks_matches_one_rank(column_grids, grid):
    ref, got = column_grids["1x1x1"], column_grids[grid]
    assert got["grid"].tolist() == [int(k) for k in grid.split("x")]
    assert np.array_equal(ref["id"], got["id"]) and np.array_equal(ref["id"], np.arange(1674))
    assert np.abs(got["x"] - ref["x"]).max() < 1e-9
    assert np.abs(got["v"] - ref["v"]).max() < 1e-9
    assert np.allclose(got["energy"], ref["energy"], rtol=1e-9, atol=0)


def test_column_restart_is_bit_for_bit(mid_collapse):
    """The predicted velocities the dashpots saw are part of the checkpoint: the run
    restarted from step 20000 is bit for bit the straight one, whose checkpoint at step
    20000 did not change it either (a run without checkpoints agrees to round-off)."""
    straight = column(mid_collapse / "straight", 1, 20200, every=20000)
    plain = column(mid_collapse / "plain", 1, 20200)
    assert np.abs(plain["x"] - straight["x"]).max() < 1e-12
    restarted = column(mid_collapse / "again", 1, 20200,
                       restart=mid_collapse / "start" / "checkpoint.h5")
    assert np.array_equal(straight["x"], restarted["x"])
    assert np.array_equal(straight["v"], restarted["v"])


def _fused_or_not(ckpt, fuses, sets, run):
    """The collapsing column restarted from ``ckpt`` on one rank, its steps made in
    compiled calls of many steps (``Model.fused_steps``) or one by one; ``run(sim)`` runs
    it. Returns what is compared, by id, and the time spent in the compiled calls."""
    cfg = config.load(JOBS / "granular_column.toml",
                      ["run.time=0.0", "run.thermo_every=170", *sets])
    sim = Simulation(cfg, out=None, restart=ckpt)
    sim.model.fuses = fuses
    called = []
    sim.add_callback(lambda s, p, row: called.append((s.step, row.values["ke"])), every=333,
                     particles=None)
    run(sim)
    p, order = sim.p, np.argsort(sim.p.id[:sim.p.n_local])
    state = {k: getattr(p, k)[:p.n_local][order] for k in ("x", "v", "vt", "f")}
    rows = [(t.step, t.time, t.values["ke"], t.values["pe"], t.values["contacts"],
             t.values["overlap"]) for t in sim.history]
    return state, rows, called, sim.builds_total, sim.step, sim.time, sim.timers.t["fused"]


@pytest.mark.parametrize("sets, run", [
    ((), lambda sim: sim.run(1500).run(700)),
    (("neighbor.every=9", "neighbor.check=false"), lambda sim: sim.run(1200)),
    ((), lambda sim: sim.run(None, until=sim.time + 900.5 * sim.dt)),
])
def test_steps_in_one_compiled_call_are_the_steps_one_by_one(mid_collapse, sets, run):
    """Many steps in one compiled call are the engine's steps to the bit: positions,
    velocities, predicted velocities and forces by id, every thermo row, the callbacks
    and the rebuilds (a call leaves the step that moved a grain skin/2 to the engine
    after its first half), with rebuilds on a period, and to a time."""
    ckpt = mid_collapse / "start" / "checkpoint.h5"
    one = _fused_or_not(ckpt, False, sets, run)
    many = _fused_or_not(ckpt, True, sets, run)
    assert one[-1] == 0.0 < many[-1]  # (the compiled calls ran, and only when asked)
    for k in one[0]:
        assert np.array_equal(one[0][k], many[0][k]), k
    assert one[1:-1] == many[1:-1]
    assert one[3] > 5 and len(one[2]) >= 2  # rebuilds and callbacks in between


@pytest.mark.parametrize("nranks, grid, sets", [
    (2, "[1, 1, 2]", ()),
    (3, "[1, 1, 3]", ("neighbor.every=9", "neighbor.check=false")),
    (2, "[1, 2, 1]", ()),  # (periodic y cut in two: two messages each way, MPI_Waitall)
    (3, "[3, 1, 1]", ()),
])
def test_compiled_calls_of_steps_on_several_ranks_are_the_steps_one_by_one(
        mid_collapse, tmp_path, nranks, grid, sets):
    """On 2 and 3 ranks too, the compiled calls (which replay the halo's messages and
    reduce the step's stop over ranks themselves) are the engine's steps to the bit, by
    id: positions, velocities, predicted velocities, forces, every thermo row, the
    callbacks and the rebuilds."""
    out = tmp_path / "fused.npz"
    r = run_parallel("fused_or_not.py", [mid_collapse / "start" / "checkpoint.h5", out, 1200,
                                         grid, *sets], nranks, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    got = np.load(out)
    assert got["one_fused"] == 0.0 < got["many_fused"]  # (the compiled calls ran)
    assert np.array_equal(got["one_id"], np.arange(1674))
    for k in ("id", "x", "v", "vt", "f", "rows", "called", "builds", "step"):
        assert np.array_equal(got[f"one_{k}"], got[f"many_{k}"]), k
    assert got["one_builds"] > 5 and len(got["one_called"]) >= 2


@pytest.mark.parametrize("nranks, grid", [(2, "[1, 1, 2]"), (3, "[3, 1, 1]")])
def test_a_fault_in_a_compiled_call_on_several_ranks_stops_every_rank_as_step_by_step(
        mid_collapse, tmp_path, nranks, grid):
    """A NaN velocity on the rank that holds grain 5, met inside a compiled call: every
    rank leaves the call at the same step and stops with the message and at the step of
    the steps one by one, none waiting for the others."""
    out = tmp_path / "fault.json"
    r = run_parallel("fused_fault.py", [mid_collapse / "start" / "checkpoint.h5", out, grid],
                     nranks, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    one, many = json.loads(out.read_text())
    assert "non-finite position of particle 5 at step 20401" in one["message"]
    assert many["message"] == one["message"]
    assert many["steps"] == one["steps"] == [20401] * nranks
    assert not one["fused"] and many["fused"]


def _spoil(field, value):
    """A callback (every 400 steps) that puts ``value`` into grain 5's ``field``."""
    def spoil(sim, particles, row):
        row5 = int(np.flatnonzero(sim.p.id[:sim.p.n_local] == 5)[0])
        getattr(sim.p, field)[row5] = value(sim.p)
    return spoil


@pytest.mark.parametrize("field, value, words", [
    ("v", lambda p: np.nan, "non-finite position of particle 5 at step 20401"),
    ("f", lambda p: np.inf, "non-finite force on particle 5 at step 20400"),
])
def test_a_fault_in_a_compiled_call_of_steps_stops_as_step_by_step(mid_collapse, field, value,
                                                                   words):
    """The compiled call leaves a faulty step to the engine, which stops with the same
    message at the same step (the column restarts at step 20000; the callback spoils a
    grain at step 20400, after 399 steps in compiled calls)."""
    messages = []
    for fuses in (False, True):
        cfg = config.load(JOBS / "granular_column.toml", ["run.time=0.0"])
        sim = Simulation(cfg, out=None, restart=mid_collapse / "start" / "checkpoint.h5")
        sim.model.fuses = fuses
        sim.add_callback(_spoil(field, value), every=400, particles=None)
        with pytest.raises(UserError) as e:
            sim.run(1000)
        messages.append((str(e.value), sim.step, sim.timers.t["fused"] > 0))
    assert messages[0][:2] == messages[1][:2] and words in messages[0][0], messages
    assert not messages[0][2] and messages[1][2]


@pytest.mark.slow
def test_column_job_comes_to_rest_on_2_ranks(tmp_path):
    r = run_python(["-m", "dd_sph", "run", JOBS / "granular_column.toml", "--set",
                    f"output.dir=\"{tmp_path}\"", "--set", "output.every=0"], 2, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = np.genfromtxt(tmp_path / "thermo.csv", delimiter=",", names=True)
    assert rows["time"][-1] == pytest.approx(config.load(JOBS / "granular_column.toml").run.time)
    assert rows["ke"][-1] < 1e-6 * rows["ke"].max(), (rows["ke"][-1], rows["ke"].max())
    with h5py.File(tmp_path / "checkpoint.h5", "r") as f:
        x, radius = f["particles/x"][:], f["particles/radius"][:]
    assert np.all(x[:, 2] - radius > -0.02 * radius)  # nobody sinks into the floor
    assert np.all(x[:, 2] < 0.05)  # the column came down


# -------------------------------------------------------------------- bad inputs
GRAIN_JOB = str(JOBS / "granular_column.toml")


@pytest.mark.parametrize("override, words", [
    (["granular.model=\"hook\""], ["granular.model = 'hook'", "'hooke', 'hertz'"]),
    (["granular.stiffness=5.0"], ["granular.stiffness belongs to model = 'hooke'"]),
    (["granular.dissipation=1e-6"], ["granular.dissipation and granular.restitution are both given"]),
    (["granular.restitution=1.5"], ["granular.restitution = 1.5", "[0.05, 1]"]),
    (["granular.poisson=0.5"], ["granular.poisson = 0.5", "[0, 0.5)"]),
    (["grains.radius=[0.002, 0.001]"], ["grains.radius = [0.002, 0.001]", "smallest <= largest"]),
    (["grains.spacing=0.002"], ["grains.spacing = 0.002", "less than the largest diameter"]),
    (["grains.jitter=2.0"], ["grains.jitter = 2.0", "[0, 1]"]),
    (["grains.blocks=[]"], ["neither [[grains.blocks]] nor grains.positions"]),
    (["grains.blocks=[{lo=[0,0,0], hi=[0.01,0.01,0.01]}, {lo=[0.005,0,0], hi=[0.02,0.01,0.01]}]"],
     ["grains.blocks[1] overlaps grains.blocks[0]"]),
    (["grains.positions=[[0.04, 0.005, 0.0005]]"], ["grain 1674", "overlaps the wall at z-"]),
    (["grains.positions=[[0.0012, 0.0012, 0.0012]]"], ["grain 1674", "overlaps grain 0"]),
    (["grains.positions=[[0.04, 0.005, 0.05]]", "grains.radii=[0.001, 0.001]"],
     ["grains.radii has 2 entries", "grains.positions has 1"]),
    (["grains.positions=[[0.04, 0.005, 0.2]]"], ["particle 1674", "outside the box"]),
    (["box.edges=[0.004, 0.0152, 0.1]"], ["outside the box"]),
    (["thermostat.kind=\"bussi\""], ["granular runs have no thermostat"]),
    (["lj.shift=true"], ["[lj] and [granular] are given"]),
    (["system.lattice=\"fcc\""], ["[system] does not belong to a granular job"]),
    (["box.periodic=[true, true, true]"], ["only acts along periodic axes (z)", "fall forever"]),
    (["grains.blocks[0].hi=[0.002, 0.0152, 0.0785]"], ["grains.blocks[0]", "at least the spacing"]),
    (["grains.positions=[[0.04, 0.005, 0.05]]", "grains.radii=[-0.001]"],
     ["grains.radii[0] = -0.001: must be > 0"]),
    (["granular.young=0.0"], ["granular.young = 0.0: must be > 0"]),
    (["neighbor.every=0"], ["neighbor.every = 0: must be >= 1"]),
    (["sph.k=400.0", "lj.shift=true"], ["[lj], [sph], [granular] are given"]),
])
def test_bad_granular_input_is_refused_with_a_message(capsys, override, words):
    argv = ["run", GRAIN_JOB, "--set", "output.dir=\"\"", "--set", "output.every=0",
            "--set", "checkpoint.every=0"] + [a for o in override for a in ("--set", o)]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("tables, words", [
    ({"grains": {"positions": [[0.1, 0.1, 0.1]]}, "box": {"edges": [1.0, 1.0, 1.0]}},
     r"\[grains\] belongs to granular jobs"),
    ({"granular": {}, "box": {"edges": [1.0, 1.0, 1.0]}}, r"\[granular\] needs \[grains\]"),
    ({"granular": {}, "grains": {"positions": [[0.1, 0.1, 0.1]]}},
     "box.edges is missing: a granular job needs the box size"),
])
def test_a_granular_job_without_its_sections_is_refused(tables, words):
    with pytest.raises(config.ConfigError, match=words):
        config.from_dict(tables)


def test_a_grain_thrown_through_a_wall_is_named():
    cfg = config.from_dict({
        "granular": {"model": "hooke", "stiffness": 1.0, "gravity": [0.0, 0.0, 0.0]},
        "grains": {"positions": [[0.005, 0.005, 0.005]], "velocities": [[0.0, 0.0, -50.0]]},
        "box": {"edges": [0.01, 0.01, 0.01], "periodic": [True, True, False]},
        "integrator": {"dt": 1e-5}})
    with pytest.raises(UserError, match=r"particle 0 crossed the wall at z- at step"):
        Simulation(cfg, out=None).run(100)
