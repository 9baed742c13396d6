#!/bin/bash
# A one-node SLURM on this machine, for the real-scheduler tests (tests/slurm, `make test-slurm`):
# installs Debian's slurmctld, slurmd and munge if they are missing (root and apt-get needed),
# writes a slurm.conf with NodeName=localhost into $PDEM_SLURM_DIR (default /tmp/pdem-slurm),
# and starts munged, slurmctld and slurmd. Prints `export SLURM_CONF=...` for the clients.
#
#   bash scripts/slurm-local.sh            # set up and start (a second call only checks)
#   bash scripts/slurm-local.sh stop       # stop the daemons it started
#
# Nothing outside $PDEM_SLURM_DIR is changed but the packages and munge's key, which the
# package creates. Exit status 0: up (sinfo answers); 1: could not be set up (message on stderr).
set -u
DIR=${PDEM_SLURM_DIR:-/tmp/pdem-slurm}
CONF=$DIR/slurm.conf
say() { echo "slurm-local: $*" >&2; }

stop() {
    for d in slurmd slurmctld; do
        [ -f "$DIR/$d.pid" ] && kill "$(cat "$DIR/$d.pid")" 2>/dev/null
        rm -f "$DIR/$d.pid"
    done
    return 0
}
if [ "${1:-}" = stop ]; then stop; exit 0; fi

if [ "$(id -u)" != 0 ]; then say "needs root (to install and run slurmd)"; exit 1; fi
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null \
        || ! command -v sbatch >/dev/null; then
    command -v apt-get >/dev/null || { say "no apt-get: install slurmctld, slurmd and munge by hand"; exit 1; }
    say "installing slurmctld slurmd slurm-client munge"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q slurmctld slurmd slurm-client munge >"$DIR.apt.log" 2>&1 \
        || { apt-get update -q >>"$DIR.apt.log" 2>&1 && apt-get install -y -q slurmctld slurmd slurm-client munge \
             >>"$DIR.apt.log" 2>&1; } || { say "apt-get install failed (see $DIR.apt.log)"; exit 1; }
fi
export SLURM_CONF=$CONF
if [ -f "$CONF" ] && timeout 10 sinfo -h >/dev/null 2>&1; then
    echo "export SLURM_CONF=$CONF"
    exit 0
fi
mkdir -p "$DIR/spool/ctld" "$DIR/spool/d" "$DIR/log"

# munge: the package made a key; start the daemon as its user
if ! pgrep -x munged >/dev/null; then
    [ -f /etc/munge/munge.key ] || { mungekey -c 2>/dev/null || dd if=/dev/urandom of=/etc/munge/munge.key bs=1k count=1 2>/dev/null; }
    chown munge:munge /etc/munge/munge.key 2>/dev/null; chmod 400 /etc/munge/munge.key
    mkdir -p /run/munge && chown munge:munge /run/munge
    runuser -u munge -- /usr/sbin/munged || { say "munged did not start"; exit 1; }
fi

CPUS=$(nproc)
MEM=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
cat >"$CONF" <<CONF
# one-node SLURM for pdem's tests (scripts/slurm-local.sh)
ClusterName=pdem-local
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$DIR/spool/ctld
SlurmdSpoolDir=$DIR/spool/d
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
SlurmctldPort=${PDEM_SLURMCTLD_PORT:-6817}
SlurmdPort=${PDEM_SLURMD_PORT:-6818}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/affinity
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MinJobAge=600
InactiveLimit=0
KillWait=30
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=localhost CPUs=$CPUS RealMemory=$MEM State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF

stop
slurmctld -f "$CONF" -i || { say "slurmctld did not start (see $DIR/log/slurmctld.log)"; exit 1; }
slurmd -f "$CONF" || { say "slurmd did not start (see $DIR/log/slurmd.log)"; exit 1; }
for _ in $(seq 50); do
    if sinfo -h -o %T 2>/dev/null | grep -q idle; then
        echo "export SLURM_CONF=$CONF"
        exit 0
    fi
    sleep 0.2
done
say "the node did not come up: $(sinfo -h 2>&1 | head -n 1) (see $DIR/log/)"
exit 1
