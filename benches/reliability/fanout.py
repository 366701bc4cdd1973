"""Fan-out (issue 16): the node on the surrogate tier paced to wall time, pinned to core 0
(`taskset -c 0`), in five phases. Baseline: the node alone, no subscriber at all. Join: two
subscriber processes on core 1 start, each holding SUBS subscriptions on every channel the node
publishes at the DAQ rate and on /diagnostics, plus a third process with one subscription on
each; the phase ends when every subscription has had a message. Fan-out. Stall: the third is
stopped (SIGSTOP) for STALL_S seconds, then continued. After. Then the node is stopped (SIGINT;
it publishes every sample it made) and, a second later, the subscribers. Every subscription
counts its messages and checks the header stamps for gaps (a step of more than one DAQ
period), repeats and steps back.

Then, from the node's MCAP log (Foxglove's `mcap`): the simulation's stepping rate in each
phase against the baseline (sim time over wall time between the /diagnostics reports, and the
real-time factor they carry), the counters the node has for a subscriber that does not keep
up (`dropped_samples`, `publish_failures`) in each phase and second by second, and per
subscription what it got against what the node logged (= handed to DDS) from its first message
to the node's last. Reports one JSON document (OUT_DIR/fanout.json too).

Usage, as root (fanout.sh runs the first half in a private network namespace):
    bash benches/reliability/fanout.sh SHEARTWIN_BINARY SECONDS OUT_DIR
which runs `fanout.py run BINARY SECONDS OUT_DIR` (.venv-ros) then `fanout.py check OUT_DIR`
(.venv-mcap). SECONDS is the wall time of the baseline, fan-out, stall and after phases together
(the join takes what it takes); 30 checks the script. FANOUT_SUBS (default 10): subscriptions
per channel in each of the two subscriber processes. FANOUT_STALL_S (default a quarter of
SECONDS): how long the third one is stopped. FANOUT_SAMPLE_S: the DAQ period (default the
scene's, 1 ms); a subscriber process here counts at most about 35 000 messages a second (on a core of its own), so 10
subscriptions a channel want FANOUT_SAMPLE_S=0.01. FANOUT_TAKE: how subscribers take messages
(`poll`, the default; `events` or `single`: through an rclpy executor).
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
# The DAQ period: scenes/small.toml's (measure.sample_s, its default 1 ms), or FANOUT_SAMPLE_S
# (the node gets `--set measure.sample_s=...`): one sample a step of the header stamps.
SAMPLE_S = os.environ.get("FANOUT_SAMPLE_S", "")
SAMPLE_NS = round(float(SAMPLE_S or "0.001") * 1e9)
sys.path.insert(0, str(ROOT / "tests"))
from channel_list import CHANNELS as TABLE, absolute, module_and_class  # noqa: E402

# Every channel the node publishes at the DAQ rate, and /diagnostics (1 Hz of wall time), as
# (topic, message module, message class); /rosout (events only, transient local) is left out.
CHANNELS = [(c["topic"], *module_and_class(c["type"]))
            for c in TABLE if c["direction"] == "publish" and c["rate"] in ("daq", "wall")]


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
        old.unlink(missing_ok=True)
    stall_s = float(os.environ.get("FANOUT_STALL_S", str(seconds / 4)))
    phase_s = (seconds - stall_s) / 3  # baseline, fan-out and after alike
    os.environ.update(ROS_DOMAIN_ID="85", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env = dict(os.environ)
    node_proc = subprocess.Popen(
        ["taskset", "-c", "0", binary, "run", "--scene", str(ROOT / "scenes/small.toml"),
         "--tier", "surrogate", "--mcap", str(log)]
        + (["--set", f"measure.sample_s={SAMPLE_S}"] if SAMPLE_S else []),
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
    # Joining (the subscribers start, discover and match) is a phase of its own, outside the
    # baseline and the fan-out alike.
    mark("join", procs)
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
    # The node first: it publishes every sample it has made and stays up a moment for resends,
    # so that every subscription that keeps up ends on the node's last sample. Then the
    # subscribers, a second after (each writes its counts).
    node_proc.send_signal(signal.SIGINT)
    node_proc.wait(timeout=60)
    assert node_proc.returncode == 0, (out / "node.stderr").read_text()
    time.sleep(1.0)
    for name in ("a", "b", "stall"):
        procs[name].send_signal(signal.SIGINT)
    for name in ("a", "b", "stall"):
        assert procs[name].wait(timeout=60) == 0, (out / f"sub_{name}.stderr").read_text()
    (out / "phases.json").write_text(json.dumps({
        "seconds": seconds, "subs_per_channel": SUBS, "stall_s": stall_s, "phase_s": phase_s,
        "sample_ns": SAMPLE_NS,
        "marks_unix_ns": marks, "cpu_s": cpu, "loadavg": loads,
    }))


class Counted:
    """One subscription's count and stamp checks."""

    # At most this many gaps kept, each (first missing stamp ns, samples missing).
    KEEP_GAPS = 20_000

    def __init__(self, period_ns):
        self.period_ns = period_ns  # None: no fixed period (/diagnostics), order only
        self.count = 0
        self.first = self.last = None
        self.missing = self.repeats = self.back = 0
        self.gaps = []
        self.per_second = {}  # wall second (unix) -> messages that came in it

    def take(self, data):
        # Every message here starts with a builtin_interfaces/Time (a Header's stamp, or
        # Clock's clock) right after the 4-byte CDR encapsulation: no need to decode it.
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        t = sec * 1_000_000_000 + nanosec
        if self.last is None:
            self.first = self.last = t
        else:
            step = t - self.last
            if step == 0:
                self.repeats += 1
            elif step < 0:
                self.back += 1
            else:
                if self.period_ns and step > self.period_ns * 3 // 2:
                    lost = round(step / self.period_ns) - 1
                    self.missing += lost
                    if len(self.gaps) < self.KEEP_GAPS:
                        self.gaps.append((self.last + self.period_ns, lost))
                self.last = t
        self.count += 1
        second = int(time.time())
        self.per_second[second] = self.per_second.get(second, 0) + 1

    def report(self):
        return {"count": self.count, "first_ns": self.first, "last_ns": self.last, "gap_count": len(self.gaps),
                "missing": self.missing, "repeats": self.repeats, "back": self.back, "gaps": self.gaps,
                "per_second": self.per_second}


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
    subscriptions = []
    for channel, module, cls in CHANNELS:
        msg_type = getattr(importlib.import_module(module), cls)
        for k in range(count):
            c = Counted(None if channel == "/diagnostics" else SAMPLE_NS)
            counted[(channel, k)] = c
            subscriptions.append((node.create_subscription(msg_type, absolute(channel), c.take, qos, raw=True), c))
    ready = False
    started = time.time()

    def check_ready():
        nonlocal ready
        if not ready and all(c.count > 0 for c in counted.values()):
            (out / f"{name}.ready").write_text(str(time.time() - started))
            ready = True

    mode = os.environ.get("FANOUT_TAKE", "poll")
    if mode == "poll":
        # Takes every waiting message of every subscription in turn, without an executor:
        # a callback through rclpy's executors costs several times a bare take, and on this
        # machine the subscribers, not the node, would be what is measured. Sleeps 1 ms when
        # a round found nothing.
        while not stop:
            took = 0
            for s, c in subscriptions:
                while True:
                    with s.handle:
                        got = s.handle.take_message(s.msg_type, True)
                    if got is None:
                        break
                    c.take(got[0])
                    took += 1
            check_ready()
            if not took:
                time.sleep(0.001)
    else:
        # FANOUT_TAKE=events or single: rclpy's (C++) events executor or its
        # SingleThreadedExecutor, calling each subscription's callback.
        if mode == "single":
            from rclpy.executors import SingleThreadedExecutor
            executor = SingleThreadedExecutor()
        else:
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        executor.add_node(node)
        while not stop:
            executor.spin_once(timeout_sec=0.1)
            check_ready()
        executor.shutdown()
    (out / f"sub_{name}.json").write_text(json.dumps({
        "name": name, "subs_per_channel": count, "take": mode, "cpu_s": cpu_s(os.getpid()),
        "subscriptions": [{"channel": ch, "k": k, **c.report()} for (ch, k), c in counted.items()],
    }))
    node.destroy_node()
    rclpy.try_shutdown()


def check(out):
    import bisect

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    phases = json.loads((out / "phases.json").read_text())
    marks = phases["marks_unix_ns"]
    names = ["baseline", "join", "fanout", "stall", "after"]
    bounds = {n: (marks[n], marks[nxt]) for n, nxt in zip(names, names[1:] + ["end"])}
    with open(out / "fanout.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        logged_counts = {c.topic: summary.statistics.channel_message_counts.get(i, 0)
                         for i, c in summary.channels.items()}
        f.seek(0)
        diagnostics = []  # (publish wall ns, values, status message, header stamp ns)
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
        return bisect.bisect_right(clock, b) - bisect.bisect_left(clock, a)

    # Each phase's sim-time interval: the wall marks through the reports' (wall, sim time).
    walls = [d[0] for d in diagnostics]
    sims = [d[3] for d in diagnostics]

    def sim_at(wall_ns):
        i = min(max(bisect.bisect_left(walls, wall_ns), 1), len(walls) - 1)
        w0, w1, s0, s1 = walls[i - 1], walls[i], sims[i - 1], sims[i]
        return s0 + (s1 - s0) * (wall_ns - w0) / (w1 - w0)

    sim_bounds = {n: (sim_at(a), sim_at(b)) for n, (a, b) in bounds.items()}

    def counter(values, key):
        return int(values[key])

    # Stepping rate per phase: sim time over wall time between the first and last report
    # inside it (the first report a second in, so it covers none of the phase before); the
    # counters' growth from the last report before the phase to its last one inside.
    rates = {}
    for n, (a, b) in bounds.items():
        inside = [d for d in diagnostics if a + 1_000_000_000 <= d[0] <= b]
        before = [d for d in diagnostics if d[0] < a] or diagnostics[:1]
        if len(inside) < 2:
            rates[n] = None
            continue
        rtf = [float(d[1]["real_time_factor"]) for d in inside]
        rates[n] = {
            "reports": len(inside),
            "sim_over_wall": (inside[-1][3] - inside[0][3]) / (inside[-1][0] - inside[0][0]),
            "real_time_factor": {"mean": sum(rtf) / len(rtf), "least": min(rtf), "most": max(rtf)},
            "dropped_samples": counter(inside[-1][1], "dropped_samples") - counter(before[-1][1], "dropped_samples"),
            "publish_failures": counter(inside[-1][1], "publish_failures") - counter(before[-1][1], "publish_failures"),
            "logged_samples": logged_between(*sim_bounds[n]),
            "behind_warnings": sum(1 for d in inside if d[2].startswith("behind real time")),
        }
    base = rates["baseline"]["sim_over_wall"] if rates["baseline"] else None
    for n in names:
        if rates[n] and base:
            rates[n]["ratio_to_baseline"] = rates[n]["sim_over_wall"] / base

    period = phases["sample_ns"]

    def lost_in(gaps, lo, hi):
        """Samples of these gaps with stamps in [lo, hi)."""
        total = 0
        for start, n in gaps:
            end = start + n * period
            if end > lo and start < hi:
                total += (min(end, hi) - max(start, lo) + period - 1) // period
        return total

    docs = {name: json.loads((out / f"sub_{name}.json").read_text()) for name in ("a", "b", "stall")}
    # The node's last sample and report: the node stopped first, so a subscription whose last
    # message is older lost the samples in between too.
    common_end = {channel: clock[-1] for channel, _, _ in CHANNELS}
    common_end["/diagnostics"] = max(sims)
    # Whole wall seconds of each phase, its first second left out (the phase before's tail).
    seconds_of = {n: range(a // 1_000_000_000 + 1, b // 1_000_000_000) for n, (a, b) in bounds.items()}

    # Per subscription: what it got against what the node logged from its first message to the
    # node's last.
    subscribers = {}
    missing_sets = {}  # (process, channel) -> stamps missing from its first subscription
    for name, doc in docs.items():
        rows = []
        for s in doc["subscriptions"]:
            if s["channel"] == "/diagnostics":
                want = sum(1 for d in diagnostics if s["first_ns"] <= d[3] <= common_end["/diagnostics"])
            else:
                want = logged_between(s["first_ns"], common_end[s["channel"]])
            # Its silence at the end (from its last message to the node's last) is a gap too.
            tail = (common_end[s["channel"]] - s["last_ns"]) // period if s["channel"] != "/diagnostics" else 0
            s["gaps"] = s["gaps"] + ([[s["last_ns"] + period, tail]] if tail > 0 else [])
            rows.append({**s, "logged_to_the_end": want, "lost": want - s["count"] + s["repeats"]})
            if s["k"] == 0 and s["channel"] != "/diagnostics":
                missing_sets[(name, s["channel"])] = {g + i * period for g, n in s["gaps"] for i in range(n)}
        daq = [r for r in rows if r["channel"] != "/diagnostics"]
        # Messages a DAQ subscription got per wall second, on average over the process's.
        per_second = {}
        for r in daq:
            for second, k in r["per_second"].items():
                per_second[int(second)] = per_second.get(int(second), 0) + k / len(daq)
        delivered = {}
        for n in names:
            got = [per_second.get(t, 0) for t in seconds_of[n]]
            if got and rates[n]:
                sent = rates[n]["sim_over_wall"] * 1e9 / period  # samples the node made a second
                delivered[n] = {"per_subscription_per_s": round(sum(got) / len(got), 1),
                                "least_second": round(min(got), 1), "share_of_samples_made": round(sum(got) / len(got) / sent, 4)}
        subscribers[name] = {
            "subscriptions": len(rows), "subs_per_channel": doc["subs_per_channel"], "cpu_s": doc["cpu_s"],
            "received": sum(r["count"] for r in rows),
            "logged_to_the_end": sum(r["logged_to_the_end"] for r in rows),
            "daq_received_least": min(r["count"] for r in daq), "daq_received_most": max(r["count"] for r in daq),
            "lost": sum(r["lost"] for r in rows),
            "lost_share": round(sum(r["lost"] for r in rows) / max(1, sum(r["logged_to_the_end"] for r in rows)), 4),
            "lost_by_phase_per_subscription": {
                n: round(sum(lost_in(r["gaps"], *sim_bounds[n]) for r in daq) / len(daq), 1) for n in names},
            "delivered_by_phase": delivered,
            "subscriptions_with_loss": sum(1 for r in rows if r["lost"] > 0),
            "diagnostics_lost": sum(r["lost"] for r in rows if r["channel"] == "/diagnostics"),
            "gaps": sum(r["gap_count"] for r in rows), "missing_by_stamps": sum(r["missing"] for r in rows),
            "repeats": sum(r["repeats"] for r in rows), "back": sum(r["back"] for r in rows),
            "per_second": [round(per_second.get(t, 0), 1) for t in range(marks["join"] // 1_000_000_000,
                                                                          marks["end"] // 1_000_000_000 + 1)],
        }
    # A sample missing from every process's first subscription of its channel was, most likely,
    # never sent (the node's writer refused it: a publish failure); one missing from some only
    # was lost between the writer and those readers, or in a reader's history.
    shared = {"missing_from_all_three": 0, "missing_from_some": 0}
    for channel, _, _ in CHANNELS:
        if channel == "/diagnostics":
            continue
        sets = [missing_sets[(n, channel)] for n in ("a", "b", "stall")]
        every = set.intersection(*sets)
        shared["missing_from_all_three"] += len(every)
        shared["missing_from_some"] += len(set.union(*sets)) - len(every)
    # The node's counters by wall second (a report's publish time), from the join to the end.
    failures_per_s = {}
    previous = 0
    for d in diagnostics:
        f = counter(d[1], "publish_failures")
        failures_per_s[d[0] // 1_000_000_000] = failures_per_s.get(d[0] // 1_000_000_000, 0) + f - previous
        previous = f
    timeline = {
        "first_second_unix": marks["join"] // 1_000_000_000,
        "marks_s": {n: round((marks[n] - marks["join"]) * 1e-9, 1) for n in marks},
        "publish_failures_per_s": [failures_per_s.get(t, 0) for t in range(marks["join"] // 1_000_000_000,
                                                                           marks["end"] // 1_000_000_000 + 1)],
    }
    wall = {n: (b - a) * 1e-9 for n, (a, b) in bounds.items()}
    cpu = phases["cpu_s"]
    node_cpu = {n: round((cpu[nxt]["node"] - cpu[n]["node"]) / wall[n], 3)
                for n, nxt in zip(names, names[1:] + ["end"])}
    last = diagnostics[-1][1]
    report = {
        "seconds": phases["seconds"], "subs_per_channel": phases["subs_per_channel"],
        "stall_s": phases["stall_s"], "sample_ns": period, "phase_wall_s": wall, "loadavg": phases["loadavg"],
        "rates": rates,
        "node_cpu_cores": node_cpu,
        "log": {"clock": logged_counts.get("/clock"), "diagnostics": logged_counts.get("/diagnostics"),
                "clock_steps_not_one_period": sum(1 for s in steps if s != period)},
        "diagnostics_last": {k: last[k] for k in ("dropped_samples", "publish_failures")},
        "subscribers": subscribers,
        "first_subscriptions_per_channel": shared,
        "timeline": timeline,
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
