"""Write checkpoints with however many ranks mpiexec gives.

usage: checkpoint_write.py restart JOB.toml RESTART.h5 OUT.h5 CHUNK_ROWS [FAULT]
       checkpoint_write.py synthetic NATOMS OUT.h5

``restart`` starts the job from RESTART.h5 and writes its state at once to OUT.h5 in
chunks of CHUNK_ROWS rows (few, so that the ranks' id blocks share chunks), and rank 0
checks that the file holds the particles of the ranks. With FAULT
``enospc`` every rank's data writes fail with "no space left", with ``enospc-on-rank-1``
only rank 1's; rank 0 then prints the error that each rank raised. ``synthetic`` writes NATOMS
made-up particles (fewer than the ranks leaves some id blocks empty) in chunks under
checksums; rank 0 reads the file back and prints "read back".
"""
import errno
import sys

import h5py
import numpy as np

from dd_sph import config
from dd_sph.comm import Comm
from dd_sph.errors import OutputError
from dd_sph.io import checkpoint
from dd_sph.simulation import Simulation


def failing(fails):
    """The rows writer, failing with ENOSPC when ``fails`` once its part of the collective
    write is done (as when MPI-IO had this rank write bytes that found no room)."""
    write = checkpoint._write_rows

    def write_rows(ds, first, rows, collective):
        write(ds, first, rows, collective)
        if fails:
            raise OSError(errno.ENOSPC, "No space left on device")
    return write_rows


def restart(job, start, out, chunk_rows, fault=None):
    sim = Simulation(config.load(job), out=None, restart=start)
    sim.setup()  # the forces, which a checkpoint holds but a restart recomputes
    checkpoint.CHUNK_ROWS = int(chunk_rows)
    if fault:
        checkpoint._write_rows = failing(fault == "enospc" or sim.comm.rank == 1)
    try:
        sim.output.checkpoint(out)
    except OutputError as e:
        raised = sim.comm.gather(str(e))  # printed by rank 0: the lines do not interleave
        if sim.comm.rank == 0:
            print("\n".join(f"rank {r}: {m}" for r, m in enumerate(raised)), flush=True)
        return
    held = sim.gather()
    if sim.comm.rank == 0:
        state = checkpoint.read_checkpoint(out, "lj", {})
        assert all(np.array_equal(state["particles"][k], a) for k, a in held.items())
        print("holds the ranks' particles", flush=True)


def synthetic(natoms, out):
    comm = Comm()
    natoms = int(natoms)
    ids = np.arange(comm.rank, natoms, comm.size, dtype=np.int64)
    n = len(ids)
    fields = {"id": ids, "type": np.zeros(n, np.int32), "x": ids[:, None] * np.ones(3) * 0.25,
              "v": np.ones((n, 3)), "f": np.zeros((n, 3)), "mass": np.ones(n),
              "image": np.zeros((n, 3), np.int32)}
    attrs = {"step": 3, "time": 0.5, "dt": 0.1, "natoms": natoms, "law": "lj",
             "nranks": comm.size, "config": "[system]\n", "thermostat": "", "builds": 1,
             "segment": 0, "box_lo": np.zeros(3), "box_hi": np.ones(3),
             "periodic": np.ones(3, dtype=np.int8)}
    slabs = {"grid": (comm.size, 1, 1),
             "cuts": [np.linspace(0.0, 1.0, comm.size + 1), [0.0, 1.0], [0.0, 1.0]]}
    checkpoint.write_checkpoint(comm, out, fields, natoms, attrs, slabs)
    if comm.rank == 0:
        state = checkpoint.read_checkpoint(out, "lj", {})
        assert np.array_equal(state["particles"]["id"], np.arange(natoms))
        assert np.array_equal(state["particles"]["x"][:, 0], np.arange(natoms) * 0.25)
        with h5py.File(out, "r") as f:
            assert f["particles/x"].fletcher32
        print("read back", flush=True)


if __name__ == "__main__":
    {"restart": restart, "synthetic": synthetic}[sys.argv[1]](*sys.argv[2:])
