"""The benchmark harness completes at its smoke size and writes a table that reads back."""
import json
import math
import os
import subprocess
import sys

import pytest


@pytest.mark.timeout(600)
def test_bench_smoke_run_writes_valid_json(tmp_path):
    out = tmp_path / "bench.json"
    # env: Python's copy of the environment, without what MPI_Init (run by other test
    # modules in this process) set underneath it, which would make the children's fail
    r = subprocess.run([sys.executable, "-m", "dd_sph.bench", "--tiny", "--json", str(out)],
                       capture_output=True, text=True, timeout=600, env=dict(os.environ))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "s/atom-step" in r.stdout and "JIT compile" in r.stdout
    result = json.loads(out.read_text())
    cases = {(row["case"].split()[0], row["ranks"], row["threads"]) for row in result["rows"]}
    grids = {tuple(row["grid"]) for row in result["rows"]
             if row["case"].startswith("lj") and row["ranks"] == 2}
    assert grids == {(2, 1, 1), (1, 2, 1)}  # the 2-rank rows as slabs and as [1, 2, 1]
    assert {("lj", 1, 1), ("lj", 1, 2), ("lj", 2, 1), ("sph", 1, 1), ("sph", 2, 1),
            ("granular", 1, 1), ("granular", 2, 1)} <= cases
    for row in result["rows"]:
        assert row["natoms"] > 0 and row["steps"] > 0
        assert row["s_per_step"] > 0 and row["rss_per_atom"] > 0
        # a ratio of two timings on a shared machine: only its sign and finiteness are facts
        assert math.isfinite(row["efficiency"]) and row["efficiency"] > 0
        assert abs(sum(row["breakdown"].values()) - 100.0) < 1.0
    assert result["compile"]["cold"] > 0 and result["compile"]["warm"] > 0


@pytest.mark.parametrize("args, words", [
    (["--lammps", "/no/such/lmp"], ["--lammps /no/such/lmp: no such file"]),
    (["--repeat", "0"], ["--repeat 0", ">= 1"]),
])
def test_bench_bad_options_stop_with_a_message(capsys, args, words):
    from dd_sph.bench import main

    assert main(["--tiny", *args]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err


def test_efficiency_is_the_one_worker_time_over_workers_times_the_time():
    from dd_sph.bench import _efficiencies

    rows = [{"case": "a", "ranks": 1, "threads": 1, "s_per_step": 4.0},
            {"case": "a", "ranks": 2, "threads": 1, "s_per_step": 2.5},
            {"case": "a", "ranks": 1, "threads": 2, "s_per_step": 2.0},
            {"case": "b", "ranks": 2, "threads": 1, "s_per_step": 1.0}]  # no 1 x 1 row
    _efficiencies(rows)
    assert [r.get("efficiency") for r in rows] == [1.0, 0.8, 1.0, None]
