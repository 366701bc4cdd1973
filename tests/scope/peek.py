"""What another machine sees of the node: run in the other network namespace of
tests/scope/veth.sh. Usage: peek.py HOST PORT SECONDS. Prints one JSON line: whether a TCP
connection to HOST:PORT (the Foxglove WebSocket) opens, and the /sheartwin topics an rclpy
node discovers in SECONDS (with ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_STATIC_PEERS as given:
the caller widens its own scope to the subnet and names the node's address as a peer, so
only the node's scope can keep it out).
"""

import json
import socket
import sys
import time

import rclpy

host, port, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
try:
    socket.create_connection((host, port), timeout=2).close()
    websocket = True
except OSError as e:
    websocket = str(e)
rclpy.init()
node = rclpy.create_node("sheartwin_peek")
deadline = time.monotonic() + seconds
topics = []
while time.monotonic() < deadline and not topics:
    rclpy.spin_once(node, timeout_sec=0.1)
    topics = sorted(n for n, _ in node.get_topic_names_and_types() if n.startswith("/sheartwin/"))
print(json.dumps({"websocket": websocket, "topics": topics}), flush=True)
rclpy.try_shutdown()
