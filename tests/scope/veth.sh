#!/usr/bin/env bash
# The node's default scope is loopback (issue 16): two network namespaces joined by a veth
# pair, the node in one, a peer in the other that widens its own scope (SUBNET, the node's
# address as a static peer) and tries the node's DDS (rclpy discovery) and its Foxglove
# WebSocket (a TCP connection). By default neither is reachable; widened explicitly
# (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, --foxglove=0.0.0.0:8765), both are: the control
# that shows the peer would have seen it. Usage (as root): veth.sh SHEARTWIN_BINARY. The
# namespaces are its own (named with its pid) and removed on exit; nothing leaves them.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=$1
python=.venv-ros/bin/python
a=sheartwin-a-$$
b=sheartwin-b-$$
scratch=$(mktemp -d)
node=
cleanup() {
    [ -n "$node" ] && kill "$node" 2>/dev/null && wait "$node" 2>/dev/null
    ip netns del "$a" 2>/dev/null || true
    ip netns del "$b" 2>/dev/null || true
    rm -rf "$scratch"
}
trap cleanup EXIT
ip netns add "$a"
ip netns add "$b"
if ! ip link add "va$$" netns "$a" type veth peer name "vb$$" netns "$b" 2>"$scratch/veth.err"; then
    echo "scope: skipped: the kernel refuses a veth pair: $(cat "$scratch/veth.err")"
    exit 0
fi
for side in a b; do
    ns=${!side}
    addr=10.231.0.$([ "$side" = a ] && echo 1 || echo 2)
    ip -n "$ns" link set lo up
    ip -n "$ns" addr add "$addr/24" dev "v$side$$"
    ip -n "$ns" link set "v$side$$" up
    # Multicast (DDS discovery) goes out on the veth, as on a LAN.
    ip -n "$ns" route add 224.0.0.0/4 dev "v$side$$"
done

# The node in namespace a: $1 its discovery range, the rest its extra arguments. Waits for its
# log (it is up); then the peer in namespace b looks for it.
peek() {
    local range=$1
    shift
    local log="$scratch/$range.mcap"
    ip netns exec "$a" env ROS_DOMAIN_ID=81 ROS_AUTOMATIC_DISCOVERY_RANGE="$range" \
        "$bin" run --scene scenes/small.toml --tier surrogate --mcap "$log" "$@" \
        >/dev/null 2>"$scratch/$range.stderr" &
    node=$!
    for _ in $(seq 600); do [ -e "$log" ] && break; sleep 0.1; done
    [ -e "$log" ] || { cat "$scratch/$range.stderr"; echo "scope: the node did not start"; exit 1; }
    ip netns exec "$b" env ROS_DOMAIN_ID=81 ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET \
        ROS_STATIC_PEERS=10.231.0.1 "$python" tests/scope/peek.py 10.231.0.1 8765 "$PEEK_S"
    kill -INT "$node"
    wait "$node"
    node=
}
# Long enough for discovery over the veth: the control finds the node in about a second.
PEEK_S=${SHEARTWIN_PEEK_S:-8}
closed=$(peek LOCALHOST --foxglove)
echo "scope: default (LOCALHOST, --foxglove): $closed"
open=$(peek SUBNET --foxglove=0.0.0.0:8765)
echo "scope: widened (SUBNET, --foxglove=0.0.0.0:8765): $open"
python3 - "$closed" "$open" <<'PY'
import json, sys
closed, open_ = (json.loads(s) for s in sys.argv[1:])
assert closed["websocket"] is not True, "the Foxglove WebSocket is reachable from another namespace by default"
assert closed["topics"] == [], f"DDS reaches another namespace by default: {closed['topics']}"
assert open_["websocket"] is True, f"control: the widened WebSocket was not reachable: {open_['websocket']}"
assert "/sheartwin/lid/load_cell" in open_["topics"], f"control: the widened node was not discovered: {open_['topics']}"
print("scope: 2 passed, 0 failed")
PY
