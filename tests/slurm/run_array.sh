#!/usr/bin/env bash
# Run sbatch scripts (job arrays) on a throwaway one-node Slurm cluster, in a private network
# namespace with loopback alone up, and exit with their status.
#
#   tests/slurm/run_array.sh SCRIPT.sbatch [SCRIPT.sbatch...] [SBATCH_ARG...]
#
# The scripts go in in order, each after the one before it with --dependency=afterok:JOBID (a job
# whose dependency fails is cancelled: kill_invalid_depend in slurm.conf); each is submitted with
# `sbatch --wait`, whose status is the highest of its tasks' exit statuses, and the run waits for
# them all. The arguments from the first one that begins with `-` on go to every sbatch (a lone
# `--` before them is dropped). Exit status: the highest of the sbatch --wait statuses, or 1 when
# they are all 0 but a task did not complete (e.g. the last job cancelled). Jobs inherit the
# caller's environment (sbatch's default --export=ALL) and working directory.
#
# The cluster lives in $SLURM_DIR when set (the caller removes it), else in a new mktemp
# directory that is left in place. Printed at the end: its path, the jobs' output files
# (out/%x_%A_%a.out, unless a script or argument names its own --output), the daemons' logs
# (log/). Needs root, unshare, ip, stdbuf, and the Debian packages slurm-wlm and munge.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)

scripts=()
while [ $# -gt 0 ] && [ "${1#-}" = "$1" ]; do
    [ -f "$1" ] || { echo "run_array.sh: no sbatch script $1" >&2; exit 2; }
    scripts+=("$(realpath "$1")")
    shift
done
[ "${1:-}" = -- ] && shift
[ ${#scripts[@]} -gt 0 ] || { sed -n '5p' "$0" >&2; exit 2; }

# Everything below runs in a private network namespace: re-enter this script there once.
if [ -z "${RUN_ARRAY_NETNS:-}" ]; then
    export RUN_ARRAY_NETNS=1
    # shellcheck disable=SC2016 # $@ belongs to the inner shell
    exec unshare -n -- sh -c 'ip link set lo up && exec bash "$@"' sh "$0" "${scripts[@]}" -- "$@"
fi
unset RUN_ARRAY_NETNS

dir=${SLURM_DIR:-$(mktemp -d -t slurm-cluster.XXXXXX)}
mkdir -p "$dir/out"
dir=$(realpath "$dir")
waiters=()
# shellcheck disable=SC2317 # run by the traps
cleanup() {
    [ ${#waiters[@]} = 0 ] || kill "${waiters[@]}" 2>/dev/null || true
    "$here/cluster.sh" stop "$dir"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
"$here/cluster.sh" start "$dir"
export SLURM_CONF=$dir/slurm.conf

job_id() { sed -n 's/^Submitted batch job \([0-9]*\)$/\1/p' "$1"; }
jobs=()
for i in "${!scripts[@]}"; do
    args=(--wait --output="$dir/out/%x_%A_%a.out")
    [ "$i" = 0 ] || args+=(--dependency="afterok:${jobs[i - 1]}")
    out=$dir/sbatch_$i.txt
    : >"$out"
    # sbatch --wait prints "Submitted batch job N", then blocks until the job has ended: line
    # buffered, so N can be read while it waits.
    stdbuf -oL sbatch "${args[@]}" "$@" "${scripts[i]}" >"$out" &
    waiters+=("$!")
    job=$(job_id "$out")
    while [ -z "$job" ] && kill -0 "$!" 2>/dev/null; do
        sleep 0.1
        job=$(job_id "$out")
    done
    [ -n "$job" ] || job=$(job_id "$out")
    [ -n "$job" ] || { echo "run_array.sh: sbatch did not submit ${scripts[i]}" >&2; exit 1; }
    jobs+=("$job")
    echo "run_array.sh: job $job: ${scripts[i]}"
done

status=0
for i in "${!jobs[@]}"; do
    rc=0
    wait "${waiters[i]}" || rc=$?
    echo "run_array.sh: job ${jobs[i]}: sbatch --wait exit status $rc"
    [ "$rc" -le "$status" ] || status=$rc
done
waiters=()

# Every task slurmctld still holds (it drops finished jobs MinJobAge after they end and keeps no
# accounting): the last job always, since its sbatch --wait has just seen it end.
for job in "${jobs[@]}"; do
    # One line a task: its ids, name, state and exit status.
    scontrol -o show job "$job" 2>/dev/null | tr ' ' '\n' \
        | awk -F= '$1 == "JobId" { if (t) print t; t = "" }
                   $1 ~ /^(JobId|ArrayJobId|ArrayTaskId|JobName|JobState|ExitCode)$/ { t = t (t ? " " : "") $0 }
                   END { if (t) print t }' \
        | sed 's/^/run_array.sh: /' || true
done | tee "$dir/tasks.txt"
last=${jobs[${#jobs[@]} - 1]}
grep -q "JobId=$last " "$dir/tasks.txt" || { echo "run_array.sh: slurmctld lost job $last" >&2; [ "$status" != 0 ] || status=1; }
if grep -qv 'JobState=COMPLETED ExitCode=0:0$' "$dir/tasks.txt" && [ "$status" = 0 ]; then
    status=1
fi
echo "run_array.sh: cluster in $dir; job output in $dir/out; daemon logs in $dir/log"
echo "run_array.sh: exit status $status"
exit "$status"
