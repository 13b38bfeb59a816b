"""Checkpoints: checksummed, UTF-8, written atomically in serial and in parallel, and
refused with a one-line message when damaged or hand-made."""
import errno
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from dd_sph import config
from dd_sph.comm import Comm
from dd_sph.errors import OutputError, UserError
from dd_sph.io import checkpoint
from dd_sph.io.checkpoint import read_checkpoint, write_checkpoint
from dd_sph.simulation import Simulation
from mpirun import run_parallel, run_python

JOBS = Path(__file__).resolve().parents[1] / "jobs"
# 384 particles in a box wide enough for 3 slabs; the thermostat gives an RNG state
SMALL = ["system.cells=[6, 4, 4]", "run.steps=10", "output.every=0", "checkpoint.every=0",
         'thermostat.kind="bussi"', "thermostat.temperature=1.0"]


def small_job(folder):
    return config.load(JOBS / "lj_melt.toml", SMALL + [f'output.dir="{folder}"'])


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A 10-step run's checkpoint and the state it was written from."""
    folder = tmp_path_factory.mktemp("written")
    sim = Simulation(small_job(folder), out=None)
    sim.run_job()
    return SimpleNamespace(path=folder / "checkpoint.h5", particles=sim.gather(), sim=sim)


def read(path):
    return read_checkpoint(path, "lj", {})


def copy(written, tmp_path, name="bad.h5"):
    return Path(shutil.copy(written.path, tmp_path / name))


def flip(path, offset, mask=0xFF):
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))


def chunk_offset(path, name, chunk=0):
    with h5py.File(path, "r") as f:
        return f[name].id.get_chunk_info(chunk).byte_offset


def raw_data_ranges(path):
    """(start, end) of every chunk of every dataset: the bytes that are not metadata."""
    ranges = []

    def add(name, obj):
        if isinstance(obj, h5py.Dataset):
            for k in range(obj.id.get_num_chunks()):
                info = obj.id.get_chunk_info(k)
                ranges.append((info.byte_offset, info.byte_offset + info.size))
    with h5py.File(path, "r") as f:
        f.visititems(add)
    return ranges


def same_state(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if k == "particles":
            assert a[k].keys() == b[k].keys()
            assert all(np.array_equal(a[k][f], b[k][f]) for f in a[k])
        elif k == "decomposition":
            assert a[k]["grid"] == b[k]["grid"]
            assert all(np.array_equal(c, e) for c, e in zip(a[k]["cuts"], b[k]["cuts"]))
        else:
            assert np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k], k
    return True


# ------------------------------------------------------------------ what is written
def test_the_checkpoint_holds_the_state_it_was_written_from_under_checksums(written):
    state = read(written.path)
    sim = written.sim
    for k, a in written.particles.items():
        assert np.array_equal(state["particles"][k], a), k
    assert (state["step"], state["time"], state["dt"]) == (10, sim.time, sim.dt)
    assert (state["natoms"], state["nranks"], state["law"]) == (384, 1, "lj")
    assert state["builds"] == sim.builds_total and state["segment"] == sim.output.segment
    assert state["config"] == sim.config_text
    assert state["thermostat"] == sim.integrator.thermostat.rng.bit_generator.state
    assert state["decomposition"]["grid"] == (1, 1, 1)
    for d in range(3):
        assert np.array_equal(state["decomposition"]["cuts"][d], sim.decomposition.cuts[d])
    assert np.array_equal(state["box_lo"], sim.box.lo)
    assert np.array_equal(state["box_hi"], sim.box.hi)
    assert state["periodic"].tolist() == [1, 1, 1]
    assert written.path.read_bytes()[8] >= 2  # superblock version 2 or later: checksummed
    with h5py.File(written.path, "r") as f:
        assert f.libver == ("v110", "v110")
        names = []
        f.visit(names.append)
        datasets = [f[n] for n in names if isinstance(f[n], h5py.Dataset)]
        assert len(datasets) == 14  # 7 particle fields, 3 texts, the grid and 3 cuts
        assert all(ds.chunks is not None and ds.fletcher32 for ds in datasets)


# ------------------------------------------------------------------ damage
def test_a_flipped_byte_in_the_positions_is_refused(written, tmp_path):
    bad = copy(written, tmp_path)
    flip(bad, chunk_offset(bad, "particles/x") + 100)
    with pytest.raises(UserError, match=r"checkpoint .*bad.h5 is damaged \(.*Fletcher32.*\): "
                                         "use an earlier checkpoint"):
        read(bad)


def test_one_flipped_bit_of_a_velocity_is_refused(written, tmp_path):
    bad = copy(written, tmp_path)
    flip(bad, chunk_offset(bad, "particles/v") + 8 * (3 * 5 + 1), mask=0x01)  # v[5, 1]'s last bit
    with pytest.raises(UserError, match="is damaged"):
        read(bad)


def test_a_flipped_byte_in_an_attribute_is_refused(written, tmp_path):
    bad = copy(written, tmp_path)
    data = bad.read_bytes()
    name = data.index(b"step\x00")
    flip(bad, data.index(np.int64(10).tobytes(), name))  # the value 10 after its name
    with pytest.raises(UserError, match="is damaged .*checksum"):
        read(bad)


@pytest.mark.parametrize("offset", [11, 16, 21])  # flags, base address, extension address
def test_a_flipped_byte_in_the_superblock_is_refused(written, tmp_path, offset):
    bad = copy(written, tmp_path)
    flip(bad, offset)
    with pytest.raises(UserError, match="is not a readable HDF5 file .*: it may be truncated"):
        read(bad)


def test_every_flipped_metadata_byte_is_refused_or_harmless(written, tmp_path):
    """Bytes the file does not use (gaps between its objects) may change unnoticed; any
    other change is refused."""
    good = read(written.path)
    data = written.path.read_bytes()
    raw = raw_data_ranges(written.path)
    metadata = [i for i in range(len(data)) if not any(a <= i < b for a, b in raw)]
    refused = 0
    for i in metadata[::3]:
        bad = tmp_path / "bad.h5"
        bad.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])
        try:
            assert same_state(read(bad), good), f"byte {i} changed the state unnoticed"
        except UserError as e:
            assert "\n" not in str(e) and str(bad) in str(e)
            refused += 1
    assert refused > 0.9 * len(metadata[::3])


def test_a_restart_from_a_damaged_checkpoint_stops_with_one_message(written, tmp_path):
    bad = copy(written, tmp_path)
    flip(bad, chunk_offset(bad, "particles/x") + 8)
    args = ["-m", "dd_sph", "run", JOBS / "lj_melt.toml", "--restart", bad]
    args += [a for s in SMALL + [f'output.dir="{tmp_path / "out"}"'] for a in ("--set", s)]
    r = run_python(args, 1, timeout=120)
    assert r.returncode == 2 and "is damaged" in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------------------ hand-made files
def set_text(f, key, data):
    del f[f"text/{key}"]
    f.create_dataset(f"text/{key}", data=np.array([data]))


def replace(f, name, data):
    del f[name]
    f.create_dataset(name, data=data)


def changed(f, name, rows, value):
    a = f[name][...]
    a[rows] = value
    replace(f, name, a)


EDITS = {
    "one_dimensional_x": (lambda f: replace(f, "particles/x", f["particles/x"][:, 0]),
                          "/particles/x has the shape (384,), not (384, 3)"),
    "short_type": (lambda f: replace(f, "particles/type", f["particles/type"][1:]),
                   "/particles/type has the shape (383,), not (384,)"),
    "integer_velocities": (lambda f: replace(f, "particles/v", np.zeros((384, 3), np.int64)),
                           "/particles/v holds int64 values, not float64"),
    "nan_mass": (lambda f: changed(f, "particles/mass", 7, np.nan),
                 "holds a non-finite mass of particle 7"),
    "infinite_force": (lambda f: changed(f, "particles/f", (9, 2), np.inf),
                       "holds a non-finite f of particle 9"),
    "zero_mass": (lambda f: changed(f, "particles/mass", 7, 0.0),
                  "particle 7 has the mass 0, not > 0"),
    "negative_step": (lambda f: f.attrs.modify("step", -50),
                      "attribute 'step' = -50 is not an integer >= 0"),
    "fractional_step": (lambda f: f.attrs.create("step", 10.5),
                        "attribute 'step' = 10.5 is not an integer >= 0"),
    "missing_builds": (lambda f: f.attrs.__delitem__("builds"), "attribute 'builds' is missing"),
    "infinite_time": (lambda f: f.attrs.modify("time", np.inf),
                      "attribute 'time' = inf is not a finite number >= 0"),
    "zero_dt": (lambda f: f.attrs.modify("dt", 0.0),
                "attribute 'dt' = 0.0 is not a finite number > 0"),
    "negative_segment": (lambda f: f.attrs.modify("segment", -1),
                         "attribute 'segment' = -1 is not an integer >= 0"),
    "no_ranks": (lambda f: f.attrs.modify("nranks", 0),
                 "attribute 'nranks' = 0 is not an integer >= 1"),
    "text_natoms": (lambda f: f.attrs.create("natoms", np.bytes_("384")),
                    "attribute 'natoms' = b'384' is not an integer >= 0"),
    "two_box_numbers": (lambda f: f.attrs.create("box_lo", np.zeros(2)),
                        "attribute 'box_lo' = [0. 0.] is not 3 finite numbers"),
    "box_upside_down": (lambda f: f.attrs.modify("box_lo", f.attrs["box_hi"] + 1),
                        "is not below box_hi"),
    "periodic_two": (lambda f: f.attrs.modify("periodic", np.array([1, 2, 1], np.int8)),
                     "attribute 'periodic' = [1 2 1] is not 3 flags (0 or 1)"),
    "bad_thermostat_json": (lambda f: set_text(f, "thermostat", b"{not json"),
                            "/text/thermostat is not valid JSON"),
    "thermostat_not_a_state": (lambda f: set_text(f, "thermostat", b'{"seed": 1}'),
                               "/text/thermostat is not the state of a numpy random generator"),
    "thermostat_bad_state": (lambda f: set_text(f, "thermostat", json.dumps(
        {"bit_generator": "PCG64", "state": {"state": "x"}}).encode()),
        "/text/thermostat is not a valid PCG64 state"),
    "bad_toml": (lambda f: set_text(f, "config", b"[system\ncells = "),
                 "/text/config is not valid TOML"),
    "law_not_utf8": (lambda f: set_text(f, "law", b"l\xffj"), "/text/law is not UTF-8 text"),
    "other_law": (lambda f: set_text(f, "law", b"sph"), "holds a sph system, but this job is lj"),
    "cuts_outside_box": (lambda f: changed(f, "decomposition/cuts_y", 1, 1e3),
                         "/decomposition/cuts_y [ 0. 1000.] are not increasing from box_lo "
                         "to box_hi along y"),
    "cuts_for_two_ranks": (lambda f: replace(f, "decomposition/cuts_x", np.array([0.0, 1.0, 2.0])),
                           "/decomposition/cuts_x has the shape (3,), not (2,)"),
    "missing_cuts": (lambda f: f.__delitem__("decomposition/cuts_z"),
                     "/decomposition/cuts_z is missing"),
    "grid_of_other_ranks": (lambda f: replace(f, "decomposition/grid", np.array([2, 1, 1])),
                            "/decomposition/grid [2 1 1] is not 3 counts >= 1 whose product is "
                            "nranks = 1"),
    "grid_not_counts": (lambda f: replace(f, "decomposition/grid", np.array([0.5, 2.0, 1.0])),
                        "/decomposition/grid [0.5 2. 1. ] is not 3 counts"),
    "missing_grid": (lambda f: f.__delitem__("decomposition/grid"),
                     "/decomposition/grid is missing"),
    "format_1": (lambda f: f.attrs.modify("format", np.bytes_("dd_sph checkpoint 1")),
                 "was written by an older dd_sph ('dd_sph checkpoint 1', without checksums) "
                 "and cannot be verified"),
}


@pytest.mark.parametrize("edit", EDITS)
def test_a_hand_made_checkpoint_is_refused_with_its_message(written, tmp_path, edit):
    change, words = EDITS[edit]
    bad = copy(written, tmp_path)
    with h5py.File(bad, "r+") as f:
        change(f)
    with pytest.raises(UserError) as refused:
        read(bad)
    message = str(refused.value)
    assert words in message and str(bad) in message and "\n" not in message


# ------------------------------------------------------------------ text
def test_a_utf8_configuration_round_trips(tmp_path):
    folder = tmp_path / "out" / "résultats 日本語"
    cfg = small_job(folder)
    sim = Simulation(cfg, out=None)
    sim.run_job()
    state = read(folder / "checkpoint.h5")
    assert state["config"] == sim.config_text and "résultats 日本語" in state["config"]
    again = Simulation(cfg, out=None, restart=folder / "checkpoint.h5")
    assert again.step == 10 and again.config_text == sim.config_text


# ------------------------------------------------------------------ write faults
def attrs_of(state, **changes):
    """The ``write_checkpoint`` attributes of a read state."""
    keys = list(checkpoint.ATTRIBUTES) + ["law", "config"]
    attrs = {k: state[k] for k in keys}
    attrs["thermostat"] = json.dumps(state["thermostat"]) if state["thermostat"] else ""
    attrs.update(changes)
    return attrs


def write_again(path, state, **changes):
    write_checkpoint(Comm(), path, state["particles"], state["natoms"],
                     attrs_of(state, **changes), state["decomposition"])


def test_a_read_state_writes_back_to_the_same_state(written, tmp_path):
    state = read(written.path)
    write_again(tmp_path / "again.h5", state)
    assert same_state(read(tmp_path / "again.h5"), state)


def test_no_space_left_keeps_the_previous_checkpoint(written, tmp_path, monkeypatch):
    path = copy(written, tmp_path, "checkpoint.h5")
    before = path.read_bytes()
    state = read(path)

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(checkpoint.os, "fsync", no_space)
    with pytest.raises(OutputError, match=f"^cannot write {path}: No space left on device$"):
        write_again(path, state, step=99)
    assert not (tmp_path / "checkpoint.h5.tmp").exists()
    assert path.read_bytes() == before and read(path)["step"] == 10


@pytest.mark.parametrize("fault", ["full device", "missing folder"])
def test_a_real_write_fault_is_an_output_error(written, tmp_path, fault):
    path = copy(written, tmp_path, "checkpoint.h5")
    before = path.read_bytes()
    state = read(path)
    if fault == "full device":
        if not Path("/dev/full").exists():
            pytest.skip("no /dev/full")
        (tmp_path / "checkpoint.h5.tmp").symlink_to("/dev/full")  # every write: ENOSPC
        target, reason = path, "No space left on device"
    else:
        target, reason = tmp_path / "gone" / "checkpoint.h5", "No such file or directory"
    with pytest.raises(OutputError, match=f"^cannot write {target}: {reason}$"):
        write_again(target, state, step=99)
    assert not (tmp_path / "checkpoint.h5.tmp").exists()
    assert path.read_bytes() == before


# ------------------------------------------------------------------ the parallel writer
@pytest.fixture
def job(tmp_path):
    """The written job as a file, without an output folder: the script writes its
    checkpoint itself."""
    path = tmp_path / "job.toml"
    path.write_text(config.to_toml(small_job("")))
    return path


@pytest.mark.parametrize("nranks", [2, 3])
def test_the_parallel_writer_writes_what_one_rank_writes(written, tmp_path, job, nranks):
    out = tmp_path / "parallel.h5"
    r = run_parallel("checkpoint_write.py", ["restart", job, written.path, out, 100], nranks)
    assert r.returncode == 0 and "holds the ranks' particles" in r.stdout, r.stderr[-3000:]
    one, many = read(written.path), read(out)  # (read verifies every checksum)
    for k in ("id", "type", "x", "v", "mass"):  # (a restart recomputes the forces)
        assert np.array_equal(many["particles"][k], one["particles"][k]), k
    for k in ("step", "time", "dt", "natoms", "segment", "builds", "law", "thermostat"):
        assert many[k] == one[k], k
    assert many["nranks"] == nranks and many["decomposition"]["grid"] == (nranks, 1, 1)
    with h5py.File(out, "r") as f:
        x = f["particles/x"]
        assert x.chunks == (100, 3) and x.fletcher32 and x.id.get_num_chunks() == 4
    flip(out, chunk_offset(out, "particles/x", 2) + 40)  # a chunk that two ranks wrote
    with pytest.raises(UserError, match="is damaged"):
        read(out)


@pytest.mark.parametrize("fault, nranks", [("enospc", 2), ("enospc-on-rank-1", 3)])
def test_a_parallel_write_fault_raises_the_same_error_on_every_rank(written, tmp_path, job,
                                                                    fault, nranks):
    out = copy(written, tmp_path, "checkpoint.h5")
    before = out.read_bytes()
    r = run_parallel("checkpoint_write.py", ["restart", job, written.path, out, 100, fault], nranks)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = sorted(r.stdout.splitlines())
    message = f"cannot write {out}: No space left on device"
    assert lines == [f"rank {k}: {message}" for k in range(nranks)]
    assert not (tmp_path / "checkpoint.h5.tmp").exists() and out.read_bytes() == before


def test_ranks_without_particles_take_part_in_the_collective_writes(tmp_path):
    r = run_parallel("checkpoint_write.py", ["synthetic", 2, tmp_path / "two.h5"], 3, timeout=120)
    assert r.returncode == 0 and "read back" in r.stdout, r.stderr[-3000:]


# ------------------------------------------------------------------ dd-sph info
def test_info_verifies_a_checkpoint(written, tmp_path, capsys):
    from dd_sph.cli import main
    assert main(["info", str(written.path)]) == 0
    out = capsys.readouterr().out
    assert "checksums and values verified" in out and "step 10" in out
    assert "written on 1 rank as the grid [1, 1, 1]" in out
    flipped = copy(written, tmp_path, "flipped.h5")
    data = flipped.read_bytes()
    flip(flipped, data.index(np.int64(10).tobytes(), data.index(b"step\x00")))
    assert main(["info", str(flipped)]) == 2
    assert "is damaged" in capsys.readouterr().err
    made = copy(written, tmp_path, "made.h5")
    with h5py.File(made, "r+") as f:
        f.attrs.modify("step", -50)
    assert main(["info", str(made)]) == 2
    assert "attribute 'step' = -50" in capsys.readouterr().err


# ------------------------------------------------------------------ format 2 (slabs)
FORMAT2 = Path(__file__).parent / "data" / "checkpoint_format2"


def test_a_format_2_checkpoint_reads_as_slabs():
    state = read(FORMAT2 / "checkpoint.h5")
    assert state["format"] == "dd_sph checkpoint 2" and state["nranks"] == 2
    grid, cuts = state["decomposition"]["grid"], state["decomposition"]["cuts"]
    assert grid == (2, 1, 1) and len(cuts[0]) == 3
    assert [c.tolist() for c in cuts[1:]] == [[0.0, state["box_hi"][1]], [0.0, state["box_hi"][2]]]


@pytest.mark.parametrize("nranks,grid", [(2, None), (1, None), (2, [1, 2, 1])])
def test_a_format_2_checkpoint_continues_as_the_dd_sph_that_wrote_it(tmp_path, nranks, grid):
    """Restarted from step 20 to 40: on its own slabs bit for bit what the dd_sph before
    bricks made of it (continued.npz), on other grids and rank counts to round-off."""
    args = ["-m", "dd_sph", "run", FORMAT2 / "job.toml", "--restart", FORMAT2 / "checkpoint.h5",
            "--set", f'output.dir="{tmp_path}"']
    if grid:
        args += ["--set", f"decomposition.grid={grid}"]
    r = run_python(args, nranks, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    got = read(tmp_path / "checkpoint.h5")
    want = np.load(FORMAT2 / "continued.npz")
    assert got["step"] == want["step"] == 40
    assert got["format"] == checkpoint.FORMAT
    x, v = got["particles"]["x"], got["particles"]["v"]
    if nranks == 2 and grid is None:
        assert np.array_equal(x, want["x"]) and np.array_equal(v, want["v"])
    else:
        assert np.abs(x - want["x"]).max() < 1e-9 and np.abs(v - want["v"]).max() < 1e-9
