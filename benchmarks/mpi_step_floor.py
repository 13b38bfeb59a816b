"""The least a step's messages cost on two ranks, with the work perfectly balanced:
``mpiexec -n 2 python benchmarks/mpi_step_floor.py [--doubles N] [--steps S]``.

Each rank does the pattern of one dd_sph step on 2 ranks with nothing else in it: it
spins ``work`` microseconds (the same on both ranks: the force computation of a
perfectly balanced step), exchanges ``N`` doubles with the other rank in one
``Sendrecv`` (the halo forward) and joins one ``Allreduce`` of three doubles (the step's
scan). For each ``work`` it prints the median over 5 trials of the step time less the
work: what the messages and the wait for the other rank add to a step. The 2-rank
efficiency of a job whose 1-rank step takes ``t`` can be at most ``t / (2 (t/2 + floor))``.
"""
import argparse
import statistics
import time

import numpy as np
from mpi4py import MPI


def spin(seconds):
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--doubles", type=int, default=3000,
                    help="the halo message, in doubles (the granular column: about 3 000)")
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    if comm.size != 2:
        raise SystemExit("run on 2 ranks: mpiexec -n 2 python benchmarks/mpi_step_floor.py")
    other = 1 - comm.rank
    send, recv = np.zeros(args.doubles), np.zeros(args.doubles)
    scan, reduced = np.zeros(3), np.zeros(3)
    if comm.rank == 0:
        print(f"{'work (us)':>10}{'step (us)':>11}{'floor (us)':>12}{'  min-max':>14}")
    for work in (0, 25, 50, 100):
        floors, steps = [], []
        for _ in range(5):
            comm.Barrier()
            t0 = time.perf_counter()
            for _ in range(args.steps):
                spin(work * 1e-6)
                comm.Sendrecv(send, dest=other, recvbuf=recv, source=other)
                comm.Allreduce(scan, reduced, op=MPI.MAX)
            step = (time.perf_counter() - t0) / args.steps * 1e6
            steps.append(step)
            floors.append(step - work)
        slowest = comm.allreduce(statistics.median(floors), op=MPI.MAX)
        low = comm.allreduce(min(floors), op=MPI.MIN)
        high = comm.allreduce(max(floors), op=MPI.MAX)
        if comm.rank == 0:
            print(f"{work:>10}{statistics.median(steps):>11.1f}{slowest:>12.1f}"
                  f"{low:>8.1f}-{high:.1f}")


if __name__ == "__main__":
    main()
