#!/bin/bash
# SLURM template: one warpdem triaxial test on N ranks (one rank per core; Warp's CPU launches
# are serial, so parallelism comes only from ranks). Edit the resources and the settings.
#SBATCH --job-name=warpdem-triax
#SBATCH --nodes=1
#SBATCH --ntasks=32
#SBATCH --cpus-per-task=1
#SBATCH --time=04:00:00
#SBATCH --output=warpdem-%j.log
set -euo pipefail
source "${WARPDEM_VENV:-$HOME/warpdem/.venv}/bin/activate"
export WARP_CACHE_PATH="${WARP_CACHE_PATH:-$HOME/.cache/warp}"
# compile the kernels once before the parallel run, so ranks only load them from the cache
python -m warpdem bench --particles 50 --steps 1 > /dev/null
srun python -m warpdem triax --config "${1:-triax.toml}" --output-dir "run-${SLURM_JOB_ID}"
