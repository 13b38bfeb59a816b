#!/usr/bin/env bash
# Settled tank on 2 ranks: bash jobs/settled_tank.sh [extra dd-sph options]
set -euo pipefail
cd "$(dirname "$0")/.."
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
MPIRUN=${MPIRUN:-$(command -v mpirun.openmpi || command -v mpirun)}
exec "$MPIRUN" -n "${NRANKS:-2}" .venv/bin/dd-sph run jobs/settled_tank.toml "$@"
