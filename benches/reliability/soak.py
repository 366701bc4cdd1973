"""Soak (issue 16): the node on the surrogate tier paced to wall time for SECONDS, with one
reliable rclpy subscriber on /clock and /diagnostics. Reports, as one JSON document: the
node's resident memory once a second (first, last, peak, drift per hour after the first 10 %
of the run), the /clock samples the subscriber got against the node's own count (gaps and
repeats), the diagnostics per second of wall time (least, most), and the log: complete
(`export` reads it), its /clock rows, its bytes and bytes per hour.

Usage, as root (it runs itself in a private network namespace):
    bash benches/reliability/soak.sh SHEARTWIN_BINARY SECONDS OUT_DIR
The lead's long run is SECONDS=3600; a short one (60 s) checks the script.
With SOAK_MAX_LOG_DURATION=S the node splits its log every S seconds of sim time
(`--max-log-duration`: soak_0.mcap, soak_1.mcap, ...) and each file is exported on its own.
SOAK_TIER (default `surrogate`) and SOAK_PACE (default `realtime`) choose the node's tier and
pace: `SOAK_TIER=live SOAK_PACE=fast` is the fastest particle tier flat out, whose /clock
steps are one DAQ period of sim time, however fast they come.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock

BIN, SECONDS, OUT = sys.argv[1], float(sys.argv[2]), Path(sys.argv[3])
OUT.mkdir(parents=True, exist_ok=True)
ROOT = Path(__file__).resolve().parents[2]
LOG = OUT / "soak.mcap"
# The node and this subscriber alike: loopback has no multicast in the namespace.
os.environ.update(ROS_DOMAIN_ID="83", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
ENV = dict(os.environ)


def rss_bytes(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


SPLIT_S = os.environ.get("SOAK_MAX_LOG_DURATION")
split_args = ["--max-log-duration", SPLIT_S] if SPLIT_S else []
node_proc = subprocess.Popen(
    [BIN, "run", "--scene", str(ROOT / "scenes/small.toml"), "--tier", os.environ.get("SOAK_TIER", "surrogate"),
     "--pace", os.environ.get("SOAK_PACE", "realtime"), "--mcap", str(LOG)] + split_args,
    env=ENV, stdout=subprocess.DEVNULL, stderr=open(OUT / "node.stderr", "w"))
rclpy.init()
sub = rclpy.create_node("sheartwin_soak")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
clocks = []
diagnostics_at = []
sub.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec), qos)
sub.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diagnostics_at.append(time.monotonic()), qos)
limit = time.monotonic() + 60
while not clocks:
    rclpy.spin_once(sub, timeout_sec=0.1)
    assert node_proc.poll() is None, (OUT / "node.stderr").read_text()
    assert time.monotonic() < limit, "no /clock from the node within 60 s"
start = time.monotonic()
rss = []
next_sample = start
while time.monotonic() - start < SECONDS:
    rclpy.spin_once(sub, timeout_sec=0.01)
    if time.monotonic() >= next_sample:
        rss.append(rss_bytes(node_proc.pid))
        next_sample += 1.0
node_proc.send_signal(signal.SIGINT)
end = time.monotonic() + 5
while time.monotonic() < end:
    rclpy.spin_once(sub, timeout_sec=0.05)
node_proc.wait(timeout=30)
rclpy.try_shutdown()

logs = sorted(OUT.glob("soak_*.mcap"), key=lambda p: int(p.stem.split("_")[1])) if SPLIT_S else [LOG]
logged = 0
for k, log in enumerate(logs):
    export = subprocess.run([BIN, "export", str(log), "--csv", str(OUT / f"csv{k}")], capture_output=True, text=True)
    assert export.returncode == 0, (log, export.stderr)
    with open(OUT / f"csv{k}" / "clock.csv") as f:
        logged += sum(1 for _ in csv.DictReader(f))
steps = [b - a for a, b in zip(clocks, clocks[1:])]
settled = rss[len(rss) // 10:]
hours = SECONDS / 3600
window = [t for t in diagnostics_at if start + 1 <= t < start + SECONDS - 1]
per_second = [sum(1 for t in window if s <= t - start < s + 1) for s in range(1, int(SECONDS) - 1)]
sizes = [log.stat().st_size for log in logs]
size = sum(sizes)
# The series behind the summary, for figures the summary leaves out (memory at a given minute).
(OUT / "series.json").write_text(json.dumps({"rss_bytes_per_s": rss, "diagnostics_per_s": per_second}))
print(json.dumps({
    "seconds": SECONDS,
    "rss_mb": {"first": rss[0] / 1e6, "after_3_min": rss[min(180, len(rss) - 1)] / 1e6,
               "last": rss[-1] / 1e6, "peak": max(rss) / 1e6,
               "drift_mb_per_hour": (settled[-1] - settled[0]) / 1e6 / (len(settled) / 3600) if len(settled) > 1 else None,
               "every_tenth": [round(r / 1e6, 1) for r in rss[:: max(1, len(rss) // 10)]]},
    "clock": {"received": len(clocks), "logged": logged, "gaps": sum(1 for s in steps if s > 1_000_000),
              "repeats": sum(1 for s in steps if s <= 0),
              "missing": sum(round(s / 1_000_000) - 1 for s in steps if s > 1_000_000)},
    "diagnostics_per_s": {"least": min(per_second, default=None), "most": max(per_second, default=None),
                          "windows": len(per_second), "windows_with_none": sum(1 for n in per_second if n == 0)},
    "log": {"bytes": size, "bytes_per_hour": size / hours, "files": len(logs),
            "largest_file_bytes": max(sizes)},
}, indent=1))
