#!/usr/bin/env bash
# One LIGGGHTS run of the 0.52 fixed gap cell: installs LIGGGHTS if missing, writes the bed
# and the meshes, runs on one core, and leaves wall_forces.txt, log.liggghts and
# wall_time_s.txt in the output folder.
#
#   benches/liggghts/run.sh OUT_DIR [U_m_s] [E_pa] [dt_s] [warmup_s] [measure_s] [seed] [tangential] [gravity_m_s2]
#
# Defaults: U 2.8, E 1e7, dt 3e-6, warm-up 0.06 s, record 0.08 s, seed 1 (0.02 s of warm-up is
# too short from the lattice bed: README.md). Prefix `nice -n 15`
# on a shared machine. LIGGGHTS_NP=N runs it on N cores (mpirun; the cell is cut along x).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:?usage: run.sh OUT_DIR [U] [E] [dt] [warmup] [measure] [seed]}"
speed="${2:-2.8}"
modulus="${3:-1.0e7}"
step="${4:-3.0e-6}"
warmup="${5:-0.06}"
measure="${6:-0.08}"
seed="${7:-1}"
tangential="${8:-history}"
gravity="${9:-9.81}"

find_liggghts() {
    for name in liggghts lmp_serial lmp_mpi liggghts-3.8; do
        if command -v "$name" >/dev/null 2>&1; then echo "$name"; return 0; fi
    done
    return 1
}
if ! binary="$(find_liggghts)"; then
    echo "installing liggghts (apt)" >&2
    if [ "$(id -u)" -eq 0 ]; then apt-get install -y liggghts >&2; else sudo apt-get install -y liggghts >&2; fi
    binary="$(find_liggghts)"
fi

launch=()
if [ "${LIGGGHTS_NP:-1}" -gt 1 ]; then
    launch=(mpirun --allow-run-as-root --oversubscribe -np "$LIGGGHTS_NP")
fi

mkdir -p "$out"
python3 "$here/make_bed.py" "$out" --seed "$seed"
start=$(date +%s.%N)
(cd "$out" && "${launch[@]}" "$binary" -echo none -log log.liggghts -in "$here/fixed_gap.in" \
    -var U "$speed" -var E "$modulus" -var dt "$step" -var warmup "$warmup" \
    -var measure "$measure" -var seed "$seed" -var tangential "$tangential" -var g "$gravity" -var dir . >stdout.txt)
end=$(date +%s.%N)
python3 -c "print(f'{$end - $start:.2f}')" >"$out/wall_time_s.txt"
cat >"$out/run.json" <<JSON
{"speed_m_s": $speed, "youngs_modulus_pa": $modulus, "step_s": $step, "warmup_s": $warmup,
 "measure_s": $measure, "seed": $seed, "tangential": "$tangential", "gravity_m_s2": $gravity, "wall_time_s": $(cat "$out/wall_time_s.txt"), "binary": "$binary"}
JSON
echo "liggghts U=$speed E=$modulus dt=$step: $(cat "$out/wall_time_s.txt") s wall -> $out/wall_forces.txt"
