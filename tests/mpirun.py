"""Start ``mpiexec`` from a serial test with a timeout (PySPH's ``run_parallel_script``)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

SCRIPTS = Path(__file__).parent / "mpi_scripts"


def mpiexec():
    venv = str(Path(sys.executable).parent / "mpiexec")
    for name in (os.environ.get("DD_SPH_MPIEXEC"), "mpiexec.openmpi", "mpiexec.mpich", venv, "mpiexec"):
        if name and shutil.which(name):
            return shutil.which(name)
    raise RuntimeError("no mpiexec found: set DD_SPH_MPIEXEC")


# what mpiexec needs here (root, more ranks than cores), and one Numba thread per rank
MPI_ENV = dict(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS="1")


def run_python(args, nranks, timeout=300, mpiexec_args=(), **env_extra):
    """``mpiexec -n nranks python *args``, one Numba thread per rank unless ``env_extra``
    says otherwise; returns the CompletedProcess."""
    env = dict(os.environ, **MPI_ENV)
    env.update(env_extra)
    cmd = [mpiexec(), "-n", str(nranks), *mpiexec_args, sys.executable, *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def run_parallel(script, args, nranks, timeout=300):
    """Run ``script`` (a path, or a name in tests/mpi_scripts) on ``nranks`` ranks."""
    return run_python([SCRIPTS / script, *args], nranks, timeout)
