"""Load balancing: cut planes that follow the particles, on 1, 2 and 3 ranks."""
import json

import numpy as np
import pytest

from dd_sph.balance import balanced_bounds, climbed_planes, widened
from test_decomposition import LJ, min_image, run

BALANCED = {"mode": "count", "every": 1}  # rebalance at every rebuild


class AllRanks:
    """The reductions of ``size`` ranks when this process holds every particle: the sums
    and maxima over ranks are then the values themselves."""

    def __init__(self, size):
        self.size = size

    def sum(self, value):
        return value

    def sum_array(self, a):
        return np.array(a, dtype=np.float64)

    def max_array(self, a):
        return np.array(a, dtype=np.float64)


def test_cuts_split_a_crowd_into_equal_counts_between_particles():
    xs = np.sort(np.random.default_rng(1).uniform(0.0, 1.0, 30000))  # a crowd in [0, 1)
    b = balanced_bounds(AllRanks(3), xs, 1.0, len(xs), 0.0, 10.0, 0.1, 3)
    assert b[0] == 0.0 and b[-1] == 10.0
    counts = np.diff(np.searchsorted(xs, b))
    assert counts.tolist() == [10000, 10000, 10000]
    assert not np.isin(b, xs).any()  # no particle sits on a bound


def test_cuts_fall_in_the_middle_between_lattice_planes():
    """Planes of 100 particles at 0, 0.5, .., 4.5; shares of 1000/3: the first cut goes
    after 400 particles (300 would be short), midway between the planes at 1.5 and 2."""
    xs = np.repeat(0.5 * np.arange(10), 100)
    b = balanced_bounds(AllRanks(3), xs, 1.0, len(xs), 0.0, 5.0, 0.1, 3)
    assert b.tolist() == [0.0, 1.75, 3.25, 5.0]


def test_slabs_are_never_narrower_than_the_ghost_width():
    xs = np.linspace(0.0, 0.01, 900)  # everything in one hundredth of the box
    b = balanced_bounds(AllRanks(3), xs, 1.0, len(xs), 0.0, 10.0, 1.0, 3)
    assert b.tolist() == [0.0, 1.0, 2.0, 10.0]
    assert widened([0.0, 9.9, 9.95, 10.0], 1.0).tolist() == [0.0, 8.0, 9.0, 10.0]
    assert widened([0.0, 3.0, 7.0, 10.0], 1.0).tolist() == [0.0, 3.0, 7.0, 10.0]  # untouched


def brick_works(work, planes):
    """Numpy only: the sum of the histogram over each brick between the planes."""
    out = np.zeros([len(p) - 1 for p in planes])
    for b in np.ndindex(*out.shape):
        out[b] = work[tuple(slice(planes[d][b[d]], planes[d][b[d] + 1]) for d in range(3))].sum()
    return out


def a_spreading_flow(n=64):
    """A column at the left, a layer along the bottom, a sparse rest: the work of a
    dam break that is not a product of its x and y marginals."""
    w = np.full((n, n, 1), 0.2)
    w[: n // 5, : 4 * n // 5] += 3.0
    w[:, : n // 8] += 2.0
    return w * (1.0 + 0.3 * np.random.default_rng(5).random(w.shape))


def test_two_planes_are_placed_where_every_placement_would_be_worse():
    """2 x 2 x 1: the climbed planes against all 63 x 63 placements on the bins."""
    work = a_spreading_flow()
    planes = climbed_planes(work, (2, 2, 1))
    best = min(brick_works(work, [[0, i, 64], [0, j, 64], [0, 1]]).max()
               for i in range(1, 64) for j in range(1, 64))
    assert brick_works(work, planes).max() == pytest.approx(best, rel=1e-12)
    marginal = [[0, 32, 64], [0, 32, 64], [0, 1]]  # (a lower bound on what they beat)
    assert best < 0.95 * brick_works(work, marginal).max()


@pytest.mark.parametrize("grid", [(3, 2, 1), (2, 2, 2), (4, 3, 1)])
def test_more_planes_beat_the_cuts_of_the_marginals(grid):
    work = a_spreading_flow(24) if grid[2] == 1 else np.tile(a_spreading_flow(24), (1, 1, 24))
    planes = climbed_planes(work, grid)
    total = work.sum()
    marginal = []
    for d in range(3):
        m = np.concatenate([[0.0], np.cumsum(work.sum(axis=tuple(e for e in range(3) if e != d)))])
        marginal.append([0, *np.searchsorted(m, total * np.arange(1, grid[d]) / grid[d]),
                         work.shape[d]])
    got, before = brick_works(work, planes), brick_works(work, marginal)
    assert got.sum() == pytest.approx(total) and all(np.all(np.diff(p) > 0) for p in planes)
    assert got.max() < before.max()


# ------------------------------------------------------- time weights, by hand
def cumulative_cuts(xs, ws, nranks, lo, hi):
    """Independent of dd_sph: the bounds that cut the cumulative weight of the particles
    (x sorted with numpy, each with its weight) into ``nranks`` equal shares; cut k goes
    after the first particle whose inclusive cumulative weight reaches k W / P, in the
    middle of the gap to the next larger x."""
    order = np.argsort(xs, kind="stable")
    xs, cum = np.asarray(xs, float)[order], np.cumsum(np.asarray(ws, float)[order])
    cuts = []
    for k in range(1, nranks):
        j = int(np.argmax(cum >= cum[-1] * k / nranks))
        cuts.append(0.5 * (xs[j] + xs[xs > xs[j]].min()))
    return [lo, *cuts, hi]


# 3 ranks, box [0, 12), equal slabs: rank 0 holds 40 particles at 0.05, 0.15, .., 3.95
# and timed 8 s (each weighs 0.2), rank 1 20 at 4.1, 4.3, .., 7.9 timed 1 s (0.05 each),
# rank 2 10 at 8.2, 8.6, .., 11.8 timed 1 s (0.1 each). W = 10, shares 10/3: by hand the
# first cut follows the 17th particle of rank 0 (17 x 0.2 = 3.4 >= 3.33 > 3.2) at 1.65,
# midway to 1.75; the second the 34th (6.8 >= 6.67 > 6.6) at 3.35, midway to 3.45.
# Weighed by count instead (70 particles): after the 24th (2.35 | 2.45) and the 47th
# (5.3 | 5.5), so ignoring the times moves both cuts.
THREE = {"x": [(0.05 + 0.1 * np.arange(40)).tolist(), (4.1 + 0.2 * np.arange(20)).tolist(),
               (8.2 + 0.4 * np.arange(10)).tolist()],
         "force_time": [8.0, 1.0, 1.0], "box": [0.0, 12.0], "bounds": [0.0, 4.0, 8.0, 12.0],
         "min_width": 0.5}
# 2 ranks, box [0, 10): rank 0 10 particles at 0.25, .., 4.75 timed 1 s (0.1 each), rank 1
# 40 at 5.0625, .., 9.9375 timed 3 s (0.075 each); W = 4, share 2: rank 0 gives 1, then 14
# of rank 1 (1.05 >= 1 > 0.975): the 14th is at 6.6875, the cut midway to 6.8125. By count:
# after the 25th of 50 (6.8125 | 6.9375).
TWO = {"x": [(0.25 + 0.5 * np.arange(10)).tolist(), (5.0625 + 0.125 * np.arange(40)).tolist()],
       "force_time": [1.0, 3.0], "box": [0.0, 10.0], "bounds": [0.0, 5.0, 10.0],
       "min_width": 0.5}
BY_HAND = {3: ([0.0, 1.70, 3.40, 12.0], [0.0, 2.40, 5.40, 12.0], 8.0 * 3 / 10, 40 * 3 / 70),
           2: ([0.0, 6.75, 10.0], [0.0, 6.875, 10.0], 3.0 * 2 / 4, 40 * 2 / 50)}


def balancer_calls(tmp_path, cases, nranks):
    """One Balancer call per case on ``nranks`` ranks (tests/mpi_scripts/bal_time_weights.py):
    the bounds after it, whether they moved, and the imbalance it measured."""
    from mpirun import run_parallel

    job = tmp_path / "cases.json"
    job.write_text(json.dumps(cases))
    return printed_result(run_parallel("bal_time_weights.py", [job], nranks, timeout=120))


def printed_result(r):
    """The JSON a finished MPI script printed on rank 0 after ``RESULT``."""
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.split("RESULT", 1)[1])


@pytest.mark.parametrize("nranks", [2, 3])
def test_time_weighted_cuts_follow_the_force_times_not_the_counts(tmp_path, nranks):
    """The Balancer on ranks with unequal per-particle costs (force time over count)
    against the cuts worked out by hand above and by ``cumulative_cuts``."""
    case = THREE if nranks == 3 else TWO
    idle = {**case, "force_time": [0.0] * nranks}  # nothing timed yet: counts stand in
    cases = [{**case, "mode": "time"}, {**case, "mode": "count"}, {**idle, "mode": "time"}]
    timed, counted, untimed = balancer_calls(tmp_path, cases, nranks)
    xs = np.concatenate(case["x"])
    per = [np.full(len(x), t / len(x)) for x, t in zip(case["x"], case["force_time"])]
    by_time, by_count, imb_time, imb_count = BY_HAND[nranks]
    lo, hi = case["box"]
    assert cumulative_cuts(xs, np.concatenate(per), nranks, lo, hi) == pytest.approx(by_time)
    assert cumulative_cuts(xs, np.ones(len(xs)), nranks, lo, hi) == pytest.approx(by_count)
    # the cuts are midpoints of float64 neighbours: exact to a rounding of the box edge
    assert timed["moved"] and timed["bounds"] == pytest.approx(by_time, rel=0, abs=1e-14)
    assert timed["imbalance"] == pytest.approx(imb_time, rel=1e-12)  # work under old bounds
    assert counted["bounds"] == pytest.approx(by_count, rel=0, abs=1e-14)
    assert counted["imbalance"] == pytest.approx(imb_count, rel=1e-12)
    assert untimed["bounds"] == pytest.approx(by_count, rel=0, abs=1e-14)


@pytest.mark.parametrize("nranks", [2, 3])
def test_cost_weighted_cuts_share_each_ranks_time_by_its_particles_pairs(tmp_path, nranks):
    """``cost``: each particle weighs its rank's force time times (1 + its pairs) over the
    rank's sum of (1 + pairs), against ``cumulative_cuts`` of those weights (numpy only);
    particles with no pairs (walls among walls) weigh little, so the cuts differ from the
    time-weighted ones; before any time is measured the weights are 1 + pairs (with
    ``time`` too), which ``pairs`` takes always."""
    case = THREE if nranks == 3 else TWO
    rng = np.random.default_rng(7)
    pairs = [np.where(rng.random(len(x)) < 0.3, 0, rng.integers(20, 60, len(x))).tolist()
             for x in case["x"]]
    cases = [{**case, "mode": "cost", "pairs": pairs},
             {**case, "mode": "cost", "pairs": pairs, "force_time": [0.0] * nranks},
             {**case, "mode": "time"}, {**case, "mode": "pairs", "pairs": pairs},
             {**case, "mode": "time", "pairs": pairs, "force_time": [0.0] * nranks}]
    cost, untimed, timed, by_pairs, time_untimed = balancer_calls(tmp_path, cases, nranks)
    xs = np.concatenate(case["x"])
    share = [1.0 + np.array(n, float) for n in pairs]
    w = np.concatenate([t * s / s.sum() for s, t in zip(share, case["force_time"])])
    lo, hi = case["box"]
    want = cumulative_cuts(xs, w, nranks, lo, hi)
    assert cost["moved"] and cost["bounds"] == pytest.approx(want, rel=0, abs=1e-12)
    assert cost["bounds"] != pytest.approx(timed["bounds"], rel=0, abs=1e-6)
    # the imbalance of the old bounds (equal slabs hold each rank's particles): T_r / mean
    assert cost["imbalance"] == pytest.approx(max(case["force_time"]) * nranks
                                              / sum(case["force_time"]), rel=1e-12)
    want = cumulative_cuts(xs, np.concatenate(share), nranks, lo, hi)
    assert untimed["bounds"] == pytest.approx(want, rel=0, abs=1e-12)
    # ``time`` before any time is measured (the set-up's second build) weighs 1 + pairs too
    assert time_untimed["bounds"] == pytest.approx(want, rel=0, abs=1e-12)
    # ``pairs``: 1 + pairs whatever the times (LAMMPS' weight neigh)
    assert by_pairs["moved"] and by_pairs["bounds"] == pytest.approx(want, rel=0, abs=1e-12)
    n = [np.sum(s) for s in share]
    assert by_pairs["imbalance"] == pytest.approx(max(n) * nranks / sum(n), rel=1e-12)


def test_weighted_work_histogram_sums_each_particles_weight_into_its_bin():
    from dd_sph.balance import work_histogram

    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 1.0, (2000, 3))
    w = rng.uniform(0.0, 5.0, len(x))
    got = work_histogram(x, [0.0] * 3, [1.0] * 3, (2, 2, 1), w)
    n = got.shape[0]
    i, j = (x[:, 0] * n).astype(int), (x[:, 1] * n).astype(int)
    want = np.zeros((n, n, 1))
    np.add.at(want, (i, j, 0), w)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
    assert np.array_equal(work_histogram(x, [0.0] * 3, [1.0] * 3, (2, 2, 1), 2.5),
                          2.5 * work_histogram(x, [0.0] * 3, [1.0] * 3, (2, 2, 1)))


def run_recorded(tmp_path, cfg, nranks, steps):
    """``run`` through run_and_dump.py record-cuts: also the x and bounds of every rebuild."""
    from mpirun import run_parallel

    job = tmp_path / "job.json"
    job.write_text(json.dumps(cfg))
    out = tmp_path / f"rec{nranks}.npz"
    r = run_parallel("run_and_dump.py", [job, out, steps, "record-cuts"], nranks)
    assert r.returncode == 0, r.stderr[-3000:]
    return dict(np.load(out))


def assert_count_cuts(got, nranks):
    """At every rebuild that rebalanced (by count), the bounds are the equal-count cuts of
    that rebuild's x with the gap rule (``cumulative_cuts``, numpy only), none narrowed by
    the ghost width; at the others they stayed. Returns how many rebuilds rebalanced."""
    xs = np.split(got["cut_x"], np.cumsum(got["cut_n"])[:-1])
    prev = None
    for x, b, moved in zip(xs, got["cut_bounds"], got["cut_moved"]):
        if moved:
            want = cumulative_cuts(x, np.ones(len(x)), nranks, b[0], b[-1])
            assert np.diff(want).min() > got["rlist"]  # the width rule did not act
            assert np.abs(b - want).max() < 1e-12 * (b[-1] - b[0]), (b, want)
        elif prev is not None:
            assert np.array_equal(b, prev)
        prev = b
    return int(got["cut_moved"].sum())


# ------------------------------------------------------------------------ on ranks
def crowd(balance):
    """900 elastic grains at rest in the first tenth of a periodic box 75 ghost widths long."""
    return {"granular": {"model": "hooke", "stiffness": 1000.0, "restitution": 0.9,
                         "gravity": [0.0, 0.0, 0.0]},
            "grains": {"radius": [0.001, 0.001], "blocks": [{"lo": [0.0, 0.0, 0.0],
                                                             "hi": [0.0189, 0.021, 0.021]}]},
            "box": {"edges": [0.189, 0.021, 0.021], "periodic": [True, True, True]},
            "run": {"thermo_every": 10}, "balance": balance}


def test_a_crowd_in_a_tenth_of_the_box_is_balanced_on_3_ranks(tmp_path):
    off = run(tmp_path, crowd({"mode": "off"}), 3, 20)
    on = run(tmp_path, crowd({"mode": "count"}), 3, 20)
    assert off["imbalance"].min() > 2.9  # rank 0 holds everything
    assert on["rebalances"] >= 1 and np.all(on["imbalance"] <= 1.10), on["imbalance"]
    assert on["bounds"][2] < 0.0189  # two cuts inside the crowd
    assert np.abs(on["x"] - off["x"]).max() < 1e-12  # the same run, however it is cut


DAM = {"sph": {"k": 400.0, "mu": 0.001, "gravity": [0.0, -9.81, 0.0]},
       "fluid": {"dx": 0.0028575, "blocks": [{"lo": [0, 0, 0], "hi": [0.05715, 0.1143, 0.0142875]}]},
       "box": {"edges": [0.28575, 0.142875, 0.0142875], "periodic": [False, False, True]},
       "run": {"thermo_every": 20}}


@pytest.fixture(scope="module")
def dam_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dam")
    cfg = {**DAM, "balance": BALANCED}
    return {n: run_recorded(tmp, cfg, n, 300) for n in (1, 2, 3)}  # (rebuilds from step ~100)


@pytest.mark.parametrize("nranks", [2, 3])
def test_balanced_dam_break_does_not_depend_on_rank_count(dam_runs, nranks):
    ref, got = dam_runs[1], dam_runs[nranks]
    # every rebuild rebalanced, each to the median cuts of its x (equal counts, gap rule)
    assert assert_count_cuts(got, nranks) == got["rebalances"] == len(got["cut_n"]) > 1
    assert np.array_equal(ref["id"], got["id"])  # (the script checks the id set at each rebuild)
    assert np.abs(got["x"] - ref["x"]).max() < 1e-9
    assert np.abs(got["v"] - ref["v"]).max() < 1e-9
    assert np.abs(ref["v"]).max() > 1e-3  # the column has started to fall
    if nranks == 3:  # rank 0 started with x < L/3: what lies past the second cut went two
        assert got["bounds"][2] < DAM["box"]["edges"][0] / 3  # slabs, a hop at a time


@pytest.fixture(scope="module")
def lj_balanced(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ljb")
    return {n: run_recorded(tmp, {**LJ, "balance": BALANCED}, n, 100) for n in (1, 2, 3)}


@pytest.mark.parametrize("nranks", [2, 3])
def test_balanced_lj_does_not_depend_on_rank_count(lj_balanced, nranks):
    ref, got = lj_balanced[1], lj_balanced[nranks]
    assert ref["builds"] > 2
    assert assert_count_cuts(got, nranks) == got["rebalances"] == len(got["cut_n"]) > 2
    assert np.abs(min_image(got["x"] - ref["x"], ref["edges"])).max() < 1e-9
    assert np.abs(got["v"] - ref["v"]).max() < 1e-9
    assert np.allclose(got["epair"], ref["epair"], rtol=1e-10, atol=0)


def test_dam_break_on_2_ranks_stays_balanced_only_with_balancing(tmp_path):
    """All the fluid starts in the left fifth of the tank and flows to the right."""
    long = {**DAM, "run": {"thermo_every": 50}}
    off = run(tmp_path, {**long, "balance": {"mode": "off"}}, 2, 1500)
    on = run_recorded(tmp_path, {**long, "balance": {"mode": "count"}}, 2, 1500)
    assert off["imbalance"].min() > 1.4  # rank 0: the fluid and its share of the walls
    # each rebalance (over the threshold 1.1 only) cut at the median x, in its gap
    assert assert_count_cuts(on, 2) == on["rebalances"] >= 2
    assert np.all(on["imbalance"] <= 1.10), on["imbalance"]


def test_dam_break_on_2x2x1_bricks_stays_balanced_with_cuts_along_x_and_y(tmp_path):
    """Four ranks: the planes along x and y follow the work, placed together on a histogram
    (cuts of the marginals alone reached 1.115 on this run); the column falls and spreads, and
    every thermo row stays within 1.10."""
    long = {**DAM, "run": {"thermo_every": 50}, "decomposition": {"grid": [2, 2, 1]}}
    off = run(tmp_path, {**long, "balance": {"mode": "off"}}, 4, 1500)
    on = run(tmp_path, {**long, "balance": {"mode": "count"}}, 4, 1500)
    assert on["grid"].tolist() == [2, 2, 1]
    assert off["imbalance"].min() > 1.6  # the fluid starts in the two left bricks
    assert on["rebalances"] >= 2 and np.all(on["imbalance"] <= 1.10), on["imbalance"]
    # (the script checked the id set at every rebuild; a splashing flow 1500 steps on is
    # not the same to round-off however it is cut: tests/test_grids.py compares 150 steps)


@pytest.mark.parametrize("mode", ["time", "cost", "pairs"])
def test_time_weights_balance_and_keep_the_id_set(tmp_path, mode):
    got = run(tmp_path, {**DAM, "balance": {"mode": mode, "threshold": 1.05}}, 2, 200)
    assert got["rebalances"] >= 1  # at set-up by count, then by the measured force time
    assert np.array_equal(np.sort(got["id"]), np.arange(got["natoms"]))


@pytest.mark.parametrize("mode", ["count", "pairs"])
def test_restart_of_a_balanced_run_is_bit_for_bit(tmp_path, mode):
    from test_output import dd_sph, final_state

    sets = [f'balance.mode="{mode}"', "balance.threshold=1.0", "balance.every=3"]
    dd_sph(tmp_path / "straight", 2, sets)
    dd_sph(tmp_path / "split", 2, [*sets, "run.steps=100"])
    dd_sph(tmp_path / "split", 2, sets, restart=tmp_path / "split" / "checkpoint.h5")
    xa, va, _ = final_state(tmp_path / "straight")
    xb, vb, _ = final_state(tmp_path / "split")
    assert np.array_equal(xa, xb) and np.array_equal(va, vb)
    assert ((tmp_path / "split" / "thermo.csv").read_text().splitlines()
            == (tmp_path / "straight" / "thermo.csv").read_text().splitlines())


RESTART_WIDER = """
import json, sys
import numpy as np
from dd_sph import config
from dd_sph.simulation import Simulation
raw = json.loads(sys.argv[1])
out = sys.argv[2]
raw["output"] = {"dir": out, "every": 0}
sim = Simulation(config.from_dict(raw), out=None)
sim.run(2).close()  # balanced at set-up, checkpoint at the end
raw["neighbor"] = {"skin": 0.005}  # the restart's ghost width (7 mm) exceeds the cut slabs
again = Simulation(config.from_dict(raw), out=None, restart=out + "/checkpoint.h5")
if again.comm.rank == 0:
    print("widths", np.diff(sim.decomposition.cuts[0]).min(), np.diff(again.decomposition.cuts[0]).min(), again.rlist)
"""


def test_a_restart_with_a_wider_ghost_layer_widens_the_checkpoints_slabs(tmp_path):
    from mpirun import run_python

    r = run_python(["-c", RESTART_WIDER, json.dumps(crowd({"mode": "count"})),
                    str(tmp_path)], 3)
    assert r.returncode == 0, r.stderr[-3000:]
    before, after, rlist = map(float, r.stdout.split("widths")[1].split())
    assert before < rlist <= after * (1 + 1e-12)


SLOW_BUILDS = """
import json, sys, time
from dd_sph import config
from dd_sph.simulation import Simulation
raw, slow = json.loads(sys.argv[1]), float(sys.argv[2])
sim = Simulation(config.from_dict(raw), out=None)
# rank 1's list builds take ``slow`` seconds more
sim.on_rebuild.append(lambda s: time.sleep(slow) if s.comm.rank == 1 else None)
sim.run(60)
counts = sim.comm.gather(sim.p.n_local)
if sim.comm.rank == 0:
    print("RESULT", json.dumps({"counts": counts, "rebalances": sim.balancer.count}))
"""


def test_time_weights_take_the_list_builds_work_too(tmp_path):
    """``time`` weighs each rank's force computation and list builds since the last
    rebuild (LAMMPS' weight time: Pair + Neigh): a rank whose builds take 50 ms more (a
    hook, which runs inside the build, against a few ms of work per build of 400 atoms)
    is given far fewer particles, down to the slab of the ghost width (170 of 800); by
    the force time alone it kept 370, 518 and 415 in three runs."""
    from mpirun import run_python

    cfg = {**LJ, "neighbor": {"skin": 0.3, "every": 5, "check": False},
           "balance": {"mode": "time", "threshold": 1.05}}
    got = printed_result(run_python(["-c", SLOW_BUILDS, json.dumps(cfg), "0.05"], 2,
                                    timeout=180))
    slow, other = got["counts"][1], got["counts"][0]
    assert got["rebalances"] >= 1 and slow < 0.6 * other, got


FUSES = """
import json, sys
from dd_sph import config
from dd_sph.simulation import Simulation
quiet = ['output.dir=""', "output.every=0", "checkpoint.every=0", "run.thermo_every=0"]
sim = Simulation(config.load(sys.argv[1], quiet + [f'balance.mode="{sys.argv[2]}"']), out=None)
sim.run(5)
if sim.comm.rank == 0:
    print("RESULT", json.dumps(sim.fuses))
"""


@pytest.mark.parametrize("mode, fuses", [("count", True), ("time", False), ("cost", False)])
def test_steps_are_not_fused_where_the_balance_times_the_forces(mode, fuses):
    """The granular column fuses its steps into compiled calls on 2 ranks, except where
    the balance weighs measured time (``time``, ``cost``): such a call's time holds its
    messages and waits, not the rank's force computation alone."""
    from mpirun import run_python
    from test_granular import JOBS

    r = run_python(["-c", FUSES, JOBS / "granular_column.toml", mode], 2, timeout=180)
    assert printed_result(r) is fuses
