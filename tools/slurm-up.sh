#!/usr/bin/env bash
# Starts a single-node Slurm on this machine, as root, for the `reefscout evaluate` Slurm
# test and for trying the sbatch scripts by hand: munged (as the munge user), slurmctld and
# slurmd, with this host as the controller and the one compute node, and one partition
# `debug` over it. State, spool, pid and log files live under $SLURM_UP_DIR (default
# /var/lib/reefscout-slurm). Idempotent: daemons already answering are left alone.
# Prints the reason and exits non-zero when Slurm cannot be started.
set -euo pipefail
[ "$(id -u)" -eq 0 ] || { echo "slurm-up: must run as root (slurmd runs jobs as any user)" >&2; exit 1; }
for bin in munged munge unmunge slurmctld slurmd sinfo scontrol; do
    command -v "$bin" >/dev/null 2>&1 || [ -x "/usr/sbin/$bin" ] || {
        echo "slurm-up: $bin is missing (apt-get install slurm-wlm munge; tools/setup.sh does it)" >&2; exit 1; }
done
export PATH="$PATH:/usr/sbin"
ROOT="${SLURM_UP_DIR:-/var/lib/reefscout-slurm}"
HOST="$(hostname -s)"
CPUS="$(nproc)"
MEM_MB="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
mkdir -p "$ROOT"/{state,spool,log,run} /etc/slurm

# munge: a key, a run folder owned by munge, and munged running as munge.
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    if [ ! -s /etc/munge/munge.key ]; then
        mkdir -p /etc/munge
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    fi
    chown munge:munge /etc/munge/munge.key; chmod 400 /etc/munge/munge.key
    mkdir -p /run/munge /var/log/munge /var/lib/munge
    chown munge:munge /run/munge /var/log/munge /var/lib/munge
    su -s /bin/sh munge -c /usr/sbin/munged
    for _ in $(seq 1 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
    munge -n | unmunge >/dev/null 2>&1 || { echo "slurm-up: munged started but munge -n | unmunge fails" >&2; exit 1; }
fi

CONF=/etc/slurm/slurm.conf
NEW="$(mktemp)"
cat >"$NEW" <<CONF_EOF
# Written by reefscout tools/slurm-up.sh: a single-node Slurm.
ClusterName=reefscout
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$ROOT/state
SlurmdSpoolDir=$ROOT/spool
SlurmctldPidFile=$ROOT/run/slurmctld.pid
SlurmdPidFile=$ROOT/run/slurmd.pid
SlurmctldLogFile=$ROOT/log/slurmctld.log
SlurmdLogFile=$ROOT/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=300
KillWait=5
Waittime=0
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF_EOF
changed=1
if [ -f "$CONF" ] && cmp -s "$NEW" "$CONF"; then changed=0; fi
mv "$NEW" "$CONF"; chmod 644 "$CONF"

alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
if [ "$changed" = 1 ]; then
    # A new configuration: restart daemons this script started before.
    for pid in "$ROOT/run/slurmd.pid" "$ROOT/run/slurmctld.pid"; do
        if alive "$pid"; then kill "$(cat "$pid")"; sleep 1; fi
    done
fi
alive "$ROOT/run/slurmctld.pid" || slurmctld
for _ in $(seq 1 50); do scontrol ping 2>/dev/null | grep -q UP && break; sleep 0.2; done
scontrol ping 2>/dev/null | grep -q UP || {
    echo "slurm-up: slurmctld does not answer; see $ROOT/log/slurmctld.log:" >&2
    tail -5 "$ROOT/log/slurmctld.log" >&2 || true; exit 1; }
alive "$ROOT/run/slurmd.pid" || slurmd
for _ in $(seq 1 100); do
    state="$(sinfo -h -n "$HOST" -o %t 2>/dev/null || true)"
    case "$state" in idle*|mix*|alloc*) break ;; esac
    sleep 0.2
done
state="$(sinfo -h -n "$HOST" -o %t 2>/dev/null || true)"
case "$state" in
    idle*|mix*|alloc*) ;;
    down*|drain*) scontrol update NodeName="$HOST" State=RESUME >/dev/null 2>&1 || true ;;
    *) echo "slurm-up: node $HOST is '${state:-absent}'; see $ROOT/log/slurmd.log:" >&2
       tail -5 "$ROOT/log/slurmd.log" >&2 || true; exit 1 ;;
esac
echo "slurm-up: node $HOST ($CPUS CPUs) is $(sinfo -h -n "$HOST" -o %t); state under $ROOT"
