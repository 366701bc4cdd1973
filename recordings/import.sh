#!/usr/bin/env bash
# The committed traces, made from their raw CSVs with `sheartwin import`: the one place that
# says how (provenance given with --meta, never guessed; no date is known for these runs).
#   bash recordings/import.sh [SHEARTWIN_BINARY [OUT_DIR]]
# Default: target/debug/sheartwin, rewriting recordings/*.mcap and bridge/tests/data/*.mcap in
# place. The test `committed_traces_are_what_import_makes` (bridge/tests/import_cli.rs) runs it
# into a scratch folder and compares the bytes, so these files change only on purpose.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/debug/sheartwin}
out=${2:-.}
mkdir -p "$out/recordings" "$out/bridge/tests/data"

code="LIGGGHTS-PUBLIC 3.8.0 (Debian package liggghts 3.8.0+repack1-9+b2)"
settings="virtual apparatus: straight section of the cell, x periodic 30 mm, side walls 19 mm apart, gravity 9.81 m/s^2 along -y; floor and side walls moving at +U; 5315 glass spheres D 0.787 mm, 2550 kg/m^3; Hertz-Mindlin with tangential history, Young's modulus 1.0e7 Pa, Poisson 0.22, restitution 0.9, friction 0.5 (bead-bead and bead-wall), no rolling resistance, time step 5 us; servo lid (gain 3, cap 0.1 m/s); rows are 1 ms block means, time_s the block centre"
program_a="load 5.0 kPa; trough speed 0.4, 0.8, 1.4, 2.0, 2.8, 2.0, 1.0 m/s, each held 0.08 s"
program_b="speed 2.0 m/s; load 2.5, 5.0, 7.5, 10.0, 5.0 kPa, each held 0.08 s"
program_c="load 5.0 kPa; trough speed 1.4 m/s held 0.04 s, ramped to 2.8 m/s in 200 steps of 1 ms (7 mm/s each), held 0.04 s"
settings_c="$settings; made by benches/liggghts/ramp_trace.py (seed 1): the bed packed by make_bed.py under the lid at 4.6 mm, pre-sheared 0.25 s at 2.0 m/s and 5.0 kPa; the trough's meshes redefined at each new speed, which resets the wall contacts' tangential history"

provenance=recordings/PROVENANCE.md
trace() { # CSV OUT PROGRAM [more --meta ...]
    local csv=$1 mcap=$2 program=$3
    shift 3
    "$bin" import "$csv" --out "$out/$mcap" \
        --meta "code=$code" --meta "settings=$settings" --meta "program=$program" \
        --meta scene=scenes/paper.toml --meta conditioning_s=0.04 \
        --provenance "$provenance" "$@"
}

trace recordings/traceA_speed_steps.csv recordings/traceA_speed_steps.mcap "$program_a"
trace recordings/traceB_load_steps.csv recordings/traceB_load_steps.mcap "$program_b"
# Trace C was made later, by the repository's own driver: its settings and provenance say how
# (for this call only).
settings=$settings_c provenance=recordings/traceC_speed_ramp.PROVENANCE.md trace recordings/traceC_speed_ramp.csv recordings/traceC_speed_ramp.mcap "$program_c"
# CI excerpts: the rows of 0.060 <= time_s < 0.100, unchanged (times not shifted).
trace bridge/tests/data/traceA_excerpt.csv bridge/tests/data/traceA_excerpt.mcap "$program_a" \
    --meta "excerpt_of=traceA_speed_steps.csv, rows with 0.060 <= time_s < 0.100 (speed step 0.4 -> 0.8 m/s at 0.08 s)"
trace bridge/tests/data/traceB_excerpt.csv bridge/tests/data/traceB_excerpt.mcap "$program_b" \
    --meta "excerpt_of=traceB_load_steps.csv, rows with 0.060 <= time_s < 0.100 (load step 2.5 -> 5.0 kPa at 0.08 s)"
