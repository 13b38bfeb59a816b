#!/usr/bin/env bash
# The LJ melt on a Slurm cluster: sbatch jobs/slurm_lj_melt.sbatch
# Set up once on a login node with the site's modules (see README, "On a cluster"):
#   module load openmpi hdf5-parallel && MPICC=$(which mpicc) HDF5_DIR=$HDF5_ROOT make setup
#SBATCH --job-name=dd_sph_lj_melt
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=4
#SBATCH --cpus-per-task=1
#SBATCH --time=00:30:00
#SBATCH --output=lj_melt_%j.log
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"
# module load openmpi hdf5-parallel        # the same modules as at set-up
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.numba_cache}
srun .venv/bin/dd-sph run jobs/lj_melt.toml --threads "${SLURM_CPUS_PER_TASK:-1}" \
     --set system.cells=[40,40,40]
