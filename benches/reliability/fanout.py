"""Fan-out (issue 16): the node on the surrogate tier paced to wall time, pinned to core 0
(`taskset -c 0`), first alone (the baseline), then with two subscriber processes on core 1
each holding SUBS subscriptions on every channel the node publishes at the DAQ rate and on
/diagnostics, plus a third process with one subscription on each of them that is stopped
(SIGSTOP) for STALL_S seconds half way and then continued. Every subscription counts its
messages and checks the header stamps for gaps (a step of more than one DAQ period), repeats
and steps back.

Then, from the node's MCAP log (Foxglove's `mcap`): the simulation's stepping rate in each
phase against the baseline (sim time over wall time between the /diagnostics reports, and the
real-time factor they carry), the counters the node has for a subscriber that does not keep
up (`dropped_samples`, `publish_failures`) in each phase, and per subscription what it got
against what the node logged (= handed to DDS) between its first and last message. Reports
one JSON document (OUT_DIR/fanout.json too).

Usage, as root (fanout.sh runs the first half in a private network namespace):
    bash benches/reliability/fanout.sh SHEARTWIN_BINARY SECONDS OUT_DIR
which runs `fanout.py run BINARY SECONDS OUT_DIR` (.venv-ros) then `fanout.py check OUT_DIR`
(.venv-mcap). SECONDS is the wall time of the four phases together (baseline, fan-out, stall,
after); the issue's run is 120, 30 checks the script. FANOUT_SUBS (default 10): subscriptions
per channel in each of the two subscriber processes. FANOUT_STALL_S (default a quarter of
SECONDS): how long the third one is stopped.
"""

import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SUBS = int(os.environ.get("FANOUT_SUBS", "10"))
# The DAQ period of scenes/small.toml (measure.sample_s, its default 1 ms): one sample a step
# of the header stamps.
SAMPLE_NS = 1_000_000
NS = "/sheartwin"
# Every channel the node publishes at the DAQ rate (msgs::channels::CHANNELS), and
# /diagnostics (1 Hz of wall time). /rosout (events only, transient local) is left out.
CHANNELS = [
    ("trough/velocity", "geometry_msgs.msg", "TwistStamped"),
    ("film/thickness", "sensor_msgs.msg", "Range"),
    ("lid/load_cell", "geometry_msgs.msg", "WrenchStamped"),
    ("bottom/normal_stress", "sensor_msgs.msg", "FluidPressure"),
    ("bottom/shear_stress", "sensor_msgs.msg", "FluidPressure"),
    ("lid/normal_stress", "sensor_msgs.msg", "FluidPressure"),
    ("lid/shear_stress", "sensor_msgs.msg", "FluidPressure"),
    ("section/lid_force", "geometry_msgs.msg", "WrenchStamped"),
    ("section/bottom_force", "geometry_msgs.msg", "WrenchStamped"),
    ("bulk/solid_fraction", "sensor_msgs.msg", "RelativeHumidity"),
    ("bulk/granular_temperature", "sensor_msgs.msg", "Temperature"),
    ("/clock", "rosgraph_msgs.msg", "Clock"),
    ("/diagnostics", "diagnostic_msgs.msg", "DiagnosticArray"),
]


def topic(name):
    return name if name.startswith("/") else f"{NS}/{name}"


def cpu_s(pid):
    """User + system CPU seconds of a process so far (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def loadavg():
    return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]


def run(binary, seconds, out):
    """The orchestrator: starts the node and the subscribers, marks the phases. It talks no
    DDS itself, so that the baseline has no subscriber at all."""
    out.mkdir(parents=True, exist_ok=True)
    log = out / "fanout.mcap"
    for old in [log, *out.glob("*.ready"), *out.glob("sub_*.json")]:
        old.unlink()
    stall_s = float(os.environ.get("FANOUT_STALL_S", str(seconds / 4)))
    phase_s = (seconds - stall_s) / 3  # baseline, fan-out and after alike
    os.environ.update(ROS_DOMAIN_ID="85", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env = dict(os.environ)
    node_proc = subprocess.Popen(
        ["taskset", "-c", "0", binary, "run", "--scene", str(ROOT / "scenes/small.toml"),
         "--tier", "surrogate", "--mcap", str(log)],
        env=env, stdout=subprocess.DEVNULL, stderr=open(out / "node.stderr", "w"))
    # Stepping once the log has its first chunks (a chunk closes when a second old).
    limit = time.monotonic() + 60
    while not (log.exists() and log.stat().st_size > 200_000):
        assert node_proc.poll() is None, (out / "node.stderr").read_text()
        assert time.monotonic() < limit, "the node logged nothing within 60 s"
        time.sleep(0.1)
    marks = {}  # phase boundary -> wall time (unix ns, the log's publish_time clock)
    cpu = {}
    loads = {}

    def mark(name, procs):
        marks[name] = time.time_ns()
        cpu[name] = {k: cpu_s(p.pid) for k, p in procs.items() if p.poll() is None}
        loads[name] = loadavg()

    procs = {"node": node_proc}
    mark("baseline", procs)
    time.sleep(phase_s)
    for name, count in [("a", SUBS), ("b", SUBS), ("stall", 1)]:
        procs[name] = subprocess.Popen(
            ["taskset", "-c", "1", sys.executable, __file__, "sub", name, str(count), str(out)],
            env=env, stderr=open(out / f"sub_{name}.stderr", "w"))
    limit = time.monotonic() + 120
    while not all((out / f"{n}.ready").exists() for n in ("a", "b", "stall")):
        for name, p in procs.items():
            assert p.poll() is None, f"{name} ended early: " + (
                (out / "node.stderr") if name == "node" else (out / f"sub_{name}.stderr")).read_text()
        assert time.monotonic() < limit, "the subscribers got no message on every subscription within 120 s"
        time.sleep(0.1)
    mark("fanout", procs)
    time.sleep(phase_s)
    mark("stall", procs)
    procs["stall"].send_signal(signal.SIGSTOP)
    time.sleep(stall_s)
    procs["stall"].send_signal(signal.SIGCONT)
    mark("after", procs)
    time.sleep(phase_s)
    mark("end", procs)
    # The subscribers first (each writes its counts), then the node.
    for name in ("a", "b", "stall"):
        procs[name].send_signal(signal.SIGINT)
    for name in ("a", "b", "stall"):
        assert procs[name].wait(timeout=60) == 0, (out / f"sub_{name}.stderr").read_text()
    node_proc.send_signal(signal.SIGINT)
    node_proc.wait(timeout=60)
    assert node_proc.returncode == 0, (out / "node.stderr").read_text()
    (out / "phases.json").write_text(json.dumps({
        "seconds": seconds, "subs_per_channel": SUBS, "stall_s": stall_s, "phase_s": phase_s,
        "marks_unix_ns": marks, "cpu_s": cpu, "loadavg": loads,
    }))


class Counted:
    """One subscription's count and stamp checks."""

    def __init__(self, period_ns):
        self.period_ns = period_ns  # None: no fixed period (/diagnostics), order only
        self.count = 0
        self.first = self.last = None
        self.gaps = self.missing = self.repeats = self.back = 0
        self.gap_examples = []  # (wall unix s when it came, stamp s, samples missing)

    def take(self, data):
        # Every message here starts with a builtin_interfaces/Time (a Header's stamp, or
        # Clock's clock) right after the 4-byte CDR encapsulation: no need to decode it.
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        t = sec * 1_000_000_000 + nanosec
        if self.last is None:
            self.first = t
        else:
            step = t - self.last
            if step == 0:
                self.repeats += 1
            elif step < 0:
                self.back += 1
            elif self.period_ns and step > self.period_ns * 3 // 2:
                self.gaps += 1
                lost = round(step / self.period_ns) - 1
                self.missing += lost
                if len(self.gap_examples) < 10:
                    self.gap_examples.append((round(time.time(), 3), t / 1e9, lost))
        self.last = max(t, self.last if self.last is not None else t)
        self.count += 1

    def report(self):
        return {"count": self.count, "first_ns": self.first, "last_ns": self.last, "gaps": self.gaps,
                "missing": self.missing, "repeats": self.repeats, "back": self.back,
                "gap_examples": self.gap_examples}


def sub(name, count, out):
    """A subscriber process: `count` subscriptions on every channel of CHANNELS, each counting
    raw messages (undecoded: the stamp is read from the bytes, so Python keeps up)."""
    import importlib

    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    node = rclpy.create_node(f"sheartwin_fanout_{name}")
    # Reliable and volatile, as the node offers; keep last 1000 (a second of samples) so that a
    # subscriber busy for a moment with its other subscriptions still has them all.
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    counted = {}
    for channel, module, cls in CHANNELS:
        msg_type = getattr(importlib.import_module(module), cls)
        for k in range(count):
            c = Counted(None if channel == "/diagnostics" else SAMPLE_NS)
            counted[(channel, k)] = c
            node.create_subscription(msg_type, topic(channel), c.take, qos, raw=True)
    # FANOUT_EXECUTOR=single: rclpy's SingleThreadedExecutor instead of the (C++) events
    # executor, which takes messages at several times its rate.
    if os.environ.get("FANOUT_EXECUTOR") == "single":
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor()
    else:
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    executor.add_node(node)
    ready = False
    started = time.time()
    while not stop:
        executor.spin_once(timeout_sec=0.1)
        if not ready and all(c.count > 0 for c in counted.values()):
            (out / f"{name}.ready").write_text(str(time.time() - started))
            ready = True
    (out / f"sub_{name}.json").write_text(json.dumps({
        "name": name, "subs_per_channel": count, "cpu_s": cpu_s(os.getpid()),
        "subscriptions": [{"channel": ch, "k": k, **c.report()} for (ch, k), c in counted.items()],
    }))
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def check(out):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    phases = json.loads((out / "phases.json").read_text())
    marks = phases["marks_unix_ns"]
    names = ["baseline", "fanout", "stall", "after"]
    bounds = {n: (marks[n], marks[nxt]) for n, nxt in zip(names, names[1:] + ["end"])}
    with open(out / "fanout.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        logged_counts = {c.topic: summary.statistics.channel_message_counts.get(i, 0)
                         for i, c in summary.channels.items()}
        f.seek(0)
        diagnostics = []  # (publish wall ns, values)
        for schema, channel, message, ros in reader.iter_decoded_messages(topics=["/diagnostics"]):
            values = {kv.key: kv.value for kv in ros.status[0].values}
            stamp = ros.header.stamp.sec * 1_000_000_000 + ros.header.stamp.nanosec
            diagnostics.append((message.publish_time, values, ros.status[0].message, stamp))
        f.seek(0)
        # The sim time of every sample the node logged (it logs a sample before it publishes it,
        # so this is what it handed to DDS, whatever DDS did with it).
        clock = sorted(m.log_time for _, _, m in reader.iter_messages(topics=["/clock"]))
    steps = [b - a for a, b in zip(clock, clock[1:])]

    def logged_between(a, b):
        import bisect
        return bisect.bisect_right(clock, b) - bisect.bisect_left(clock, a)

    # Stepping rate per phase: sim time over wall time between the first and last report
    # inside it (the first report a second in, so it covers none of the phase before).
    rates = {}
    for n, (a, b) in bounds.items():
        inside = [d for d in diagnostics if a + 1_000_000_000 <= d[0] <= b]
        if len(inside) < 2:
            rates[n] = None
            continue
        sim = [float(d[1]["sim_time_s"]) for d in inside]
        rtf = [float(d[1]["real_time_factor"]) for d in inside]
        rates[n] = {
            "reports": len(inside),
            "sim_over_wall": (sim[-1] - sim[0]) / ((inside[-1][0] - inside[0][0]) * 1e-9),
            "real_time_factor": {"mean": sum(rtf) / len(rtf), "least": min(rtf), "most": max(rtf)},
            "dropped_samples": [int(inside[0][1]["dropped_samples"]), int(inside[-1][1]["dropped_samples"])],
            "publish_failures": [int(inside[0][1]["publish_failures"]), int(inside[-1][1]["publish_failures"])],
            "warnings": sorted({d[2] for d in inside if not d[2].startswith("running at")}),
        }
    base = rates["baseline"]["sim_over_wall"] if rates["baseline"] else None
    for n in names:
        if rates[n] and base:
            rates[n]["ratio_to_baseline"] = rates[n]["sim_over_wall"] / base
    last = diagnostics[-1][1]

    # Per subscription: what it got against what the node logged between its first and last.
    subscribers = {}
    for name in ("a", "b", "stall"):
        doc = json.loads((out / f"sub_{name}.json").read_text())
        rows = []
        for s in doc["subscriptions"]:
            if s["channel"] == "/diagnostics":
                want = sum(1 for d in diagnostics if s["first_ns"] <= d[3] <= s["last_ns"])
            else:
                want = logged_between(s["first_ns"], s["last_ns"])
            rows.append({**s, "logged_in_its_span": want, "lost": want - s["count"] + s["repeats"]})
        daq = [r for r in rows if r["channel"] != "/diagnostics"]
        subscribers[name] = {
            "subscriptions": len(rows), "subs_per_channel": doc["subs_per_channel"], "cpu_s": doc["cpu_s"],
            "received": sum(r["count"] for r in rows),
            "daq_received_least": min(r["count"] for r in daq), "daq_received_most": max(r["count"] for r in daq),
            "lost_total": sum(r["lost"] for r in rows),
            "subscriptions_with_loss": sum(1 for r in rows if r["lost"] > 0),
            "gaps": sum(r["gaps"] for r in rows), "missing_by_stamps": sum(r["missing"] for r in rows),
            "repeats": sum(r["repeats"] for r in rows), "back": sum(r["back"] for r in rows),
            "worst": sorted(rows, key=lambda r: -r["lost"])[:3],
        }
    wall = {n: (b - a) * 1e-9 for n, (a, b) in bounds.items()}
    cpu = phases["cpu_s"]
    node_cpu = {n: (cpu[nxt]["node"] - cpu[n]["node"]) / wall[n]
                for n, nxt in zip(names, names[1:] + ["end"])}
    report = {
        "seconds": phases["seconds"], "subs_per_channel": phases["subs_per_channel"],
        "stall_s": phases["stall_s"], "phase_wall_s": wall, "loadavg": phases["loadavg"],
        "rates": rates,
        "node_cpu_cores": node_cpu,
        "log": {"clock": logged_counts.get("/clock"), "diagnostics": logged_counts.get("/diagnostics"),
                "clock_steps_not_one_period": sum(1 for s in steps if s != SAMPLE_NS)},
        "diagnostics_last": {k: last[k] for k in ("dropped_samples", "publish_failures", "real_time_factor")},
        "subscribers": subscribers,
    }
    text = json.dumps(report, indent=1)
    (out / "fanout.json").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    if sys.argv[1] == "run":
        run(sys.argv[2], float(sys.argv[3]), Path(sys.argv[4]))
    elif sys.argv[1] == "sub":
        sub(sys.argv[2], int(sys.argv[3]), Path(sys.argv[4]))
    else:
        sys.exit(check(Path(sys.argv[2])))
