"""Faults end in one ``ERROR:`` line and exit status 2, within seconds, on every rank count:
an error only some ranks meet, files only some ranks see, a full disk, a read-only folder,
a folder in use, an earlier run's files, a killed launcher."""
import errno
import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from mpirun import MPI_ENV, SCRIPTS, mpiexec, run_python

JOBS = Path(__file__).resolve().parents[1] / "jobs"
SMALL = ["system.cells=[6, 5, 5]", "run.steps=40", "run.thermo_every=20"]


def sets(*items):
    return [a for s in items for a in ("--set", s)]


def dd_sph_run(folder, nranks=1, extra=(), restart=None, timeout=120):
    args = ["-m", "dd_sph", "run", JOBS / "lj_melt.toml", *sets(*SMALL, f'output.dir="{folder}"',
                                                                  *extra)]
    if restart:
        args += ["--restart", restart]
    return run_python(args, nranks, timeout=timeout)


def one_error(r):
    """The run stopped as a user error: status 2, an ERROR: line, no traceback."""
    assert r.returncode == 2, r.stderr[-3000:]
    assert "ERROR:" in r.stderr and "Traceback" not in r.stderr, r.stderr[-3000:]
    return r.stderr


def mpmd(first, second, argv, timeout=60):
    """Rank 0 started in ``first``, rank 1 in ``second`` (each sees its own folder only)."""
    env = dict(os.environ, **MPI_ENV)
    cmd = [mpiexec(), "-n", "1", "--wdir", str(first), sys.executable, "-m", "dd_sph", *argv,
           ":", "-n", "1", "--wdir", str(second), sys.executable, "-m", "dd_sph", *argv]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    return r, time.monotonic() - t0


# ------------------------------------------------------------------ errors on some ranks only
@pytest.fixture
def two_folders(tmp_path):
    a, b = tmp_path / "A", tmp_path / "B"
    a.mkdir()
    b.mkdir()
    (a / "job.toml").write_text((JOBS / "lj_melt.toml").read_text().replace(
        'dir = "output/lj_melt"', f'dir = "{tmp_path / "out"}"'))
    return a, b


def test_a_job_file_that_only_rank_0_sees_runs(two_folders):
    r, _ = mpmd(*two_folders, ["run", "job.toml", *sets(*SMALL)])
    assert r.returncode == 0, r.stderr[-3000:]


def test_a_job_file_that_rank_0_does_not_see_stops_every_rank(two_folders):
    a, b = two_folders
    r, seconds = mpmd(b, a, ["run", "job.toml", *sets(*SMALL)])
    assert "job file job.toml does not exist" in one_error(r) and seconds < 30


def test_a_checkpoint_only_rank_0_sees_restarts_and_one_it_does_not_see_stops(two_folders,
                                                                             tmp_path):
    a, b = two_folders
    r, _ = mpmd(a, b, ["run", "job.toml", *sets(*SMALL)])
    assert r.returncode == 0, r.stderr[-3000:]
    os.replace(tmp_path / "out" / "checkpoint.h5", a / "ck.h5")
    r, _ = mpmd(a, b, ["run", "job.toml", "--restart", "ck.h5", *sets(*SMALL, "run.steps=60")])
    assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(tmp_path / "out" / "checkpoint.h5", "r") as f:
        assert f.attrs["step"] == 60
    (b / "job.toml").write_text((a / "job.toml").read_text())  # now the job file, not ck.h5
    r, seconds = mpmd(b, a, ["run", "job.toml", "--restart", "ck.h5", *sets(*SMALL)])
    assert "ck.h5 does not exist" in one_error(r) and seconds < 30


RAISE_ON_RANK_1 = """
import sys
from dd_sph import config
from dd_sph.errors import UserError
from dd_sph.simulation import Simulation

cfg = config.load(sys.argv[1], sys.argv[2:])
sim = Simulation(cfg, out=None)

def refuse(s):
    if s.comm.rank == 1 and s.step >= 10:
        raise UserError("deliberate refusal on rank 1")

sim.on_rebuild.append(refuse)
try:
    sim.run(2000)
except UserError as e:
    sys.exit(2)
"""


def test_an_error_on_one_rank_alone_stops_the_job_within_seconds(tmp_path):
    script = tmp_path / "refuse.py"
    script.write_text(RAISE_ON_RANK_1)
    t0 = time.monotonic()
    r = run_python([script, JOBS / "lj_melt.toml", *SMALL, "neighbor.check=false",
                    "neighbor.every=5"], 2, timeout=90)
    assert time.monotonic() - t0 < 45  # (10 s of waiting for rank 0, plus start-up)
    err = one_error(r)
    assert "ERROR: deliberate refusal on rank 1 (met on rank 1 only" in err


@pytest.mark.parametrize("nranks", [1, 2])
def test_a_crash_in_native_code_prints_the_python_stack_and_ends_the_job(nranks):
    # (Python's faulthandler, installed before MPI_Init: Open MPI's own handler prints a
    # C backtrace only, and allocates, which can hang a rank whose heap is corrupt)
    r = run_python([SCRIPTS / "native_crash.py"], nranks, timeout=120)
    assert r.returncode != 0
    assert "Fatal Python error: Segmentation fault" in r.stderr, r.stderr[-3000:]
    assert "native_crash.py\", line 9" in r.stderr, r.stderr[-3000:]
    assert "Process received signal" not in r.stderr + r.stdout


LIST_OVERFLOW_ON_LAST_RANK = """
import sys
from mpi4py import MPI
import dd_sph.neighbor as neighbor
from dd_sph.cli import main

fault, builds = sys.argv[1], 0  # the last rank's list builds so far
if MPI.COMM_WORLD.rank == MPI.COMM_WORLD.size - 1:
    def build(self, *args, counted=neighbor.NeighborList.build):
        global builds
        builds += 1
        return counted(self, *args)

    def indexable(rows, ncells, fits=neighbor._indexable):  # the third build's rows past
        return fits(rows, ncells) and not (fault == "index" and builds == 3)  # the indices

    def verlet_list(*args, built=neighbor.verlet_list):  # the third build's pairs past
        if fault == "pairs" and builds == 3:               # the list's 32-bit offsets
            return None, None, 64
        return built(*args)

    neighbor.NeighborList.build = build
    neighbor._indexable, neighbor.verlet_list = indexable, verlet_list
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("fault, nranks", [("index", 2), ("pairs", 2), ("pairs", 3)])
def test_a_neighbour_list_too_large_on_one_rank_stops_every_rank(tmp_path, fault, nranks):
    """One rank's list past its 32-bit indices (rows or cells) or offsets (pairs), at a
    build of the loop: every rank stops at the build's one reduction, with the message,
    status 2 and no traceback, and no rank waits for another."""
    script = tmp_path / "overflow.py"
    script.write_text(LIST_OVERFLOW_ON_LAST_RANK)
    r = run_python([script, fault, "run", JOBS / "lj_melt.toml",
                    *sets(*SMALL, 'output.dir=""', "output.every=0", "checkpoint.every=0",
                         "neighbor.check=false", "neighbor.every=5")],
                   nranks, timeout=120)
    err = one_error(r)
    want = ("32-bit indices hold; use more ranks" if fault == "index" else
            "neighbour pairs on a rank: more than the list's 32-bit offsets hold")
    assert want in err and "met on rank" not in err, err[-2000:]


# ------------------------------------------------------------------ text
@pytest.mark.parametrize("nranks", [1, 2])
def test_a_non_ascii_output_folder_works_end_to_end(tmp_path, nranks):
    folder = tmp_path / "résultats 日本"
    r = dd_sph_run(folder, nranks, ["output.every=20", "checkpoint.every=20"])
    assert r.returncode == 0, r.stderr[-3000:]
    with h5py.File(folder / "trajectory.0000.h5", "r") as f:
        assert "résultats 日本" in f["parameters/config"][()].decode("utf-8")
    r = dd_sph_run(folder, nranks, ["output.every=20", "run.steps=60"],
                   restart=folder / "checkpoint.h5")
    assert r.returncode == 0, r.stderr[-3000:]
    r = run_python(["-m", "dd_sph", "info", folder / "checkpoint.h5"], 1)
    assert r.returncode == 0 and "step 60" in r.stdout and "résultats 日本" in r.stdout


# ------------------------------------------------------------------ disk faults
def small_tmpfs(path, size="400k"):
    """A tmpfs of ``size`` at ``path`` (root only), or None where it cannot be mounted."""
    path.mkdir()
    if os.geteuid() != 0:
        return None
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True)
    return path if r.returncode == 0 else None


@pytest.fixture
def tiny_disk(tmp_path):
    disk = small_tmpfs(tmp_path / "disk", "1000k")
    if disk is None:
        pytest.skip("no tmpfs can be mounted here (needs root); the simulated fault is tested")
    yield disk
    subprocess.run(["umount", "-l", str(disk)])


@pytest.mark.parametrize("nranks", [1, 2])
def test_a_full_disk_stops_with_a_message_and_keeps_the_last_checkpoint(tiny_disk, nranks):
    folder = tiny_disk / "out"
    r = dd_sph_run(folder, nranks, ["output.every=5", "checkpoint.every=5", "run.steps=400"])
    err = one_error(r)
    assert "No space left on device" in err or "file write failed" in err
    assert "cannot write" in err and str(folder) in err
    with h5py.File(folder / "checkpoint.h5", "r") as f:  # the last complete one
        assert f.attrs["step"] % 5 == 0 and 0 < f.attrs["step"] < 400
    assert not (folder / "checkpoint.h5.tmp").exists()


@pytest.mark.parametrize("nranks", [1, 2])
def test_a_write_fault_during_the_run_stops_with_the_file_named(tmp_path, nranks):
    r = run_python([SCRIPTS / "failing_writes.py", JOBS / "lj_melt.toml", "--quiet",
                    *sets(*SMALL, f'output.dir="{tmp_path}"', "output.every=5",
                          "checkpoint.every=10")], nranks, timeout=120)
    err = one_error(r)
    assert err.count("ERROR:") == 1
    assert f"cannot write {tmp_path}/trajectory.0001.h5: No space left on device" in err
    with h5py.File(tmp_path / "checkpoint.h5", "r") as f:
        assert f.attrs["step"] == 10


def test_a_thermo_row_that_cannot_be_written_stops_every_rank(tmp_path, capsys, monkeypatch):
    from dd_sph.cli import main
    from dd_sph.io import observables

    def failing(self, t):
        if t.step >= 20:
            raise observables.output_error(self.path, PermissionError(errno.EACCES, "Permission denied"))

    monkeypatch.setattr(observables.ThermoCSV, "write", failing)
    code = main(["run", str(JOBS / "lj_melt.toml"), "--quiet", *sets(*SMALL, f'output.dir="{tmp_path}"')])
    err = capsys.readouterr().err
    assert code == 2 and f"cannot write {tmp_path}/thermo.csv: Permission denied" in err


def read_only_folder(tmp_path):
    """A folder this process cannot write: a read-only tmpfs as root, else chmod 555."""
    path = tmp_path / "ro"
    if os.geteuid() == 0:
        path.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(path)],
                           capture_output=True)
        return path if r.returncode == 0 else None
    path.mkdir(mode=0o555)
    return path


def test_a_read_only_output_folder_stops_before_the_run(tmp_path):
    folder = read_only_folder(tmp_path)
    if folder is None:
        pytest.skip("no read-only folder can be made here")
    try:
        r = dd_sph_run(folder / "out", 2)
        err = one_error(r)
        assert f"cannot write {folder}/out" in err
        assert "Read-only file system" in err or "Permission denied" in err
        r = dd_sph_run(folder, 1)
        assert f"cannot write {folder}/.dd_sph.lock" in one_error(r)
    finally:
        if os.geteuid() == 0:
            subprocess.run(["umount", "-l", str(folder)])


# ------------------------------------------------------------------ the folder
def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path):
    tmp_path.joinpath(".dd_sph.lock").write_text("")
    with open(tmp_path / ".dd_sph.lock", "r+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        lock.write("4242\n")
        lock.flush()
        r = dd_sph_run(tmp_path, 2)
    err = one_error(r)
    assert f"output.dir {tmp_path} is in use by another run (process 4242)" in err
    r = dd_sph_run(tmp_path, 1)  # released: the folder is free again
    assert r.returncode == 0, r.stderr[-3000:]


def segment_steps(folder):
    out = []
    for path in sorted(Path(folder).glob("trajectory.*.h5")):
        with h5py.File(path, "r") as f:
            out.append((path.name, f["particles/all/position/step"][:].tolist()))
    return out


def test_a_new_run_removes_the_files_of_an_earlier_longer_run(tmp_path):
    r = dd_sph_run(tmp_path, 1, ["output.every=10", "checkpoint.every=20", "run.steps=80"])
    assert r.returncode == 0 and len(segment_steps(tmp_path)) == 4
    r = dd_sph_run(tmp_path, 2, ["output.every=10", "checkpoint.every=20", "run.steps=20"])
    assert r.returncode == 0, r.stderr[-3000:]
    assert "trajectory.0000.h5 .. trajectory.0003.h5" in r.stdout  # said, not silent
    assert segment_steps(tmp_path) == [("trajectory.0000.h5", [0, 10, 20])]
    rows = (tmp_path / "thermo.csv").read_text().splitlines()
    assert [ln.split(",")[0] for ln in rows[1:]] == ["0", "20"]
    r = run_python(["-m", "dd_sph", "plot", tmp_path, "--frames", "-1"], 1, timeout=120)
    assert r.returncode == 0 and "snapshot_000000020.png" in r.stdout  # the new run's last step


def test_a_restart_removes_the_segments_after_its_checkpoint(tmp_path):
    r = dd_sph_run(tmp_path, 1, ["output.every=10", "checkpoint.every=20", "run.steps=80"])
    assert r.returncode == 0
    early = tmp_path / "early.h5"
    r = dd_sph_run(tmp_path / "first", 1, ["output.every=10", "checkpoint.every=20",
                                           "run.steps=20"])
    os.replace(tmp_path / "first" / "checkpoint.h5", early)  # step 20, segment 1
    r = dd_sph_run(tmp_path, 1, ["output.every=10", "checkpoint.every=20", "run.steps=40"],
                   restart=early)
    assert r.returncode == 0, r.stderr[-3000:]
    assert [s for s, _ in segment_steps(tmp_path)] == ["trajectory.0000.h5", "trajectory.0001.h5"]
    assert segment_steps(tmp_path)[1][1] == [30, 40]


def test_plot_skips_a_damaged_segment(tmp_path):
    r = dd_sph_run(tmp_path, 1, ["output.every=10", "checkpoint.every=20", "run.steps=60"])
    assert r.returncode == 0
    seg = tmp_path / "trajectory.0001.h5"
    seg.write_bytes(seg.read_bytes()[:500])
    r = run_python(["-m", "dd_sph", "plot", tmp_path, "--frames", "-1"], 1, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"WARNING: skipped {seg}" in r.stderr and "snapshot_000000060.png" in r.stdout


# ------------------------------------------------------------------ the launcher
def test_ranks_of_a_killed_launcher_stop_without_writing(tmp_path):
    env = dict(os.environ, **MPI_ENV)
    cmd = [mpiexec(), "-n", "2", sys.executable, "-m", "dd_sph", "run", str(JOBS / "lj_melt.toml"),
           "--quiet", *sets(*SMALL, f'output.dir="{tmp_path}"', "run.steps=10000000",
                            "checkpoint.every=50")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    ckpt = tmp_path / "checkpoint.h5"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not ckpt.exists():
        time.sleep(0.05)
    ranks = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
    children = [int(p) for p in ranks.stdout.split()]
    assert len(children) == 2
    os.kill(proc.pid, signal.SIGKILL)  # the launcher only
    killed = time.monotonic()
    proc.wait()
    with h5py.File(ckpt, "r") as f:
        step = int(f.attrs["step"])
    while time.monotonic() - killed < 10 and any(_alive(p) for p in children):
        time.sleep(0.01)
    assert not any(_alive(p) for p in children)
    with h5py.File(ckpt, "r") as f:
        assert f.attrs["step"] <= step + 50  # at most the one being written at the kill
    for p in children:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone too
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


# ------------------------------------------------------------------ lesser
def test_a_temperature_that_overflows_is_refused(tmp_path, capsys):
    from dd_sph.cli import main
    code = main(["run", str(JOBS / "lj_melt.toml"), "--quiet",
                 *sets(*SMALL, 'output.dir=""', "output.every=0", "system.temperature=1e308")])
    err = capsys.readouterr().err
    assert code == 2 and "system.temperature = 1e+308" in err and "overflows" in err


def test_negative_threads_are_refused(capsys):
    from dd_sph.cli import main
    code = main(["run", str(JOBS / "lj_melt.toml"), "--threads", "-3", *sets('output.dir=""',
                                                                           "output.every=0")])
    assert code == 2 and "run.threads = -3" in capsys.readouterr().err


def test_lj_coefficients_that_overflow_are_refused(capsys):
    from dd_sph.cli import main
    code = main(["run", str(JOBS / "lj_melt.toml"), "--quiet",
                 *sets('output.dir=""', "output.every=0", "lj.pairs[0].sigma=1e30")])
    err = capsys.readouterr().err
    assert code == 2 and "sigma = 1e+30" in err and "overflow a double" in err


def test_files_that_no_run_wrote_are_never_removed(tmp_path):
    (tmp_path / "thermo.csv").write_text("my own table\n")
    (tmp_path / "checkpoint.h5").write_text("not ours")
    err = one_error(dd_sph_run(tmp_path, 1))
    assert "holds thermo.csv, checkpoint.h5, which no dd_sph run wrote there" in err
    assert (tmp_path / "thermo.csv").read_text() == "my own table\n"
    assert not (tmp_path / ".dd_sph.lock").exists()


def test_ctrl_c_ends_with_one_line_not_a_traceback(tmp_path):
    cmd = [sys.executable, "-m", "dd_sph", "run", str(JOBS / "lj_melt.toml"), "--quiet",
           *sets(*SMALL, f'output.dir="{tmp_path}"', "run.steps=10000000")]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=dict(os.environ, **MPI_ENV))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (tmp_path / "thermo.csv").exists():
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    try:
        err = proc.communicate(timeout=60)[1]
    finally:
        proc.kill()  # (a run that ignored the signal must not outlive the test)
    assert proc.returncode == 130 and "ERROR: interrupted" in err and "Traceback" not in err


def test_a_granular_time_step_that_underflows_is_refused(tmp_path, capsys):
    from dd_sph.cli import main
    job = tmp_path / "job.toml"  # the column job without its integrator.dt
    job.write_text((JOBS / "granular_column.toml").read_text().replace("dt = 5.0e-6", ""))
    code = main(["run", str(job), "--quiet", *sets('output.dir=""', "output.every=0",
                                                   "checkpoint.every=0", "granular.young=5e-324")])
    err = capsys.readouterr().err
    assert code == 2 and "give the time step inf: give physical values or integrator.dt" in err, err
