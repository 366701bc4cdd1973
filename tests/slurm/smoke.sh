#!/usr/bin/env bash
# The Slurm harness end to end: tests/slurm/run_array.sh runs smoke.sbatch (a 4-task array) and,
# after it (afterok), smoke_after.sbatch (2 tasks, one at a time) on a fresh one-node cluster.
# Passes when every task's file holds its index, and when a run whose task 2 exits 1 fails with
# task 2's file missing and the dependent array never run.
#
#   bash tests/slurm/smoke.sh        # as root; needs the Debian packages slurm-wlm and munge
#
# Scratch files are removed on success and left (path printed) on failure.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
scratch=$(mktemp -d -t slurm-smoke.XXXXXX)
trap 'echo "smoke.sh: FAILED; files left in $scratch" >&2' ERR

expect_file() { # FILE CONTENT
    [ "$(cat "$1" 2>/dev/null)" = "$2" ] || { echo "smoke.sh: $1 should hold '$2'" >&2; false; }
}

# Every task runs and writes its file.
mkdir "$scratch/ok"
SMOKE_DIR=$scratch/ok SLURM_DIR=$scratch/cluster_ok \
    "$here/run_array.sh" "$here/smoke.sbatch" "$here/smoke_after.sbatch"
for i in 0 1 2 3; do expect_file "$scratch/ok/task_$i" "$i"; done
for i in 0 1; do expect_file "$scratch/ok/after_$i" "$i"; done
outputs=$(find "$scratch/cluster_ok/out" -name '*.out' | wc -l)
[ "$outputs" = 6 ] || { echo "smoke.sh: $outputs job output files, not 6" >&2; false; }

# Task 2 exits 1: the run fails, the other tasks still ran, the dependent array never did.
mkdir "$scratch/fail"
rc=0
SMOKE_DIR=$scratch/fail SMOKE_FAIL_TASK=2 SLURM_DIR=$scratch/cluster_fail \
    "$here/run_array.sh" "$here/smoke.sbatch" "$here/smoke_after.sbatch" || rc=$?
[ "$rc" != 0 ] || { echo "smoke.sh: a failing task did not fail the run" >&2; false; }
for i in 0 1 3; do expect_file "$scratch/fail/task_$i" "$i"; done
[ ! -e "$scratch/fail/task_2" ] || { echo "smoke.sh: task 2 wrote its file" >&2; false; }
[ -z "$(find "$scratch/fail" -name 'after_*')" ] || { echo "smoke.sh: the dependent array ran" >&2; false; }

rm -rf "$scratch"
echo "smoke.sh: Slurm arrays ran (4 tasks, then 2 after them, throttled to 1); a failing task failed the run (exit status $rc)"
