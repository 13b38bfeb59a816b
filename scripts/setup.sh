#!/usr/bin/env bash
# One idempotent set-up step for dd_sph: MPI + parallel HDF5 + .venv + h5py (mpio) + package.
#
# Variables (all optional):
#   PYTHON                 interpreter used to create the venv          (default: python3)
#   VENV                   venv folder                                   (default: .venv)
#   DD_SPH_MPI             MPI flavour on Debian: openmpi | mpich        (default: openmpi)
#   MPICC                  MPI C compiler wrapper (cluster: the module's mpicc)
#   HDF5_DIR               prefix of a parallel HDF5 (cluster: e.g. $HDF5_ROOT); used instead of pkg-config
#   HDF5_PKGCONFIG_NAME    pkg-config name of the parallel HDF5           (default: hdf5-$DD_SPH_MPI)
#   DD_SPH_SERIAL_HDF5=1   skip the parallel build: plain h5py wheel, output gathered on rank 0
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
FLAVOUR=${DD_SPH_MPI:-openmpi}
say() { printf '[setup] %s\n' "$*"; }

# ---- 1. system packages (Debian, as root, only when missing) ---------------------------------
if [[ -z "${MPICC:-}" && -z "${HDF5_DIR:-}" && "${DD_SPH_SERIAL_HDF5:-0}" != 1 ]]; then
    case "$FLAVOUR" in
        openmpi) pkgs=(openmpi-bin libopenmpi-dev libhdf5-openmpi-dev pkg-config) ;;
        mpich)   pkgs=(mpich libmpich-dev libhdf5-mpich-dev pkg-config) ;;
        *) say "DD_SPH_MPI must be openmpi or mpich, not '$FLAVOUR'"; exit 2 ;;
    esac
    missing=()
    for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
    if ((${#missing[@]})); then
        if [[ $(id -u) == 0 ]] && command -v apt-get >/dev/null; then
            say "installing ${missing[*]}"
            apt-get update -qq
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
        else
            say "missing system packages: ${missing[*]} (not root or no apt-get)."
            say "Install them, or set MPICC and HDF5_DIR to your site's modules, or DD_SPH_SERIAL_HDF5=1."
        fi
    fi
    MPICC=${MPICC:-$(command -v "mpicc.$FLAVOUR" || command -v mpicc || true)}
fi
HDF5_PKGCONFIG_NAME=${HDF5_PKGCONFIG_NAME:-hdf5-$FLAVOUR}

# ---- 2. venv and the plain dependencies -------------------------------------------------------
if [[ ! -x "$VENV/bin/python" ]]; then
    say "creating $VENV with $PYTHON"
    "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"
"$PY" -m pip install -q --upgrade pip setuptools wheel
"$PY" -m pip install -q numba numpy "Cython>=3" pkgconfig mpi4py

# ---- 3. h5py against the parallel HDF5 (skipped when it is already there) --------------------
parallel=1
if [[ "${DD_SPH_SERIAL_HDF5:-0}" == 1 ]]; then
    parallel=0; why="DD_SPH_SERIAL_HDF5=1"
elif [[ -z "${MPICC:-}" ]]; then
    parallel=0; why="no MPI C compiler (set MPICC)"
elif [[ -z "${HDF5_DIR:-}" ]] && ! pkg-config --exists "$HDF5_PKGCONFIG_NAME" 2>/dev/null; then
    parallel=0; why="no parallel HDF5 (pkg-config $HDF5_PKGCONFIG_NAME; set HDF5_DIR)"
fi
have_mpio() { "$PY" -c 'import h5py, sys; sys.exit(0 if h5py.get_config().mpi else 1)' 2>/dev/null; }
if ((parallel == 0)); then
    say "$why: installing the plain h5py wheel; output will be gathered on rank 0"
    "$PY" -m pip install -q h5py
    if ! "$PY" -c 'from mpi4py import MPI' 2>/dev/null; then
        say "no MPI library found: installing MPICH from PyPI (mpiexec is $VENV/bin/mpiexec)"
        "$PY" -m pip install -q mpich
    fi
elif ! have_mpio; then
    say "building h5py from source with CC=$MPICC (HDF5: ${HDF5_DIR:-pkg-config $HDF5_PKGCONFIG_NAME}); takes ~3 min"
    "$PY" -m pip uninstall -q -y h5py >/dev/null 2>&1 || true
    # --no-cache-dir: pip's wheel cache does not remember CC/HDF5_MPI and would reuse a serial build.
    env HDF5_MPI=ON CC="$MPICC" HDF5_PKGCONFIG_NAME="$HDF5_PKGCONFIG_NAME" ${HDF5_DIR:+HDF5_DIR="$HDF5_DIR"} \
        "$PY" -m pip install -q --no-cache-dir --no-binary=h5py --no-build-isolation h5py
fi

# ---- 4. the package itself --------------------------------------------------------------------
"$PY" -m pip install -q -e ".[test]"

# ---- 4b. MDAnalysis for the H5MD reader tests, in a venv of its own --------------------------
# (MDAnalysis needs scipy, and with scipy installed Numba loads scipy's BLAS whenever its
# compiler starts: 0.24 s on every start of dd_sph; tests/readers_venv.py runs it from here)
READERS=.venv-readers
if ! "$READERS/bin/python" -c 'import MDAnalysis, h5py' 2>/dev/null; then
    say "installing MDAnalysis (the tests' H5MD reader) into $READERS"
    "$PYTHON" -m venv "$READERS"
    "$READERS/bin/python" -m pip install -q --upgrade pip
    "$READERS/bin/python" -m pip install -q "MDAnalysis>=2.7" h5py
fi

# ---- 5. verify ---------------------------------------------------------------------------------
"$PY" - <<'PYEOF'
import h5py, mpi4py
from mpi4py import MPI
lib = MPI.Get_library_version().splitlines()[0]
print(f"[setup] mpi4py {mpi4py.__version__} on {lib}")
print(f"[setup] h5py {h5py.__version__}, HDF5 {h5py.version.hdf5_version}, mpi={h5py.get_config().mpi}")
PYEOF
if ((parallel == 1)) && ! have_mpio; then
    say "ERROR: h5py was built without MPI. Check that MPICC points at the mpicc of the MPI your HDF5"
    say "was built with, and that HDF5_DIR or HDF5_PKGCONFIG_NAME names a *parallel* HDF5; then rerun"
    say "'make setup'. To go on without it: DD_SPH_SERIAL_HDF5=1 make setup (output gathered on rank 0)."
    exit 1
fi
say "ready: $VENV"
