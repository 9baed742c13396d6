#!/bin/bash
# A long pdem run that checkpoints before the time limit and resubmits itself until done.
#
#   sbatch jobs/slurm/production.sbatch JOB.toml OUT_DIR [pdem run options, e.g. --set ...]
#
# 300 s before the time limit SLURM sends SIGUSR1 to this script (B: = the batch shell),
# which forwards it to pdem. pdem finishes its current history interval, writes
# results.h5, summary.json (stop_reason "signal") and checkpoint.h5, and exits with 0.
# The script then reads OUT_DIR/summary.json and, if the run has not finished, submits
# itself again; the next job sees OUT_DIR/checkpoint.h5 and runs `pdem resume OUT_DIR`.
# See jobs/slurm/README.md.
#
# The size is a task count only, so that `sbatch -n 2 ...` works on any node; give nodes with
# `-N 8 -n 256` (on the command line, -n replaces the --ntasks below; SLURM places the tasks).
#
#SBATCH --job-name=pdem
#SBATCH --ntasks=64
#SBATCH --cpus-per-task=1
#SBATCH --time=12:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --output=%x-%j.out

set -u

JOB=${1:?usage: sbatch production.sbatch JOB.toml OUT_DIR [pdem run options]}
OUT=${2:?usage: sbatch production.sbatch JOB.toml OUT_DIR [pdem run options]}
shift 2
RUN_OPTS=("$@")

# Knobs (environment; sbatch passes the submitting shell's environment on by default).
CHAIN=${PDEM_CHAIN:-0}                       # how many jobs of this chain ran before this one
MAX_CHAIN=${PDEM_MAX_CHAIN:-20}              # stop resubmitting after this many jobs
CKPT_MIN=${PDEM_CHECKPOINT_MINUTES:-30}      # periodic checkpoint: at most this much is lost to a hard kill
SBATCH_CMD=${PDEM_SBATCH:-sbatch}            # set to "echo sbatch" to see the resubmission only
SBATCH_ARGS=${PDEM_SBATCH_ARGS:-}            # extra options for the resubmission (e.g. -A project)
SRUN_ARGS=${PDEM_SRUN_ARGS:-}                # e.g. --mpi=pmix, if the site needs it
NTASKS=${SLURM_NTASKS:-1}
# this script as submitted: SLURM runs a spool copy ($0) that is gone after the job
if [ -z "${PDEM_SCRIPT:-}" ] && [ -n "${SLURM_JOB_ID:-}" ] && command -v scontrol >/dev/null 2>&1; then
    PDEM_SCRIPT=$(scontrol show job "$SLURM_JOB_ID" 2>/dev/null | sed -n 's/^ *Command=\([^ ]*\).*/\1/p' | head -n 1)
    [ -f "$PDEM_SCRIPT" ] || PDEM_SCRIPT=""
fi
SCRIPT=${PDEM_SCRIPT:-$0}

log() { echo "[pdem-production $(date '+%F %T') job ${SLURM_JOB_ID:-local}] $*"; }

# --- software: modules if the site has them, then an optional virtual environment
if command -v module >/dev/null 2>&1 && [ -z "${PDEM_NO_MODULES:-}" ]; then
    # shellcheck disable=SC2086
    module load ${PDEM_MODULES:-openmpi hdf5 python}
fi
if [ -n "${PDEM_VENV:-}" ]; then
    # shellcheck disable=SC1091
    source "$PDEM_VENV/bin/activate"
fi
read -r -a PDEM <<< "${PDEM_CMD:-pdem}"      # e.g. PDEM_CMD="python3 -m pdem.cli"
cd "${SLURM_SUBMIT_DIR:-.}" || exit 1

# --- state of OUT: finished, resumable, or new
stop_reason() {  # stop_reason of OUT/summary.json, or "none"
    python3 -c 'import json, sys
try:
    print(json.load(open(sys.argv[1])).get("stop_reason") or "none")
except (OSError, ValueError):
    print("none")' "$OUT/summary.json"
}
finished() { case "$1" in max_steps|max_strain|softened) return 0 ;; *) return 1 ;; esac; }

reason=$(stop_reason)
if finished "$reason"; then
    log "$OUT already finished (stop_reason $reason); nothing to do"
    exit 0
fi
if [ -f "$OUT/checkpoint.h5" ]; then
    CMD=("${PDEM[@]}" resume "$OUT" --quiet)
    log "resuming $OUT from its checkpoint (job $((CHAIN + 1)) of at most $MAX_CHAIN)"
else
    CMD=("${PDEM[@]}" run "$JOB" --out "$OUT" --quiet --set "output.checkpoint_minutes=$CKPT_MIN" "${RUN_OPTS[@]}")
    log "starting $JOB into $OUT on $NTASKS ranks"
fi

# --- launch: srun inside SLURM, mpirun elsewhere (or when PDEM_LAUNCHER=mpirun)
if [ "${PDEM_LAUNCHER:-srun}" = srun ] && command -v srun >/dev/null 2>&1 && [ -n "${SLURM_JOB_ID:-}" ]; then
    read -r -a extra <<< "$SRUN_ARGS"
    LAUNCH=(srun "${extra[@]}" --kill-on-bad-exit=1 --cpu-bind=cores)
else
    LAUNCH=(mpirun -n "$NTASKS")  # Open MPI built with SLURM support reads the allocation itself
fi

log "${LAUNCH[*]} ${CMD[*]}"
if [ -n "${PDEM_DRY_RUN:-}" ]; then
    log "dry run: not launching"
    exit 0
fi

# pdem runs in the background so that this shell can take SIGUSR1 / SIGTERM and pass it on.
signalled=0
pid=""
forward() {  # pdem treats SIGUSR1 and SIGTERM alike; srun and mpirun pass SIGUSR1 on to every
    signalled=1  # rank, while mpirun answers SIGTERM by tearing the job down: always send USR1
    interrupted=1
    log "got SIG$1: asking pdem to checkpoint and stop"
    [ -z "$pid" ] || kill -s USR1 "$pid" 2>/dev/null
}
trap 'forward USR1' USR1
trap 'forward TERM' TERM

"${LAUNCH[@]}" "${CMD[@]}" &
pid=$!
[ "$signalled" = 0 ] || kill -s USR1 "$pid" 2>/dev/null  # a signal that came before the launch
while :; do
    interrupted=0
    wait "$pid"
    rc=$?
    # a trapped signal makes wait return early (status > 128): wait again for pdem's status
    [ "$interrupted" = 1 ] || break
done
trap - USR1 TERM

reason=$(stop_reason)
log "pdem exited with status $rc, stop_reason $reason"
if finished "$reason"; then
    log "run complete: $OUT"
    exit 0
fi
case $rc in
    2) log "bad input: not resubmitting"; exit 2 ;;
    3) log "the run blew up (see $OUT/summary.json): not resubmitting"; exit 3 ;;
esac
if [ "$reason" != signal ] && [ "$signalled" = 0 ]; then
    log "pdem stopped (status $rc) without finishing and without a signal: not resubmitting"
    exit $((rc == 0 ? 1 : rc))
fi
if [ ! -f "$OUT/checkpoint.h5" ]; then
    log "no checkpoint in $OUT: cannot resume"
    exit 1
fi
if [ $((CHAIN + 1)) -ge "$MAX_CHAIN" ]; then
    log "$MAX_CHAIN jobs in this chain: not resubmitting; to go on: cd $(printf %q "$PWD") && sbatch -n $NTASKS" \
        "$(printf '%q ' "$SCRIPT" "$JOB" "$OUT" "${RUN_OPTS[@]}")"
    exit 0
fi
log "not finished: resubmitting to resume from $OUT/checkpoint.h5"
# shellcheck disable=SC2086
$SBATCH_CMD $SBATCH_ARGS ${SLURM_JOB_ID:+--dependency=afterany:$SLURM_JOB_ID} ${SLURM_NTASKS:+-n $SLURM_NTASKS} \
    --export="ALL,PDEM_CHAIN=$((CHAIN + 1)),PDEM_SCRIPT=$SCRIPT" "$SCRIPT" "$JOB" "$OUT" "${RUN_OPTS[@]}"
