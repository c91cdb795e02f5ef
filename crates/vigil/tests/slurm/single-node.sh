#!/bin/bash
# A single-node Slurm cluster in a private network namespace (run it under `unshare --net` as
# root: the namespace has only its own loopback interface, so no daemon started here can be
# reached from outside), then a job array of scripts/slurm/reproduce.sbatch on it. Every
# daemon started here is stopped by its PID on exit.
#
# Usage: single-node.sh WORK VIGIL TASKS PRESET SBATCH_SCRIPT
set -euo pipefail
work="$1" vigil="$2" tasks="$3" preset="$4" script="$5"
ip link set lo up
# glibc's getaddrinfo(AF_INET, AI_ADDRCONFIG), which Slurm uses, wants an IPv4 address other
# than 127/8 configured; one on the namespace's own loopback is reachable from nowhere else.
ip addr add 10.254.254.1/32 dev lo
mkdir -p "$work/state" "$work/spool" "$work/log"
pids=()
stop() {
    for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
}
trap stop EXIT

munged --force --foreground --socket="$work/munge.socket" --key-file=/etc/munge/munge.key \
    --pid-file="$work/munged.pid" --log-file="$work/log/munged.log" \
    --seed-file="$work/munge.seed" &
pids+=($!)

cpus="$(nproc)"
cat > "$work/slurm.conf" <<CONF
ClusterName=vigil-test
SlurmctldHost=localhost
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$work/munge.socket
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
MailProg=/bin/true
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=test Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$work/slurm.conf"
for _ in $(seq 50); do [ -S "$work/munge.socket" ] && break; sleep 0.1; done

slurmctld -D -i -f "$SLURM_CONF" &
pids+=($!)
slurmd -D -N localhost -f "$SLURM_CONF" &
pids+=($!)
deadline=$((SECONDS + 60))
state=""
while [ "$SECONDS" -lt "$deadline" ]; do
    state="$(timeout 5 sinfo -h -n localhost -o %T 2>/dev/null || true)"
    [ "$state" = "idle" ] && break
    sleep 0.5
done
if [ "$state" != "idle" ]; then
    echo "slurm did not come up (node state: '$state')" >&2
    cat "$work/log/slurmctld.log" "$work/log/slurmd.log" >&2 || true
    exit 1
fi

# --wait: sbatch returns when every task has ended, non-zero if one failed.
if ! sbatch --wait --array="1-$tasks" --cpus-per-task=1 --output="$work/log/task-%A_%a.log" \
    --export="ALL,VIGIL=$vigil,PRESET=$preset,GRID_ROOT=$work/grid" "$script"; then
    cat "$work"/log/task-*.log >&2 || true
    exit 1
fi
cat "$work"/log/task-*.log
