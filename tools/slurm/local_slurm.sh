#!/usr/bin/env bash
# A private Slurm cluster on this host, for tide's farm tests and for trying `--farm slurm`
# on one machine: munged, slurmctld and two slurmd ("nodes" tide1 and tide2, the host's
# cores each), all as root, no systemd, state under ROOT.
#
#   tools/slurm/local_slurm.sh start ROOT   prints the `export SLURM_CONF=...` to use
#   tools/slurm/local_slurm.sh stop ROOT    stops every daemon it started, by PID
#
# Needs: apt-get install slurm-wlm slurmctld slurmd slurm-client munge
set -euo pipefail

cmd=${1:?usage: local_slurm.sh start|stop ROOT}
root=$(realpath -m "${2:?usage: local_slurm.sh start|stop ROOT}")
ctld_port=${TIDE_SLURM_PORT:-16817}

stop() {
  for pidfile in "$root"/slurmd-*.pid "$root"/slurmctld.pid "$root"/munge/run/munged.pid; do
    [ -f "$pidfile" ] || continue
    pid=$(cat "$pidfile")
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
    rm -f "$pidfile"
  done
}

case "$cmd" in
  stop) stop; exit 0 ;;
  start) ;;
  *) echo "usage: local_slurm.sh start|stop ROOT" >&2; exit 2 ;;
esac

for exe in munged slurmctld slurmd sbatch; do
  command -v "$exe" >/dev/null || [ -x "/usr/sbin/$exe" ] || {
    echo "local_slurm: $exe not found; install: apt-get install slurm-wlm slurmctld slurmd slurm-client munge" >&2
    exit 3
  }
done
[ "$(id -u)" -eq 0 ] || { echo "local_slurm: must run as root (the daemons switch users)" >&2; exit 3; }

stop
mkdir -p "$root"/{munge/run,munge/lib,state,spool,log}
# munged refuses a socket directory others cannot enter, and keys or seeds others can read.
chown -R munge:munge "$root/munge"
chmod 0755 "$root/munge" "$root/munge/run"
chmod 0700 "$root/munge/lib"
[ -f /etc/munge/munge.key ] || /usr/sbin/mungekey --create >/dev/null 2>&1 || create-munge-key -f
socket="$root/munge/run/munge.socket.2"
runuser -u munge -- /usr/sbin/munged --socket="$socket" --pid-file="$root/munge/run/munged.pid" \
  --log-file="$root/munge/lib/munged.log" --seed-file="$root/munge/lib/munged.seed"

cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 / 4 ))
host=$(hostname -s)
cat > "$root/slurm.conf" <<CONF
ClusterName=tidelocal
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
SlurmctldPort=$ctld_port
StateSaveLocation=$root/state
SlurmdSpoolDir=$root/spool/%n
SlurmctldPidFile=$root/slurmctld.pid
SlurmdPidFile=$root/slurmd-%n.pid
SlurmctldLogFile=$root/log/slurmctld.log
SlurmdLogFile=$root/log/slurmd-%n.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/affinity
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$root/log/jobcomp.txt
MpiDefault=none
SchedulerType=sched/backfill
SchedulerParameters=sched_min_interval=100000,batch_sched_delay=0
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MinJobAge=600
MaxArraySize=10001
NodeName=tide1 NodeHostname=$host NodeAddr=127.0.0.1 Port=$((ctld_port + 1)) CPUs=$cpus RealMemory=$mem State=UNKNOWN
NodeName=tide2 NodeHostname=$host NodeAddr=127.0.0.1 Port=$((ctld_port + 2)) CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=tide Nodes=tide1,tide2 Default=YES MaxTime=INFINITE State=UP
CONF

export SLURM_CONF="$root/slurm.conf"
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF" -N tide1
slurmd -f "$SLURM_CONF" -N tide2
# Ready when both nodes take work.
for _ in $(seq 100); do
  if [ "$(sinfo -h -N -t idle -o %N 2>/dev/null | sort -u | wc -l)" -ge 2 ]; then
    echo "export SLURM_CONF=$SLURM_CONF"
    exit 0
  fi
  sleep 0.2
done
echo "local_slurm: the nodes did not come up; see $root/log" >&2
sinfo >&2 || true
exit 4
