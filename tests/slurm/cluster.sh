#!/usr/bin/env bash
# A one-node Slurm cluster (node = this machine) for tests: munged, slurmctld and slurmd, every
# config, key, state, spool, log and pid file under one scratch directory.
#
#   tests/slurm/cluster.sh start DIR   # write DIR/slurm.conf, start the daemons, wait until idle
#   tests/slurm/cluster.sh stop DIR    # stop the daemons started in DIR; DIR is left to inspect
#
# A caller running Slurm commands (sbatch, sinfo, scontrol...) against it must
#   export SLURM_CONF=DIR/slurm.conf
# and nothing else: slurm.conf names the private munge socket (AuthInfo=socket=...), which the
# client commands read from there too.
#
# Slurm talks TCP (ports 6817 and 6818), so `start` runs only in a private network namespace with
# loopback alone up, the project's rule for anything that starts a server:
#   unshare -n -- sh -c 'ip link set lo up && tests/slurm/cluster.sh start DIR && ...'
# (tests/slurm/run_array.sh does all of it). Needs root (munged and slurmd run as root) and the
# Debian packages slurm-wlm and munge; it installs nothing and writes nothing outside DIR.
set -euo pipefail

usage() { echo "usage: $0 start|stop DIR" >&2; exit 2; }
[ $# = 2 ] || usage
action=$1
mkdir -p "$2"
dir=$(realpath "$2")
conf=$dir/slurm.conf
export SLURM_CONF=$conf

# A daemon that has exited may linger as a zombie until init reaps it: that counts as gone.
running() {
    local stat
    stat=$(cat "/proc/$1/stat" 2>/dev/null) || return 1
    stat=${stat##*) }
    [ "${stat%% *}" != Z ]
}

# Kill the daemon whose pid file is $1 if it is still the one started here (its command line names
# DIR, so a reused pid is left alone), and wait until it has gone.
stop_daemon() {
    local pidfile=$1 pid
    [ -s "$pidfile" ] || return 0
    pid=$(cat "$pidfile")
    if [ -r "/proc/$pid/cmdline" ] && tr '\0' ' ' <"/proc/$pid/cmdline" | grep -qF "$dir/"; then
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 100); do
            running "$pid" || break
            sleep 0.1
        done
        if running "$pid"; then
            echo "cluster.sh: $(basename "$pidfile" .pid) ($pid) ignored SIGTERM for 10 s: SIGKILL" >&2
            kill -KILL "$pid" 2>/dev/null || true
        fi
    fi
    rm -f "$pidfile"
}

stop_all() {
    stop_daemon "$dir/run/slurmd.pid"
    stop_daemon "$dir/run/slurmctld.pid"
    stop_daemon "$dir/run/munged.pid"
}

print_logs() {
    local log
    for log in "$dir"/log/*.log; do
        [ -e "$log" ] || continue
        echo "----- $log (last 40 lines)" >&2
        tail -n 40 "$log" >&2
    done
}

fail() {
    echo "cluster.sh: $*" >&2
    print_logs
    stop_all
    exit 1
}

case $action in
stop)
    stop_all
    exit 0
    ;;
start) ;;
*) usage ;;
esac

if ip -o link show | grep -qv ': lo:'; then
    echo "cluster.sh: start only in a private network namespace with loopback alone, e.g." >&2
    echo "  unshare -n -- sh -c 'ip link set lo up && $0 start $dir'" >&2
    exit 1
fi
# Slurm resolves even its listening address with AI_ADDRCONFIG, and glibc counts no IPv4 address
# configured while 127.0.0.1 is the only one: a second loopback address makes it count. The
# namespace is private, so this changes nothing outside it.
ip -o addr show dev lo | grep -qF ' 127.0.0.2/' || ip addr add 127.0.0.2/32 dev lo
for tool in munged mungekey slurmctld slurmd sinfo; do
    command -v "$tool" >/dev/null || { echo "cluster.sh: $tool missing (apt-get install slurm-wlm munge)" >&2; exit 1; }
done

# Started twice on one DIR: the daemons of the first start go first.
stop_all
mkdir -p "$dir"/{munge,state,spool,log,run}
# munged wants the socket's directory writable by root alone and the key readable by root alone.
chmod 755 "$dir/munge"

key=$dir/munge/munge.key
socket=$dir/munge/munge.socket
[ -s "$key" ] || mungekey --create --keyfile="$key"
chmod 400 "$key"
# --force: munged also wants every directory above the socket searchable by all users, which a
# caller's mktemp directory (0700) is not; every client here runs as root, so none is shut out.
munged --force --socket="$socket" --key-file="$key" --pid-file="$dir/run/munged.pid" \
    --log-file="$dir/log/munged.log" --seed-file="$dir/munge/munged.seed" \
    || fail "munged did not start"

# slurmd finds its node by the hostname; every address is loopback, whatever the name resolves to.
host=$(hostname -s)
cat >"$conf" <<EOF
# Written by tests/slurm/cluster.sh: a one-node cluster on loopback, no accounting, no cgroups.
ClusterName=sheartwin-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=6817
SlurmdPort=6818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$socket
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
# No cgroups: processes tracked through /proc, tasks not confined.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
# The node as configured here, whatever slurmd counts in the hardware; back in service on its own.
SlurmdParameters=config_overrides
ReturnToService=2
SlurmdTimeout=30
# A job whose dependency can never be met (afterok on a failed array) is cancelled, not left
# pending. Pending jobs are looked at 0.1 s after a change, not 2 s (sched_min_interval, in us).
DependencyParameters=kill_invalid_depend
SchedulerParameters=sched_min_interval=100000,batch_sched_delay=0
# Finished jobs stay visible to scontrol (there is no accounting database) for 5 s or more: long
# enough for sbatch --wait, which polls every 2 s and, with MinJobAge above 5 s, backs off to 8
# and 32 s between polls.
MinJobAge=5
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF

slurmctld -f "$conf" || fail "slurmctld did not start"
slurmd -f "$conf" || fail "slurmd did not start"

# Bounded wait for the node to come up idle (sinfo itself retries for a while when slurmctld is
# not answering, hence the deadline on the clock and the timeout on each call).
alive() { [ -s "$dir/run/$1.pid" ] && running "$(cat "$dir/run/$1.pid")"; }
state=
# The daemons fork into the background and write their pid files a moment later.
grace=$((SECONDS + 3))
deadline=$((SECONDS + 30))
while [ "$SECONDS" -lt "$deadline" ]; do
    state=$(timeout 5 sinfo -h -N -o %t 2>/dev/null || true)
    [ "$state" = idle ] && break
    for daemon in munged slurmctld slurmd; do
        alive "$daemon" || [ "$SECONDS" -lt "$grace" ] || fail "$daemon exited"
    done
    sleep 0.2
done
[ "$state" = idle ] || fail "node not idle after 30 s (sinfo says '${state:-nothing}')"
echo "cluster.sh: node $host idle; export SLURM_CONF=$conf"
