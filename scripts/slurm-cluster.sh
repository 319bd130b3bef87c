#!/usr/bin/env bash
# A real single-node Slurm cluster for the sweep tests (and for trying `crossnorm sweep
# --executor slurm` on a workstation): munged, slurmctld and slurmd, all as root, all
# configured and kept under one state directory, so nothing of an existing Slurm or
# MUNGE set-up on the machine is read or changed.
#
#   scripts/slurm-cluster.sh start    # installs slurm-wlm + munge with apt-get if missing (root)
#   scripts/slurm-cluster.sh env      # prints `export SLURM_CONF=...` for the cluster's clients
#   scripts/slurm-cluster.sh status
#   scripts/slurm-cluster.sh stop     # stops exactly the daemons `start` started
#
# State directory: $CROSSNORM_SLURM_DIR (default /var/lib/crossnorm-slurm). Clients
# (sbatch, squeue, scontrol, crossnorm) find the cluster through SLURM_CONF.
#
# Why these settings: in a container without cgroup delegation only
# proctrack/linuxproc and task/none work; select/cons_tres with CR_Core hands each
# array element its own core(s); without slurmdbd there is no sacct, so
# jobcomp/filetxt records every finished element in jobcomp.txt.
set -euo pipefail

STATE=${CROSSNORM_SLURM_DIR:-/var/lib/crossnorm-slurm}
CONF=$STATE/slurm.conf
SOCKET=$STATE/munge/munge.socket.2
DAEMONS=(munged slurmctld slurmd)

die() { echo "slurm-cluster: $*" >&2; exit 1; }

# PID of daemon $1 if the process this script started is still alive (its pid file
# names it and /proc says it is that program), else nothing.
pid_of() {
  local f=$STATE/$1.pid pid
  [ -f "$f" ] || return 0
  pid=$(cat "$f")
  [ -n "$pid" ] && [ -r "/proc/$pid/comm" ] && [ "$(cat "/proc/$pid/comm")" = "$1" ] && echo "$pid"
  return 0
}

install_packages() {
  if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null \
    && command -v sbatch >/dev/null; then
    return
  fi
  [ "$(id -u)" = 0 ] || die "slurm-wlm and munge are not installed and installing them needs root"
  command -v apt-get >/dev/null || die "slurm-wlm and munge are not installed and there is no apt-get"
  echo "slurm-cluster: installing slurm-wlm and munge" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2
  apt-get install -y -qq slurm-wlm munge >&2
}

write_config() {
  local node_line host mem
  host=$(hostname -s)
  # The node's real layout (CPUs, sockets, cores, threads, memory), as slurmd sees it.
  node_line=$(slurmd -C | head -n 1)
  mem=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$node_line")
  # Leave room for the OS: Slurm refuses a node that reports less than it was promised.
  node_line=$(sed "s/RealMemory=[0-9]*/RealMemory=$((mem * 9 / 10))/" <<<"$node_line")
  cat >"$CONF.tmp" <<EOF
# Written by scripts/slurm-cluster.sh: a single-node cluster for tests.
ClusterName=crossnorm
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$SOCKET
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/spool
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
SlurmctldPort=${CROSSNORM_SLURMCTLD_PORT:-6817}
SlurmdPort=${CROSSNORM_SLURMD_PORT:-6818}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
JobCompType=jobcomp/filetxt
JobCompLoc=$STATE/jobcomp.txt
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
# Finished elements stay visible to squeue/scontrol for 5 minutes.
MinJobAge=300
KillWait=30
$node_line NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  mv "$CONF.tmp" "$CONF"
}

wait_for_node() {
  local i
  for i in $(seq 1 60); do
    if SLURM_CONF=$CONF sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
      return 0
    fi
    sleep 1
  done
  return 1
}

start() {
  install_packages
  [ "$(id -u)" = 0 ] || die "start needs root (slurmd runs jobs as their submitting user)"
  local running=0 d
  for d in "${DAEMONS[@]}"; do [ -n "$(pid_of "$d")" ] && running=$((running + 1)); done
  if [ "$running" = 3 ]; then
    echo "slurm-cluster: already running (state in $STATE)" >&2
    return
  fi
  [ "$running" = 0 ] || die "some daemons of $STATE are running and some are not; run '$0 stop' first"
  mkdir -p "$STATE/munge" "$STATE/ctld" "$STATE/spool"
  chmod 0700 "$STATE/munge"
  if [ ! -f "$STATE/munge.key" ]; then
    dd if=/dev/urandom of="$STATE/munge.key.tmp" bs=1024 count=1 status=none
    chmod 0400 "$STATE/munge.key.tmp"
    mv "$STATE/munge.key.tmp" "$STATE/munge.key"
  fi
  write_config
  # munged first: slurmctld and slurmd authenticate every message through it.
  munged --force --key-file="$STATE/munge.key" --socket="$SOCKET" \
    --pid-file="$STATE/munged.pid" --log-file="$STATE/munged.log" --seed-file="$STATE/munge.seed"
  slurmctld -f "$CONF"
  slurmd -f "$CONF"
  if ! wait_for_node; then
    echo "slurm-cluster: the node did not come up; the logs say:" >&2
    tail -n 5 "$STATE/slurmctld.log" "$STATE/slurmd.log" >&2 || true
    stop
    exit 1
  fi
  echo "slurm-cluster: up (state in $STATE); clients need: export SLURM_CONF=$CONF" >&2
}

stop() {
  local d pid i
  # Reverse order: slurmd, slurmctld, then munged that they talk through.
  for d in slurmd slurmctld munged; do
    pid=$(pid_of "$d")
    [ -n "$pid" ] || continue
    kill "$pid"
    for i in $(seq 1 50); do
      [ -d "/proc/$pid" ] || break
      sleep 0.2
    done
    if [ -d "/proc/$pid" ]; then kill -9 "$pid"; fi
    rm -f "$STATE/$d.pid"
  done
}

status() {
  local d pid
  for d in "${DAEMONS[@]}"; do
    pid=$(pid_of "$d")
    if [ -n "$pid" ]; then echo "$d: running (pid $pid)"; else echo "$d: not running"; fi
  done
  [ -f "$CONF" ] && SLURM_CONF=$CONF sinfo 2>/dev/null || true
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  status) status ;;
  env) echo "export SLURM_CONF=$CONF" ;;
  *) die "usage: $0 start|stop|status|env" ;;
esac
