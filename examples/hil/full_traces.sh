#!/usr/bin/env bash
# The shared virtual-apparatus traces, whole, held against the paper scene: the figures and
# reports in docs/hil_trace*_paper*.{png,json} and the verdicts in docs/src/hil.md. Far longer than
# CI allows (about 20 and 35 minutes of one core each on a 2-core Xeon), so run by hand:
#   bash examples/hil/full_traces.sh [OUT_DIR]
# DDS stays on this machine: each run is inside its own private network namespace, loopback
# only. Trace A runs at a 2 us step (4x the paper scene's 0.5 us): at 0.5 us its slow, dense
# 0.4 m/s hold alone takes hours here. Both run at once, one thread each.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-docs}
mkdir -p "$out" runs
cargo build --release -q -p sheartwin
bin=$PWD/target/release/sheartwin
hil() { # DOMAIN NAME TRACE [ARGS...]
    local domain=$1 name=$2 trace=$3
    shift 3
    unshare -n -- sh -c "ip link set lo up && ROS_DOMAIN_ID=$domain ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST RAYON_NUM_THREADS=1 \
        '$bin' hil --trace $trace --mcap '$out/hil_$name.twin.mcap' --report '$out/hil_$name.json' --plot '$out/hil_$name.png' $*" \
        >"runs/hil_$name.log" 2>&1 || true
    tail -n 12 "runs/hil_$name.log"
}
hil 77 traceA_paper_step2us recordings/traceA_speed_steps.mcap --set time.step_s=2e-6 &
hil 78 traceB_paper recordings/traceB_load_steps.mcap &
wait
# Trace A again from a bed prepared as the trace's was: 0.25 s of shear at 2 m/s and 5 kPa.
RAYON_NUM_THREADS=1 "$bin" simulate --set time.step_s=2e-6 --sim-time 0.25 \
    --save-state "$out/paper_step2us_presheared_0.25s.json"
hil 79 traceA_paper_step2us_presheared recordings/traceA_speed_steps.mcap --set time.step_s=2e-6 \
    --load-state "$out/paper_step2us_presheared_0.25s.json"
