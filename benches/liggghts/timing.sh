#!/usr/bin/env bash
# Wall seconds per simulated second, LIGGGHTS (one core) against the twin (one thread), on
# the 0.52 fixed gap at U, alternating, ROUNDS rounds. LIGGGHTS: the loop time of a measured
# stretch after a warm-up (setup and warm-up excluded); the twin: its own stepping time
# (`wall_time_s` of the summary) over a stretch from a sheared checkpoint.
#
#   benches/liggghts/timing.sh OUT CHECKPOINT.json [TWIN_BIN] [ROUNDS] [U] [stretch_s]
#
# Make the checkpoint once (curvature force off, at U):
#   RAYON_NUM_THREADS=1 sheartwin simulate --scene scenes/fixed_gap.toml \
#     --set drive.speed_m_s=2.8 --set effects.centripetal=false --sim-time 0.03 --save-state CKPT
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:?usage: timing.sh OUT CHECKPOINT [TWIN_BIN] [ROUNDS] [U] [stretch_s]}"
checkpoint="${2:?checkpoint}"
# TWIN_BIN defaults to the repository's release build (cargo build --release).
twin="${3:-$here/../../target/release/sheartwin}"
rounds="${4:-3}"
speed="${5:-2.8}"
stretch="${6:-0.01}"
mkdir -p "$out"
: >"$out/timing.tsv"
for round in $(seq 1 "$rounds"); do
    for case in "1e7 3e-6" "5e7 1.5e-6"; do
        set -- $case
        dir="$out/liggghts_E$1_round$round"
        "$here/run.sh" "$dir" "$speed" "$1" "$2" 0.02 "$stretch" "$round" >/dev/null
        loop=$(grep "Loop time" "$dir/log.liggghts" | tail -1 | awk '{print $4}')
        python3 -c "print(f'liggghts E=$1 dt=$2\t$round\t{$loop / $stretch:.0f}')" | tee -a "$out/timing.tsv"
    done
    RAYON_NUM_THREADS=1 "$twin" simulate --scene "$here/../../scenes/fixed_gap.toml" \
        --set drive.speed_m_s="$speed" --set effects.centripetal=false \
        --load-state "$checkpoint" --sim-time "$stretch" --json "$out/twin_round$round.json" >/dev/null 2>&1
    python3 -c "import json; s = json.load(open('$out/twin_round$round.json')); print(f'twin dt=0.5us 1 thread\t$round\t{s[\"wall_time_s\"] / $stretch:.0f}')" | tee -a "$out/timing.tsv"
done
python3 - "$out/timing.tsv" <<'PY'
import statistics, sys
rows = [l.rstrip("\n").split("\t") for l in open(sys.argv[1])]
med = {}
for name, _, v in rows:
    med.setdefault(name, []).append(float(v))
for name, values in med.items():
    print(f"{name}: median {statistics.median(values):.0f} wall s per sim s ({', '.join(f'{v:.0f}' for v in values)})")
names = list(med)
twin = statistics.median(med[names[-1]])
for name in names[:-1]:
    print(f"twin / {name}: {twin / statistics.median(med[name]):.2f}")
PY
