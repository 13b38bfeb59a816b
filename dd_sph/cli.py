"""Command line: ``dd-sph run JOB.toml [--set section.key=value ...] [--threads N]
[--restart CHECKPOINT.h5]`` and ``dd-sph info FILE.h5``.

User errors (bad job file, impossible box, escaped or non-finite particle) print
one message on rank 0 and exit with status 2, without a traceback.
"""
import argparse
import sys

from . import config
from .errors import UserError


def _parser():
    ap = argparse.ArgumentParser(prog="dd-sph", description="Domain-decomposed particle simulator")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a job file")
    run.add_argument("job", help="TOML job file")
    run.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                     help="override a key of the job file (repeatable)")
    run.add_argument("--threads", type=int, default=None,
                     help="Numba threads per rank (default: run.threads, 0 = cores / ranks)")
    run.add_argument("--restart", metavar="CHECKPOINT.h5", default=None,
                     help="continue from a checkpoint (onto any number of ranks)")
    info = sub.add_parser("info", help="describe a trajectory segment or checkpoint file")
    info.add_argument("file", help="an .h5 file written by dd_sph")
    return ap


def main(argv=None):
    args = _parser().parse_args(argv)
    try:
        if args.command == "info":
            from .io.info import describe

            print(describe(args.file))
            return 0
        cfg = config.load(args.job, args.set)
        from .simulation import Simulation  # after validation: a typo costs no JIT start-up

        sim = Simulation(cfg, threads=args.threads, restart=args.restart)
        sim.run_job()
    except UserError as e:
        _rank0_print(f"ERROR: {e}")
        return 2
    return 0


def _rank0_print(msg):
    try:
        from mpi4py import MPI
        rank = MPI.COMM_WORLD.Get_rank()
    except ImportError:
        rank = 0
    if rank == 0:
        print(msg, file=sys.stderr, flush=True)
