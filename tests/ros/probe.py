"""The rclpy side of bridge/tests/ros_node.rs: a real rclpy (Fast DDS) talking to the node.

    probe.py record --out FILE [--resume] [--until-sim S] [--wall-timeout S]
                    [--setpoint KIND:VALUE@STAMP_S ...] [--sim-time-node]
    probe.py services --out FILE
    probe.py latency --out FILE --until-sim S     (the publish-path benchmark's subscriber)
    probe.py listen --out FILE [--topic NAME[=TYPE] ...] [--wait-for NAME ...]
                    [--until-quiet S] [--wall-timeout S]    (a replay's subscriber)

Writes one JSON document to FILE. Every probe waits until it sees the node's publishers
(discovery) before it acts, and prints `ready` when its subscriptions exist.
"""

import argparse
import importlib
import json
import math
import sys
import time
from pathlib import Path

import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from geometry_msgs.msg import TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from std_srvs.srv import Trigger

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from channel_list import DAQ_TOPICS, NS, OTHER_TOPICS, TYPES, module_and_class  # noqa: E402


def topic_names():
    return [f"{NS}/{t}" for t in DAQ_TOPICS] + OTHER_TOPICS


def to_plain(msg):
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: to_plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)):
        return [to_plain(m) for m in msg]
    if isinstance(msg, bytes):
        return msg[0] if len(msg) == 1 else list(msg)
    if isinstance(msg, float) and not math.isfinite(msg):
        return str(msg)
    return msg


def qos_for(name):
    durability = DurabilityPolicy.TRANSIENT_LOCAL if name == "/rosout" else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def wait_for_publishers(node, names, timeout_s):
    """Waits until every topic has a publisher; returns {topic: [publisher types]}."""
    deadline = time.monotonic() + timeout_s
    found = {}
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        found = {n: sorted({p.topic_type for p in node.get_publishers_info_by_topic(n)}) for n in names}
        if all(found.values()):
            break
    return found


def call(node, client, timeout_s=10.0):
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise SystemExit(f"service {client.srv_name} not available")
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    r = future.result()
    if r is None:
        raise SystemExit(f"service {client.srv_name}: no answer")
    return {"success": r.success, "message": r.message}


def stamp(t_s):
    from builtin_interfaces.msg import Time
    ns = round(t_s * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def record(args):
    node = rclpy.create_node("sheartwin_probe")
    # --topic: only these (a Python subscriber keeps up with a few 1 kHz topics, not all).
    names = args.topic or topic_names()
    msgs = {n: [] for n in names}
    latest = {"clock_ns": None}
    # Receive times of the load cell on the monotonic clock, for the publish-path benchmark.
    received = []

    for name in names:
        def callback(m, name=name):
            if name == f"{NS}/lid/load_cell":
                received.append([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                                 time.monotonic_ns()])
            msgs[name].append(to_plain(m))
            if name == "/clock":
                latest["clock_ns"] = m.clock.sec * 1_000_000_000 + m.clock.nanosec
        node.create_subscription(message_type(name), name, callback, qos_for(name))
    sim_node = None
    readings = []
    if args.sim_time_node:
        sim_node = rclpy.create_node("sheartwin_sim_time_probe",
                                     parameter_overrides=[Parameter("use_sim_time", value=True)])
    print("ready", flush=True)
    publishers = wait_for_publishers(node, names, args.discovery_timeout)
    # Discovery is not symmetric in time: give the node a moment to match our readers too.
    settle = time.monotonic() + 1.0
    while time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.05)
    speed_pub = node.create_publisher(TwistStamped, f"{NS}/setpoint/speed", QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    load_pub = node.create_publisher(FluidPressure, f"{NS}/setpoint/load", QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    setpoint_subs = wait_until(node, lambda: speed_pub.get_subscription_count() > 0
                               and load_pub.get_subscription_count() > 0, args.discovery_timeout)
    # A service reply goes to the client's reply reader, which the node must have discovered
    # first (wait_for_service only proves the request path): create the client now, so the
    # settle below covers its discovery too (made just before the call, its reply was lost
    # once in CI under load).
    resume_client = node.create_client(Trigger, f"{NS}/resume") if args.resume else None
    # As above: the node's readers must match our writers too, or volatile setpoints are lost.
    settle = time.monotonic() + 1.0
    while time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.05)
    for spec in args.setpoint:
        kind, rest = spec.split(":")
        value, at = rest.split("@")
        value = float(value)
        if kind == "speed":
            m = TwistStamped()
            m.header.stamp = stamp(float(at))
            m.twist.linear.x = value
            speed_pub.publish(m)
        else:
            m = FluidPressure()
            m.header.stamp = stamp(float(at))
            m.fluid_pressure = value
            load_pub.publish(m)
    services = {}
    if resume_client is not None:
        services["resume"] = call(node, resume_client)
    deadline = time.monotonic() + args.wall_timeout
    until_ns = round(args.until_sim * 1e9)
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.02)
        if sim_node is not None:
            rclpy.spin_once(sim_node, timeout_sec=0)
            if latest["clock_ns"] is not None:
                readings.append([latest["clock_ns"], sim_node.get_clock().now().nanoseconds,
                                 time.time_ns()])
        if latest["clock_ns"] is not None and latest["clock_ns"] >= until_ns:
            break
    # Drain what is still in flight.
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
    return {"publishers": publishers, "messages": msgs, "services": services,
            "setpoint_subscribers": setpoint_subs, "sim_time_readings": readings,
            "load_cell_received_monotonic_ns": received}


def wait_until(node, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=0.05)
    return False


def message_type(name, full=""):
    module, cls = module_and_class(full or TYPES.get(name, "sensor_msgs/msg/FluidPressure"))
    return getattr(importlib.import_module(module), cls)


def services(args):
    node = rclpy.create_node("sheartwin_service_probe")
    clocks = []
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(
        m.clock.sec * 1_000_000_000 + m.clock.nanosec), qos_for("/clock"))
    print("ready", flush=True)
    wait_for_publishers(node, ["/clock"], args.discovery_timeout)
    clients = {n: node.create_client(Trigger, f"{NS}/{n}") for n in ("pause", "resume", "reset")}
    steps = []

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.02)

    def mark(label):
        steps.append({"label": label, "clocks": len(clocks), "last_clock_ns": clocks[-1] if clocks else None})

    wait_until(node, lambda: len(clocks) > 5, args.discovery_timeout)
    mark("running")
    steps.append({"label": "pause", "reply": call(node, clients["pause"])})
    spin(0.5)  # samples already handed over may still arrive
    mark("paused")
    spin(1.5)
    mark("still paused")
    steps.append({"label": "pause again", "reply": call(node, clients["pause"])})
    steps.append({"label": "resume", "reply": call(node, clients["resume"])})
    spin(1.5)
    mark("resumed")
    steps.append({"label": "resume again", "reply": call(node, clients["resume"])})
    before = len(clocks)
    steps.append({"label": "reset", "reply": call(node, clients["reset"])})
    spin(1.5)
    steps.append({"label": "after reset", "clocks_after": clocks[before:]})
    return {"steps": steps}


def latency(args):
    """Only the load cell and /clock, receive times on the monotonic clock, nothing else."""
    node = rclpy.create_node("sheartwin_latency_probe")
    received = []
    done = {"clock_ns": 0}
    node.create_subscription(message_type(f"{NS}/lid/load_cell"), f"{NS}/lid/load_cell", lambda m: received.append(
        [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, time.monotonic_ns()]), qos_for(""))
    node.create_subscription(Clock, "/clock", lambda m: done.update(
        clock_ns=m.clock.sec * 1_000_000_000 + m.clock.nanosec), qos_for("/clock"))
    resume_client = node.create_client(Trigger, f"{NS}/resume")  # early: see record()
    print("ready", flush=True)
    wait_for_publishers(node, [f"{NS}/lid/load_cell", "/clock"], args.discovery_timeout)
    wait_until(node, lambda: False, 1.0)
    call(node, resume_client)
    until_ns = round(args.until_sim * 1e9)
    deadline = time.monotonic() + args.wall_timeout
    while done["clock_ns"] < until_ns and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    return {"load_cell_received_monotonic_ns": received}


def listen(args):
    """Records whatever arrives on the node's topics (or --topic NAME[=TYPE] ...; TYPE for a
    name outside the node's table): a replay has no services or setpoint subscriptions. Waits
    for publishers on --wait-for (default: every topic), then until nothing arrived for
    --until-quiet seconds (after a first message) or --wall-timeout."""
    node = rclpy.create_node("sheartwin_listener")
    msgs = {}
    clock_received = []
    last = {"at": None}
    for spec in args.topic or topic_names():
        name, _, full = spec.partition("=")
        msgs[name] = []

        def callback(m, name=name):
            msgs[name].append(to_plain(m))
            last["at"] = time.monotonic()
            if name == "/clock":
                clock_received.append([m.clock.sec * 1_000_000_000 + m.clock.nanosec,
                                       time.monotonic_ns()])
        node.create_subscription(message_type(name, full), name, callback, qos_for(name))
    print("ready", flush=True)
    wait_for_publishers(node, args.wait_for or list(msgs), args.discovery_timeout)
    publishers = {n: sorted({p.topic_type for p in node.get_publishers_info_by_topic(n)})
                  for n in msgs}
    deadline = time.monotonic() + args.wall_timeout
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.02)
        if last["at"] is not None and time.monotonic() - last["at"] > args.until_quiet:
            break
    return {"publishers": publishers, "messages": msgs,
            "clock_received_monotonic_ns": clock_received}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["record", "services", "latency", "listen"])
    ap.add_argument("--out", required=True)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--until-sim", type=float, default=1e9)
    ap.add_argument("--wall-timeout", type=float, default=60.0)
    ap.add_argument("--discovery-timeout", type=float, default=20.0)
    ap.add_argument("--setpoint", action="append", default=[])
    ap.add_argument("--sim-time-node", action="store_true")
    ap.add_argument("--topic", action="append", default=[])
    ap.add_argument("--wait-for", action="append", default=[])
    ap.add_argument("--until-quiet", type=float, default=2.0)
    args = ap.parse_args()
    rclpy.init()
    modes = {"record": record, "services": services, "latency": latency, "listen": listen}
    result = modes[args.mode](args)
    with open(args.out, "w") as f:
        json.dump(result, f)
    rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
