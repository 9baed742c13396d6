#!/bin/bash
# Weak-scaling study of pdem on a SLURM cluster: fixed blocks per rank, rank counts
# 1, 2, 4, ... up to the job's task count, repeated runs; results in scaling/results/.
#
#   cd pdem && sbatch -N 4 -n 128 jobs/slurm/weak.sbatch
#   sbatch -n 2 jobs/slurm/weak.sbatch           # the size is a task count only: fits any node
#   PDEM_SIZES="10000 50000" PDEM_RANKS="1 8 64 128" sbatch -N 4 jobs/slurm/weak.sbatch
#
# The point at P ranks is a specimen of P x (blocks per rank) blocks. Every rank builds
# the whole specimen at set-up (0.3 GB + about 1.6 kB per block of the WHOLE specimen, per
# rank: 1.9 GB at 10^6 blocks), so keep that x ranks-per-node below a node's memory.
# Each point is its own `srun -n P python -m scaling.steps` step inside this allocation
# (scaling/weak.py launches them through $MPIRUN). Submit from the pdem checkout.
#
#SBATCH --job-name=pdem-weak
#SBATCH --ntasks=64
#SBATCH --cpus-per-task=1
#SBATCH --exclusive
#SBATCH --time=02:00:00
#SBATCH --output=pdem-%x-%j.out

set -eu
SIZES=${PDEM_SIZES:-50000}                   # blocks per rank, one study each
REGIME=${PDEM_REGIME:-bonded}                # bonded (pre-peak) or contact (post-peak)
REPEATS=${PDEM_REPEATS:-3}                   # processes per point; the median is reported
NTASKS=${SLURM_NTASKS:-2}

if command -v module >/dev/null 2>&1 && [ -z "${PDEM_NO_MODULES:-}" ]; then
    # shellcheck disable=SC2086
    module load ${PDEM_MODULES:-openmpi hdf5 python}
fi
if [ -n "${PDEM_VENV:-}" ]; then
    # shellcheck disable=SC1091
    source "$PDEM_VENV/bin/activate"
fi
cd "${SLURM_SUBMIT_DIR:-.}"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1   # one core per rank

# rank counts: powers of two up to the task count, and the task count itself
if [ -z "${PDEM_RANKS:-}" ]; then
    PDEM_RANKS=""
    p=1
    while [ "$p" -lt "$NTASKS" ]; do PDEM_RANKS="$PDEM_RANKS $p"; p=$((p * 2)); done
    PDEM_RANKS="$PDEM_RANKS $NTASKS"
fi

# the launcher scaling/weak.py puts in front of "-n P python -m scaling.steps ..."
if [ "${PDEM_LAUNCHER:-srun}" = srun ] && command -v srun >/dev/null 2>&1 && [ -n "${SLURM_JOB_ID:-}" ]; then
    export MPIRUN="srun ${PDEM_SRUN_ARGS:-} --cpu-bind=cores"
else
    export MPIRUN="mpirun"
fi

echo "weak scaling: blocks per rank $SIZES, ranks$PDEM_RANKS, regime $REGIME, $REPEATS repeats, launcher $MPIRUN"
# shellcheck disable=SC2086
${PDEM_DRY_RUN:+echo} python3 -m scaling.weak --sizes $SIZES --ranks $PDEM_RANKS --regime "$REGIME" \
    --repeats "$REPEATS"
