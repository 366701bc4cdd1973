#!/bin/sh
# Second stage for tests/slurm/smoke.sh, submitted with afterok on smoke.sbatch and throttled to
# one task at a time (%1): each task finds all four files of the first array, holds a lock for
# half a second (a second task running alongside, as two CPUs would allow, fails to take it)
# and writes after_ID.
#SBATCH --job-name=smoke_after
#SBATCH --array=0-1%1
#SBATCH --ntasks=1
#SBATCH --time=00:01:00
set -eu
for i in 0 1 2 3; do
    [ "$(cat "$SMOKE_DIR/task_$i" 2>/dev/null)" = "$i" ] || { echo "task_$i missing or wrong"; exit 1; }
done
mkdir "$SMOKE_DIR/running" || { echo "another task is running: the throttle did not hold"; exit 1; }
sleep 0.5
rmdir "$SMOKE_DIR/running"
echo "$SLURM_ARRAY_TASK_ID" >"$SMOKE_DIR/after_$SLURM_ARRAY_TASK_ID"
