"""``pdem sweep --slurm``: the SLURM job-array script of a sweep (one array task per point).

Each array task runs ``pdem sweep SWEEP --out DIR --point $SLURM_ARRAY_TASK_ID``, which
runs (or resumes, or skips) that one point with ``srun -n P`` inside the task's
allocation. Before the time limit SLURM sends SIGUSR1 to the batch shell, which passes it
on: the point writes a checkpoint and stops, and the task submits itself again for that
array index (``--dependency=afterany`` on itself), up to ``PDEM_MAX_CHAIN`` times; the
script resubmits its own copy in DIR, not SLURM's spool copy. Afterwards
``pdem sweep SWEEP --out DIR --collect`` writes the table. See jobs/slurm/README.md.
"""

from __future__ import annotations

import os
import shlex
import sys

from .sweep import Sweep

SCRIPT = "sweep.sbatch"

TEMPLATE = r"""#!/bin/bash
# The points of {sweep_rel} as a SLURM job array, one array task per point
# (written by `pdem sweep --slurm`; jobs/slurm/README.md, "A parameter sweep").
#
#   sbatch {script}
#   sbatch --array=3,5 {script}        # only these points
#
# Each task runs `pdem sweep --point $SLURM_ARRAY_TASK_ID`: the point runs (srun -n $SLURM_NTASKS
# when it has more than one rank), resumes from its checkpoint, or is skipped if finished.
# SIGUSR1 before the time limit: the point checkpoints, and the task resubmits itself.
#
#SBATCH --job-name=pdem-sweep
#SBATCH --array=0-{last}
#SBATCH --ntasks={ranks}
#SBATCH --cpus-per-task=1
#SBATCH --time={time}
#SBATCH --signal=B:USR1@{signal_s}
#SBATCH --output={out}/slurm-%A_%a.out

set -u
SWEEP={sweep}
OUT={out}
SCRIPT={script}
NAMES=({names})
TASK=${{SLURM_ARRAY_TASK_ID:?run this script with sbatch (a job array)}}
NAME=${{NAMES[$TASK]}}
CHAIN=${{PDEM_CHAIN:-0}}
MAX_CHAIN=${{PDEM_MAX_CHAIN:-20}}
NTASKS=${{SLURM_NTASKS:-{ranks}}}
log() {{ echo "[pdem-sweep $(date '+%F %T') task $TASK ($NAME) job ${{SLURM_JOB_ID:-local}}] $*"; }}

if command -v module >/dev/null 2>&1 && [ -z "${{PDEM_NO_MODULES:-}}" ] && [ -n "${{PDEM_MODULES:-}}" ]; then
    # shellcheck disable=SC2086
    module load $PDEM_MODULES
fi
if [ -n "${{PDEM_VENV:-}}" ]; then
    # shellcheck disable=SC1091
    source "$PDEM_VENV/bin/activate"
fi
read -r -a PDEM <<< "${{PDEM_CMD:-{pdem}}}"
export PYTHONPATH={pythonpath}${{PYTHONPATH:+:$PYTHONPATH}}
cd {cwd} || exit 1

signalled=0
pid=""
forward() {{ signalled=1; interrupted=1; log "got SIG$1: the point checkpoints and stops"; [ -z "$pid" ] || kill -s USR1 "$pid" 2>/dev/null; }}
trap 'forward USR1' USR1
trap 'forward TERM' TERM
"${{PDEM[@]}}" sweep "$SWEEP" --out "$OUT" --point "$TASK" --ranks "$NTASKS" \
    --mpirun "srun ${{PDEM_SRUN_ARGS:-}} --kill-on-bad-exit=1" &
pid=$!
[ "$signalled" = 0 ] || kill -s USR1 "$pid" 2>/dev/null
while :; do
    interrupted=0
    wait "$pid"
    rc=$?
    [ "$interrupted" = 1 ] || break
done
trap - USR1 TERM
log "pdem sweep exited with status $rc"
if grep -q '"status": "stopped"' "$OUT/$NAME/sweep-point.json" 2>/dev/null; then
    if [ $((CHAIN + 1)) -ge "$MAX_CHAIN" ]; then
        log "$MAX_CHAIN jobs for this point: not resubmitting (go on with: sbatch --array=$TASK $SCRIPT)"
        exit 0
    fi
    log "not finished: resubmitting task $TASK to resume from its checkpoint"
    # shellcheck disable=SC2086
    ${{PDEM_SBATCH:-sbatch}} ${{PDEM_SBATCH_ARGS:-}} --array="$TASK" ${{SLURM_JOB_ID:+--dependency=afterany:$SLURM_JOB_ID}} \
        --export="ALL,PDEM_CHAIN=$((CHAIN + 1))" "$SCRIPT"
    exit 0
fi
exit "$rc"
"""


def write_array_script(sweep: Sweep, out: str, ranks: int, sweep_arg: str, time: str = "12:00:00",
                       signal_s: int = 300) -> tuple[str, str, str]:
    """Write DIR/sweep.sbatch; returns its path, the submit command and the collect command."""
    out_abs = os.path.abspath(out)
    os.makedirs(out_abs, exist_ok=True)
    path = os.path.join(out_abs, SCRIPT)
    sweep_abs = os.path.abspath(sweep.path)
    pdem = f"{sys.executable} -m pdem.cli"
    pythonpath = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    text = TEMPLATE.format(sweep_rel=sweep_arg, script=shlex.quote(path), last=len(sweep.points) - 1, ranks=ranks,
                           time=time, signal_s=signal_s, out=shlex.quote(out_abs), sweep=shlex.quote(sweep_abs),
                           names=" ".join(shlex.quote(p.name) for p in sweep.points), pdem=pdem,
                           pythonpath=shlex.quote(pythonpath), cwd=shlex.quote(os.getcwd()))
    with open(path, "w") as fh:
        fh.write(text)
    os.chmod(path, 0o755)
    collect = f"pdem sweep {shlex.quote(sweep_arg)} --out {shlex.quote(out)} --collect && pdem plot {shlex.quote(out)}"
    return path, f"sbatch {shlex.quote(os.path.relpath(path))}", collect
