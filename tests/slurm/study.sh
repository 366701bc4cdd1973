#!/usr/bin/env bash
# `sheartwin study` on Slurm end to end: the tiny study's arrays, as `--emit slurm` writes them,
# run on a fresh one-node cluster (tests/slurm/run_array.sh: measuring array, then the timing
# array after it, one task at a time); `--collect` then finds every result and writes the report,
# and a local rerun finds nothing left to run.
#
#   bash tests/slurm/study.sh path/to/sheartwin      # as root; needs slurm-wlm and munge
#
# Scratch files are removed on success and left (path printed) on failure.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
exe=$(realpath "$1")
study=$here/../../bridge/tests/studies/tiny.toml
scratch=$(mktemp -d -t slurm-study.XXXXXX)
trap 'echo "study.sh: FAILED; files left in $scratch" >&2' ERR

"$exe" study "$study" --out "$scratch/study" --emit slurm
# The arrays, each a task list: no result yet, so every task of the plan is in one of them.
grep -q '^#SBATCH --array=' "$scratch/study/slurm/runs.sbatch"
grep -q '^#SBATCH --array=.*%1$' "$scratch/study/slurm/timing.sbatch"
if "$exe" study "$study" --out "$scratch/study" --collect 2>"$scratch/early.txt"; then
    echo "study.sh: --collect passed before any task ran" >&2
    false
fi

SLURM_DIR=$scratch/cluster "$here/run_array.sh" \
    "$scratch/study/slurm/runs.sbatch" "$scratch/study/slurm/timing.sbatch"
"$exe" study "$study" --out "$scratch/study" --collect
[ -s "$scratch/study/report/study.json" ] || { echo "study.sh: no report" >&2; false; }
timings=$(find "$scratch/study/results" -name 'timing-*.json' | wc -l)
[ "$timings" -gt 0 ] || { echo "study.sh: no timing result" >&2; false; }
"$exe" study "$study" --out "$scratch/study" 2>"$scratch/rerun.txt"
grep -q ' 0 tasks run' "$scratch/rerun.txt" || { echo "study.sh: a rerun after Slurm ran tasks: $(cat "$scratch/rerun.txt")" >&2; false; }

rm -rf "$scratch"
echo "study.sh: the tiny study ran as Slurm arrays (measuring, then timing one at a time) and collected"
