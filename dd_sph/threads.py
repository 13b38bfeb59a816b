"""Numba threads per rank."""
import os

import numba


def default_threads(ranks_on_node):
    """Cores per rank: the cores this process is bound to when the launcher bound it
    (mpirun --bind-to, Slurm --cpus-per-task), else the node's cores over its ranks."""
    cores = os.cpu_count() or 1
    bound = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    return max(1, bound if bound < cores else cores // ranks_on_node)


def set_threads(n, comm):
    """Use ``n`` threads (0: :func:`default_threads`), at most Numba's pool; returns it."""
    if n <= 0:
        n = default_threads(comm.ranks_on_node())
    n = min(n, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(n)
    return n
