"""The benchmark harness: its arithmetic on hand-made records, its option errors, the
parsing of LAMMPS' and PySPH's output, and a short smoke run that writes JSON."""
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dd_sph import bench
from dd_sph.bench import (UserError, _efficiencies, _percent, _ratio, _spread, cases, lammps_packages,
                          lammps_variants, main, run_pysph, select, summarize)


def _record(s, pair):
    return {"natoms": 10, "steps": 5, "grid": [1, 1, 1], "loop": 50 * s, "s_per_step": s,
            "steps_per_s": 1 / s, "rss": 1000 * s, "rss_per_atom": 100 * s, "builds": 1,
            "breakdown": {"pair": pair, "neigh": 0.0, "comm": 0.0, "other": 100.0 - pair,
                          "output": 0.0}}


@pytest.mark.timeout(120)
def test_bench_smoke_run_writes_valid_json(tmp_path):
    """Two cases (one on 2 ranks) twice each: the repeats, medians and spreads in the JSON."""
    out = tmp_path / "bench.json"
    # env: Python's copy of the environment, without what MPI_Init (run by other test
    # modules in this process) set underneath it, which would make the children's fail
    r = subprocess.run([sys.executable, "-m", "dd_sph.bench", "--tiny", "--repeats", "2",
                        "--only", "lj in.lj 2048 1x1,granular column 2x1", "--json", str(out)],
                       capture_output=True, text=True, timeout=120, env=dict(os.environ))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "s/atom-step (min-max)" in r.stdout and "medians of 2 runs" in r.stdout
    result = json.loads(out.read_text())
    assert result["compile"] is None and result["repeats"] == 2
    lj, grains = result["rows"]
    assert (lj["case"], lj["ranks"], grains["case"], grains["ranks"]) == ("lj in.lj 2048", 1,
                                                                          "granular column", 2)
    for row in result["rows"]:
        assert len(row["repeats"]) == 2 and row["natoms"] > 0 and row["steps"] > 0
        s = sorted(rep["s_per_step"] for rep in row["repeats"])
        assert row["spread"] == s and math.isclose(row["s_per_step"], sum(s) / 2)
        assert row["rss_per_atom"] > 0 and abs(sum(row["breakdown"].values()) - 100.0) < 1.0
        for a in row["anchors"]:  # LAMMPS, where this machine has it
            assert "missing" in a or len(a["repeats"]) == 2 and a["ratio"] > 0
    # a ratio of two timings on a shared machine: only its sign and finiteness are facts
    assert lj["efficiency"] == 1.0 and "efficiency" not in grains  # no 1 x 1 run of it
    assert "rss_above_small_per_atom" in lj and "rss_above_small_per_atom" not in grains


@pytest.mark.parametrize("args, words", [
    (["--lammps", "/no/such/lmp"], ["--lammps /no/such/lmp: no such file"]),
    (["--pysph", "/no/such/python"], ["--pysph /no/such/python: no such file"]),
    (["--repeats", "0"], ["--repeats 0", ">= 1"]),
    (["--only", "lj,nothing"],
     ["--only lj,nothing: 'nothing' matches no case", "lj in.lj 2048 1x1"]),
    (["--only", ","], ["matches no case"]),
])
def test_bench_bad_options_stop_with_a_message(capsys, args, words):
    assert main(["--tiny", *args]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err


def test_only_keeps_the_cases_that_contain_a_pattern_at_a_word_start():
    keys = ["lj in.lj 2048 1x1", "lj in.lj check 2048 1x1", "sph dam break 2x1",
            "pysph dam break 1x2", "jit compile"]
    assert select(keys, None) == keys
    assert select(keys, "pysph") == ["pysph dam break 1x2"]
    assert select(keys, " lj in.lj 2048, jit") == ["lj in.lj 2048 1x1", "jit compile"]
    assert select(keys, "sph") == ["sph dam break 2x1"]  # (not pysph)
    assert select(keys, "dam break,check") == keys[1:4]
    with pytest.raises(UserError, match="'ysph' matches no case"):
        select(keys, "ysph")
    with pytest.raises(UserError, match="'granular' matches no case"):
        select(keys, "lj,granular")


def test_a_row_is_the_median_of_its_repeats_and_of_the_ratios_to_its_anchor():
    runs = [_record(3.0, 30.0), _record(1.0, 10.0), _record(2.0, 20.0)]
    lammps = [{"s_per_step": s, "natoms": 10} for s in (2.0, 2.0, 1.0)]
    row = summarize("lj", 1, 1, runs, [("LAMMPS", lammps, None),
                                       ("LAMMPS -sf opt", [], "this lmp has no OPT package")])
    assert (row["s_per_step"], row["spread"], row["steps_per_s"]) == (2.0, [1.0, 3.0], 0.5)
    # the breakdown and memory of the median run; every run kept
    assert row["breakdown"]["pair"] == 20.0 and row["rss"] == 2000.0 and row["repeats"] == runs
    plain, opt = row["anchors"]
    assert (plain["s_per_step"], plain["spread"]) == (2.0, [1.0, 2.0])
    assert (plain["ratio"], plain["ratio_spread"]) == (1.5, [0.5, 2.0])  # of 1.5, 0.5, 2
    assert plain["repeats"] == lammps
    assert opt == {"label": "LAMMPS -sf opt", "missing": "this lmp has no OPT package"}
    two = summarize("sph", 2, 1, [_record(4.0, 40.0), _record(1.0, 10.0)])
    assert (two["s_per_step"], two["spread"]) == (2.5, [1.0, 4.0])
    assert two["breakdown"]["pair"] == 10.0 and two["anchors"] == []  # the lower middle run


def test_the_table_prints_the_spread_beside_the_median():
    assert _spread(3.37e-7, [3.30e-7, 3.52e-7]) == "3.37e-07 (3.30-3.52)"
    assert _spread(1.0e-6, [9.9e-7, 1.2e-6]) == "1.00e-06 (0.99-1.20)"
    assert _ratio(0.98, [0.95, 1.02]) == "0.98 (0.95-1.02)"


def test_efficiency_is_the_one_worker_time_over_workers_times_the_time():
    rows = [{"case": "a", "ranks": 1, "threads": 1, "s_per_step": 4.0},
            {"case": "a", "ranks": 2, "threads": 1, "s_per_step": 2.5},
            {"case": "a", "ranks": 1, "threads": 2, "s_per_step": 2.0},
            {"case": "b", "ranks": 2, "threads": 1, "s_per_step": 1.0}]  # no 1 x 1 row
    _efficiencies(rows)
    assert [r.get("efficiency") for r in rows] == [1.0, 0.8, 1.0, None]
    # with repeats taken in turn: the efficiency of each pair of repeats, then their median
    one, two = [{"s_per_step": s} for s in (4.0, 6.0, 5.0)], [{"s_per_step": s}
                                                             for s in (2.5, 2.5, 5.0)]
    rows = [{"case": "a", "ranks": 1, "threads": 1, "s_per_step": 5.0, "repeats": one},
            {"case": "a", "ranks": 1, "threads": 2, "s_per_step": 2.5, "repeats": two}]
    _efficiencies(rows)
    assert (rows[1]["efficiency"], rows[1]["efficiency_spread"]) == (0.8, [0.5, 1.2])
    assert _percent(0.8, [0.5, 1.2]) == "80% (50-120)"


def test_the_layouts_of_a_case_run_in_turn(monkeypatch):
    """Repeat k of every layout of a case (each with its anchors right after) before
    repeat k + 1 of any: a change of load on the machine falls on all of them alike."""
    order = []

    def case(name, ranks, threads, anchors=()):
        def run():
            order.append(f"{name} {ranks}x{threads}")
            return _record(1.0, 50.0)
        anchors = [(label, lambda label=label: order.append(label) or {"s_per_step": 1.0,
                                                                      "natoms": 10}, None)
                   for label in anchors]
        return bench.Case(name, ranks, threads, run, anchors)

    selected = [case("sph", 1, 1), case("sph", 1, 2, ["PySPH"]), case("grains", 1, 1)]
    rows = bench.measure(selected, 2)
    assert order == ["sph 1x1", "sph 1x2", "PySPH", "sph 1x1", "sph 1x2", "PySPH",
                     "grains 1x1", "grains 1x1"]
    assert [(r["case"], r["threads"]) for r in rows] == [("sph", 1), ("sph", 2), ("grains", 1)]
    assert rows[1]["efficiency"] == 0.5 and len(rows[1]["anchors"][0]["repeats"]) == 2


def test_lammps_variants_follow_the_layout_and_the_installed_packages(tmp_path):
    lmp = tmp_path / "lmp"
    lmp.write_text("#!/bin/sh\nprintf 'Large-scale ...\\n\\nInstalled packages:\\n\\n"
                   "KSPACE MANYBODY OPT\\nRIGID\\n\\nList of individual style options'\n")
    lmp.chmod(0o755)
    packages = lammps_packages(lmp)
    assert packages == {"KSPACE", "MANYBODY", "OPT", "RIGID"}
    assert lammps_variants(1, 1, packages) == [("LAMMPS", None, None),
                                               ("LAMMPS -sf opt", "opt", None)]
    assert lammps_variants(2, 1, packages) == [("LAMMPS", None, None)]
    assert lammps_variants(1, 2, packages) == [
        ("LAMMPS -sf omp -pk omp 2", "omp", "this lmp has no OPENMP package")]


def test_pysph_time_is_per_particle_and_force_evaluation(tmp_path):
    """Two evaluations per EPEC step, over all particles; the initial one is left out."""
    python = tmp_path / "python"
    python.write_text("#!/bin/sh\ncat <<'END'\nSetup took: 9.5 secs\n---\nNo of particles:\n"
                      "  fluid: 100\n  boundary: 40\n  obstacle: 10\n  Total: 150\n---\n"
                      "Run took: 2.1 secs\nEND\nmkdir -p pysph\n"
                      "echo '0,0,Integrator.initial_acceleration,1,0.35' "
                      "> pysph/profile_info.csv\n")
    python.chmod(0o755)
    rec = run_pysph(python, 0.05, 3, 1, tmp_path)
    assert (rec["natoms"], rec["fluid"], rec["evaluations"], rec["setup"]) == (150, 100, 6, 9.5)
    assert math.isclose(rec["s_per_step"], (2.1 - 0.35) / (150 * 6))


def test_the_cases_and_their_anchors(tmp_path):
    lmp = tmp_path / "lmp"
    lmp.write_text("#!/bin/sh\nprintf 'Installed packages:\\n\\nOPT\\n\\n'\n")
    lmp.chmod(0o755)
    todo = cases(True, lmp, tmp_path / "python", tmp_path)
    anchors = {c.key: [(label, why) for label, _, why in c.anchors] for c in todo}
    assert anchors["lj in.lj 2048 1x1"] == [("LAMMPS", None), ("LAMMPS -sf opt", None)]
    assert anchors["lj in.lj check 2048 1x2"] == [
        ("LAMMPS -sf omp -pk omp 2", "this lmp has no OPENMP package")]
    assert [c.key for c in todo].count("lj in.lj 2048 2x1") == 2  # on two grids
    assert anchors["pysph dam break 1x1"] == [("PySPH", None)]
    assert anchors["pysph dam break 1x2"] == [("PySPH --openmp", None)]
    assert anchors["sph dam break 2x1"] == [] and "pysph dam break 1x1" not in {
        c.key for c in cases(True, None, None, tmp_path)}


def test_saved_results_are_named_by_date_and_commit(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "ROOT", tmp_path)
    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    result = {"commit": "abc1234", "rows": []}
    first, second = bench.save("table", result), bench.save("table", result)
    day = time.strftime("%Y-%m-%d")
    assert (first, second) == (f"{tmp_path}/benchmarks/results/{day}-abc1234",
                               f"{tmp_path}/benchmarks/results/{day}-abc1234-2")
    assert Path(first + ".txt").read_text() == "table\n"
    assert json.loads(Path(second + ".json").read_text()) == result
