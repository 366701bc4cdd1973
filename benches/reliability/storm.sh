#!/usr/bin/env bash
# The setpoint storm of benches/reliability/storm.py: its sending half in a private network
# namespace with only loopback up (DDS stays on this machine), then its check of the node's
# log with .venv-mcap's readers. Usage, as root: storm.sh SHEARTWIN_BINARY SECONDS OUT_DIR.
set -euo pipefail
cd "$(dirname "$0")/../.."
unshare -n -- sh -c "ip link set lo up && .venv-ros/bin/python benches/reliability/storm.py send '$1' '$2' '$3'"
.venv-mcap/bin/python benches/reliability/storm.py check "$3"
