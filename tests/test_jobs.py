"""Every case in jobs/ has a TOML and a .sh; each loads, validates and runs a few steps
through its .sh on 2 ranks (as a user would start it), writing its files."""
import os
import subprocess
from pathlib import Path

import pytest

from dd_sph import config

JOBS = Path(__file__).resolve().parents[1] / "jobs"
CASES = sorted(p.stem for p in JOBS.glob("*.toml"))


def test_the_cases_are_there():
    assert {"lj_melt", "lj_liquid_nvt", "hydrostatic_tank", "dam_break",
            "granular_column", "poiseuille", "couette"} <= set(CASES)
    assert (JOBS / "slurm_lj_melt.sbatch").exists()


@pytest.mark.parametrize("case", CASES)
def test_job_file_loads_and_has_a_runnable_script(case):
    cfg = config.load(JOBS / f"{case}.toml")  # validates
    assert cfg.output.dir
    sh = JOBS / f"{case}.sh"
    assert sh.exists() and os.access(sh, os.X_OK)
    assert f"jobs/{case}.toml" in sh.read_text()


@pytest.mark.parametrize("case", CASES)
def test_job_script_runs_a_few_steps_on_2_ranks(case, tmp_path):
    sets = ["run.time=0.0", "run.steps=3", "run.thermo_every=1", f'output.dir="{tmp_path}"',
            "output.every=3", "checkpoint.every=0"]
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    r = subprocess.run(["bash", str(JOBS / f"{case}.sh"), "--quiet",
                        *[a for s in sets for a in ("--set", s)]],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout == ""  # --quiet
    assert (tmp_path / "trajectory.0000.h5").exists() and (tmp_path / "checkpoint.h5").exists()
    assert len((tmp_path / "thermo.csv").read_text().splitlines()) == 1 + 4  # steps 0..3
