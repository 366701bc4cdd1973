#!/bin/sh
# Second stage for tests/slurm/smoke.sh, submitted with afterok on smoke.sbatch and throttled to
# one task at a time: each task finds all four files of the first array and writes after_ID.
#SBATCH --job-name=smoke_after
#SBATCH --array=0-1%1
#SBATCH --ntasks=1
#SBATCH --time=00:01:00
set -eu
for i in 0 1 2 3; do
    [ "$(cat "$SMOKE_DIR/task_$i")" = "$i" ] || { echo "task_$i missing or wrong"; exit 1; }
done
echo "$SLURM_ARRAY_TASK_ID" >"$SMOKE_DIR/after_$SLURM_ARRAY_TASK_ID"
