#!/bin/sh
# Smoke array for tests/slurm/smoke.sh: each task writes its index to $SMOKE_DIR/task_ID; the
# task numbered $SMOKE_FAIL_TASK (if set) exits 1 instead.
#SBATCH --job-name=smoke
#SBATCH --array=0-3
#SBATCH --ntasks=1
#SBATCH --time=00:01:00
set -eu
id=$SLURM_ARRAY_TASK_ID
[ "$id" != "${SMOKE_FAIL_TASK:-}" ] || { echo "task $id fails as asked"; exit 1; }
echo "$id" >"$SMOKE_DIR/task_$id"
