"""The node's channel table (msgs::channels::CHANNELS) for the Python scripts, read from
tests/channels.json, which bridge/tests/channel_table.rs keeps equal to the table; plain
Python, so that scripts without rclpy (the MCAP checks, the benchmarks' log checks) use it too.
"""

import json
from pathlib import Path

_TABLE = json.loads(Path(__file__).with_name("channels.json").read_text())

NS = _TABLE["namespace"]
# Rows: topic (relative to NS unless it starts with "/"), type ("pkg/msg/Name"), direction
# ("publish" or "subscribe") and rate ("daq", "wall" or "event").
CHANNELS = _TABLE["channels"]


def absolute(topic):
    return topic if topic.startswith("/") else f"{NS}/{topic}"


# The rig's channels, published once per DAQ sample, relative to NS.
DAQ_TOPICS = [c["topic"] for c in CHANNELS if c["rate"] == "daq" and not c["topic"].startswith("/")]
# The node's other publications (/clock, /diagnostics, /rosout).
OTHER_TOPICS = [c["topic"] for c in CHANNELS if c["direction"] == "publish" and c["topic"].startswith("/")]
# Every row's message type by absolute topic.
TYPES = {absolute(c["topic"]): c["type"] for c in CHANNELS}


def module_and_class(type_name):
    """("geometry_msgs.msg", "TwistStamped") for "geometry_msgs/msg/TwistStamped": where
    the Python message class lives."""
    package, _, cls = type_name.split("/")
    return f"{package}.msg", cls
