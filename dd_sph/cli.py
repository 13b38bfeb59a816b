"""Command line: ``dd-sph run JOB.toml [--set section.key=value ...] [--threads N]
[--restart CHECKPOINT.h5] [--thermo-every N] [--quiet]``, ``dd-sph info FILE.h5`` and
``dd-sph plot FILE.h5|FOLDER [...]``.

User errors (bad job file, impossible box, escaped or non-finite particle) print
one message on rank 0 and exit with status 2, without a traceback.
"""
import argparse
import os
import signal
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
                     help="Numba threads per rank (run.threads; 0 = cores / ranks)")
    run.add_argument("--restart", metavar="CHECKPOINT.h5", default=None,
                     help="continue from a checkpoint (onto any number of ranks)")
    run.add_argument("--thermo-every", type=int, default=None, metavar="N",
                     help="a thermo row every N steps (run.thermo_every; 0: first and last)")
    run.add_argument("--quiet", action="store_true",
                     help="print nothing but errors (no progress bar, rows or report)")
    info = sub.add_parser("info", help="describe a trajectory segment or checkpoint file")
    info.add_argument("file", help="an .h5 file written by dd_sph")
    plot = sub.add_parser("plot", help="PNG snapshots, observables and a movie of a trajectory")
    plot.add_argument("path", help="a trajectory.NNNN.h5 segment or an output folder")
    plot.add_argument("--frames", type=int, nargs="+", default=None, metavar="K",
                      help="frame indices to draw (negative: from the end; default: four "
                           "from the first to the last)")
    plot.add_argument("--color", choices=("speed", "density", "pressure", "rank", "species"),
                      default="speed", help="what colours the particles (default: speed)")
    plot.add_argument("--out", default=None, help="folder for the pictures (default: "
                                                  "<folder of the trajectory>/plots)")
    plot.add_argument("--movie", action="store_true",
                      help="also every frame as movie.mp4 (with ffmpeg) or movie.gif")
    return ap


def main(argv=None):
    args = _parser().parse_args(argv)
    if argv is None:  # the process's own command line (not a script or a test calling main)
        _stop_on_interrupt()
    if args.command == "run":
        return _run(args)
    try:
        if args.command == "info":
            from .io.info import describe

            print(describe(args.file))
        else:
            from .plot import plot

            for path in plot(args.path, args.frames, args.color, args.out, args.movie):
                print(f"wrote {path}")
    except UserError as e:
        print(f"ERROR: {e}", file=sys.stderr, flush=True)
        return 2
    return 0


def _run(args):
    """Rank 0 reads the job file and every rank parses the same bytes, so every rank meets
    the same error at the same moment; an error met by some ranks only is agreed on (or
    the job aborted with its message) by :meth:`Comm.agree_or_abort`."""
    from .comm import Comm

    comm = Comm()
    try:
        sets = args.set + ([f"run.thermo_every={args.thermo_every}"]
                           if args.thermo_every is not None else [])
        sets += [f"run.threads={args.threads}"] if args.threads is not None else []
        cfg = config.loads(_job_bytes(comm, args.job), args.job, sets)
        from .simulation import Simulation  # after validation: a typo costs no JIT start-up

        sim = Simulation(cfg, comm=comm.mpi, restart=args.restart,
                         out=None if args.quiet else "stdout")
        sim.run_job()
    except UserError as e:
        comm.agree_or_abort(str(e))
        if comm.rank == 0:
            print(f"ERROR: {e}", file=sys.stderr, flush=True)
        if "dd_sph.io.h5md" in sys.modules and sys.modules["dd_sph.io.h5md"].abandoned:
            from .comm import finalize_and_exit
            finalize_and_exit(2)  # (HDF5 would crash closing the files whose writes failed)
        return 2
    return 0


def _stop_on_interrupt():
    """Ctrl-C (SIGINT) stops this process where it is, as ``kill -9`` would (a run's segment
    since its last checkpoint is the only file it can leave unfinished), with one line and
    status 130. A handler rather than ``KeyboardInterrupt``: Python drops an exception
    raised in a weakref callback or a destructor, and the run would go on. (Installed
    before MPI starts, so the rank comes from the launcher's environment.)"""
    rank = next((os.environ[k] for k in RANK_VARIABLES if k in os.environ), "0")

    def stop(signum, frame):
        if rank == "0":
            os.write(2, b"ERROR: interrupted; a run continues from its last checkpoint with "
                        b"--restart\n")
        try:
            sys.stdout.flush()
        except (OSError, RuntimeError, ValueError):
            pass  # (interrupted inside a write to stdout: its rows are lost, not the run's)
        os._exit(130)

    signal.signal(signal.SIGINT, stop)


RANK_VARIABLES = ("OMPI_COMM_WORLD_RANK", "PMI_RANK", "PMIX_RANK", "SLURM_PROCID")


def _job_bytes(comm, path):
    """The job file's bytes on every rank, read by rank 0 (a node-local file works)."""
    return comm.bcast(comm.on_rank0(lambda: config.read_job(path)))
