"""Write throughput of one trajectory frame against ``dd ... conv=fsync`` on the same disk.

    mpiexec -n 2 .venv/bin/python benchmarks/io_throughput.py [N=1000000] [FOLDER=output/bench_io]

Each rank holds a random half of N particles (ids shuffled, as after migration); the
frame goes through the id-block all-to-all and one collective MPI-IO write per field,
then the file is closed and fsync'ed. dd writes the same number of bytes with
conv=fsync right after, and the ratio of the two rates is printed (best of 3 each).
"""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dd_sph.comm import Comm
from dd_sph.domain import Box
from dd_sph.io.h5md import BASE_ELEMENTS, TrajectoryWriter, segment_name

n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
folder = Path(sys.argv[2] if len(sys.argv) > 2 else "output/bench_io")
comm = Comm()
if comm.rank == 0:
    folder.mkdir(parents=True, exist_ok=True)
comm.barrier()
rng = np.random.default_rng(1)
ids = rng.permutation(n)[comm.rank::comm.size]
local = {"id": ids.astype(np.int64), "type": np.zeros(len(ids), np.int32),
         "x": rng.random((len(ids), 3)), "v": rng.normal(size=(len(ids), 3)),
         "mass": np.ones(len(ids))}
nbytes = n * (8 + 4 + 24 + 24 + 8)
box = Box.from_edges([1.0, 1.0, 1.0])
rates = []
for k in range(3):
    w = TrajectoryWriter(comm, folder, BASE_ELEMENTS, n, box, "bench", units={}, segment=k)
    comm.barrier()
    t0 = time.perf_counter()
    w.write(0, 0.0, local, {})
    w.close_segment()
    if comm.rank == 0:
        fd = os.open(folder / segment_name(k), os.O_RDONLY)
        os.fsync(fd)
        os.close(fd)
    comm.barrier()
    rates.append(nbytes / (time.perf_counter() - t0))
if comm.rank == 0:
    mb = nbytes // 2**20 + 1
    dd_rates = []
    for k in range(3):
        t0 = time.perf_counter()
        subprocess.run(["dd", "if=/dev/zero", f"of={folder / 'dd.bin'}", "bs=1M", f"count={mb}",
                        "conv=fsync"], check=True, capture_output=True)
        dd_rates.append(mb * 2**20 / (time.perf_counter() - t0))
    for p in [folder / "dd.bin", *(folder / segment_name(k) for k in range(3))]:
        p.unlink()
    best, ref = max(rates), max(dd_rates)
    print(f"{n} particles, {nbytes / 2**20:.0f} MiB per frame on {comm.size} ranks: "
          f"{best / 2**20:.0f} MiB/s; dd conv=fsync {ref / 2**20:.0f} MiB/s; ratio {best / ref:.2f}")
