#!/usr/bin/env bash
# Creates .venv-mcap: the independent MCAP readers from PyPI (Foxglove's `mcap` with its ROS 2
# decoder, and `rosbags`), used to open sheartwin's logs, and what the pandas example needs
# (`rosbags-dataframe`, `pandas`, `matplotlib`). Skips the install when it works.
set -euo pipefail
cd "$(dirname "$0")/../.."
VENV=.venv-mcap
if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import mcap, mcap_ros2.decoder, rosbags.highlevel, rosbags.dataframe, pandas, matplotlib' 2>/dev/null; then
    exit 0
fi
python3 -m venv "$VENV"
"$VENV/bin/pip" install --quiet mcap mcap-ros2-support rosbags rosbags-dataframe pandas matplotlib
