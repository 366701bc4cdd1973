#!/usr/bin/env python3
"""Step the trough speed of a running sheartwin node and print the cell's response.

    .venv-ros/bin/python examples/ros/speed_ramp.py [--speeds 0.5,1,2] [--hold-s 0.02]

Each setpoint is stamped with the sim time at which it is to take effect (the node applies it
exactly at that step, however slowly the twin runs), one hold after another starting a little
after the current /clock. For each hold it prints the means over its second half of trough
speed, film thickness, supporting load, frictional torque and lid shear stress.
"""

import argparse
import time

import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Range


def stamp_s(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--namespace", default="/sheartwin")
    ap.add_argument("--speeds", default="1.5,2.0,2.5", help="m/s, comma separated")
    ap.add_argument("--hold-s", type=float, default=0.02, help="sim seconds per speed")
    ap.add_argument("--wall-timeout", type=float, default=600.0)
    args = ap.parse_args()
    ns = args.namespace.rstrip("/")
    speeds = [float(s) for s in args.speeds.split(",")]

    rclpy.init()
    node = rclpy.create_node("sheartwin_speed_ramp")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    data = {"speed": [], "film": [], "load": [], "torque": [], "lid_shear": []}
    now = {"t": None}
    node.create_subscription(Clock, "/clock", lambda m: now.update(t=m.clock.sec + m.clock.nanosec * 1e-9), qos)
    node.create_subscription(TwistStamped, f"{ns}/trough/velocity",
                             lambda m: data["speed"].append((stamp_s(m.header), m.twist.linear.x)), qos)
    node.create_subscription(Range, f"{ns}/film/thickness",
                             lambda m: data["film"].append((stamp_s(m.header), m.range)), qos)
    node.create_subscription(WrenchStamped, f"{ns}/lid/load_cell", lambda m: (
        data["load"].append((stamp_s(m.header), m.wrench.force.z)),
        data["torque"].append((stamp_s(m.header), m.wrench.torque.z))), qos)
    node.create_subscription(FluidPressure, f"{ns}/lid/shear_stress",
                             lambda m: data["lid_shear"].append((stamp_s(m.header), m.fluid_pressure)), qos)
    pub = node.create_publisher(TwistStamped, f"{ns}/setpoint/speed", qos)

    deadline = time.monotonic() + args.wall_timeout
    while (now["t"] is None or pub.get_subscription_count() == 0) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if now["t"] is None:
        raise SystemExit("no /clock from the node: is `sheartwin run` running on this ROS_DOMAIN_ID?")
    start = round((now["t"] + 0.005) * 1000) / 1000  # a whole ms a little ahead
    holds = []
    for i, speed in enumerate(speeds):
        at = start + i * args.hold_s
        m = TwistStamped()
        ns_ = round(at * 1e9)
        m.header.stamp = Time(sec=ns_ // 1_000_000_000, nanosec=ns_ % 1_000_000_000)
        m.twist.linear.x = speed
        pub.publish(m)
        holds.append((speed, at, at + args.hold_s))
    print(f"sent {len(speeds)} setpoints from sim time {start:.3f} s, {args.hold_s} s each", flush=True)
    end = holds[-1][2]
    while (now["t"] or 0.0) < end + 0.002 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)

    def mean(key, lo, hi):
        v = [x for t, x in data[key] if lo < t <= hi]
        return sum(v) / len(v) if v else float("nan")

    print(f"{'setpoint m/s':>12} {'speed m/s':>10} {'film mm':>8} {'load N':>8} {'torque N m':>10} {'lid shear Pa':>12}")
    for speed, lo, hi in holds:
        mid = (lo + hi) / 2
        print(f"{speed:12.3f} {mean('speed', mid, hi):10.3f} {1e3 * mean('film', mid, hi):8.4f} "
              f"{mean('load', mid, hi):8.3f} {mean('torque', mid, hi):10.4f} {mean('lid_shear', mid, hi):12.1f}",
              flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
