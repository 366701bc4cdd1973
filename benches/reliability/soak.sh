#!/usr/bin/env bash
# The soak of benches/reliability/soak.py, in a private network namespace with only loopback
# up (DDS stays on this machine). Usage, as root: soak.sh SHEARTWIN_BINARY SECONDS OUT_DIR.
set -euo pipefail
cd "$(dirname "$0")/../.."
unshare -n -- sh -c "ip link set lo up && .venv-ros/bin/python benches/reliability/soak.py '$1' '$2' '$3'"
