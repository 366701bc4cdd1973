#!/usr/bin/env bash
# The whole test suite: Rust unit, integration and physics tests (optimised test profile),
# then the ROS 2 tests against a real rclpy installed from PyPI wheels, the MCAP logs against
# other people's readers, and the Slurm harness on a one-node cluster.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets

# ROS 2. The wire (schemas, hashes, CDR bytes) against the installed interfaces and rclpy.
bash tests/ros/venv.sh
# Every later cargo call selects the whole workspace, as the first did, so features unify the
# same way and nothing is built twice.
cargo test --workspace --test rclpy_wire -- --ignored
# The DDS tests (the node against rclpy, replay, `hil` driving the node): one at a time, each alone
# in a private network namespace with only loopback up, so no DDS traffic ever leaves the
# machine (and tests cannot hear each other).
for suite in ros_node hil; do
    list=$(cargo test --workspace --test "$suite" -- --ignored --list) \
        || { echo "could not list the DDS tests in $suite"; exit 1; }
    tests=$(printf '%s\n' "$list" | sed -n 's/: test$//p')
    [ -n "$tests" ] || { echo "no DDS tests found in $suite"; exit 1; }
    passed=0
    for t in $tests; do
        unshare -n -- sh -c "ip link set lo up && cargo test --offline -q --workspace --test $suite -- --ignored --exact $t"
        passed=$((passed + 1))
    done
    echo "$suite: $passed passed, 0 failed"
done

# MCAP logs, opened with independent readers from PyPI (Foxglove's mcap + mcap-ros2-support,
# rosbags) and npm (Foxglove's @mcap/core, @foxglove/rosmsg, @foxglove/rosmsg2-serialization):
# record, decode, the pandas example, golden file, SIGKILL and recover, export, bad input. No DDS.
bash tests/mcap/venv.sh
(cd tests/mcap/js && npm ci --no-audit --no-fund --loglevel=error)
cargo build -q --workspace --profile test --bins
target_dir=$(cargo metadata -q --format-version 1 --no-deps | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')
scratch=$(mktemp -d)
.venv-mcap/bin/python tests/mcap/check_logs.py "$target_dir/debug/sheartwin" "$scratch"
rm -rf "$scratch"
# Faults: SIGKILL at seeded moments of `record` and `run`, each log recovered and read; a disk
# that fills while logging (a tmpfs in a private mount namespace, `unshare -m`). `run` starts
# DDS, so in a private network namespace with only loopback up.
scratch=$(mktemp -d)
unshare -n -- sh -c "ip link set lo up && .venv-mcap/bin/python tests/faults/faults.py '$target_dir/debug/sheartwin' '$scratch'"
rm -rf "$scratch"
# `sheartwin run` logging every channel and the setpoints rclpy sends it: DDS, so in its own
# private network namespace with only loopback up, like the node tests.
scratch=$(mktemp -d)
unshare -n -- sh -c "ip link set lo up && sh tests/mcap/run_log.sh '$target_dir/debug/sheartwin' '$scratch'"
rm -rf "$scratch"

# Foxglove: `run --foxglove` and `replay --foxglove` watched by Foxglove's npm WebSocket client,
# checked against the run's MCAP log. A server and DDS, so in a private network namespace.
(cd tests/foxglove && npm ci --no-audit --no-fund --loglevel=error)
scratch=$(mktemp -d)
unshare -n -- sh -c "ip link set lo up && ROS_DOMAIN_ID=92 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST node tests/foxglove/check_live.mjs '$target_dir/debug/sheartwin' '$scratch'"
rm -rf "$scratch"

# Loopback scope: two network namespaces of its own joined by a veth pair; the node's DDS and
# Foxglove WebSocket are out of reach of the other one by default, within reach when widened.
bash tests/scope/veth.sh "$target_dir/debug/sheartwin"

# The tour: every command of the README's and the book's shell blocks not marked long-running
# runs against the binary in a scratch directory and must exit as the page says. DDS, so in a
# private network namespace; after the venvs, which its rclpy and pandas commands use.
unshare -n -- sh -c "ip link set lo up && python3 tests/tour/check_tour.py '$target_dir/debug/sheartwin'"

# Slurm: a one-node cluster (munged, slurmctld, slurmd, all in a scratch directory) started by the
# test in its own private network namespace with only loopback up, as the DDS tests are, runs a
# small job array, a throttled array after it, and one with a failing task; then the tiny study's
# arrays as `sheartwin study --emit slurm` writes them, collected into its report.
bash tests/slurm/smoke.sh
bash tests/slurm/study.sh "$target_dir/debug/sheartwin"
