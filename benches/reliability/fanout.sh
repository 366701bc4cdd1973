#!/usr/bin/env bash
# The fan-out benchmark of benches/reliability/fanout.py: the node and its subscribers in a
# private network namespace with only loopback up (DDS stays on this machine), then the check
# of the node's log with .venv-mcap's readers. Usage, as root:
# fanout.sh SHEARTWIN_BINARY SECONDS OUT_DIR (FANOUT_SUBS, FANOUT_STALL_S: see fanout.py).
set -euo pipefail
cd "$(dirname "$0")/../.."
unshare -n -- sh -c "ip link set lo up && ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv-ros/bin/python benches/reliability/fanout.py run '$1' '$2' '$3'"
.venv-mcap/bin/python benches/reliability/fanout.py check "$3"
