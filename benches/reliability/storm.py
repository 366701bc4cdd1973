"""Setpoint storm (issue 16): stamped speed setpoints at 10 kHz for SECONDS to the node on the
surrogate tier paced to wall time, each stamped 5 ms ahead of the node's sim time (the latest
/clock, plus the wall time since it came), a triangle between 1.5 and 2.7 m/s (inside the small
surrogate's calibrated envelope, 1.4 to 2.8 m/s). Once a second of the storm one bad setpoint
more, in turn: 3.5 m/s and 1.0 m/s (outside the envelope), NaN, infinity, 10.5 and -0.5 m/s
(outside [0, 10]) and 2.0 m/s stamped at sim time -1 s; each must be refused. Then the bound:
MAX_PENDING + 10 setpoints stamped an hour ahead (they never fall due in the run), of which
the last 10 must be refused as beyond the queue's bound. Then SIGINT to the node.

Then, from the node's MCAP log alone (Foxglove's `mcap` with `mcap-ros2-support`): every
setpoint sent is in the log once, in the order sent, with its stamp and value; the refusals
(`/rosout`) are exactly the bad setpoints and the ten beyond the bound, each with its reason;
the last `/diagnostics` counts received, late and refused setpoints as sent; every accepted
setpoint is logged at the start of the first 50 us block at or after its stamp (the log time
of a setpoint record is the sim time it takes effect); and every DAQ sample's trough speed
(the mean over its 20 blocks of the speed in effect) equals the speed rebuilt from the sent
setpoints and their stamps alone. Reports one JSON document (OUT_DIR/storm.json too).

Usage, as root (storm.sh runs the first half in a private network namespace):
    bash benches/reliability/storm.sh SHEARTWIN_BINARY SECONDS OUT_DIR
which runs `storm.py send BINARY SECONDS OUT_DIR` (.venv-ros) then `storm.py check OUT_DIR`
(.venv-mcap). The issue's storm is SECONDS=60; 5 checks the script.
"""

import json
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RATE_HZ = 10_000
# How far ahead of the node's sim time a storm setpoint is stamped (STORM_LEAD_MS, default 5).
LEAD_NS = int(float(os.environ.get("STORM_LEAD_MS", "5")) * 1_000_000)
# The publisher's history: the channel table's keep last 1000, or STORM_HISTORY=keep_all.
HISTORY = os.environ.get("STORM_HISTORY", "keep_last")
# STORM_STALL_S: stop the node (SIGSTOP) for this long half way through the storm, then SIGCONT:
# a node that stalls (a loaded machine) while setpoints keep coming. Default 0, none.
STALL_S = float(os.environ.get("STORM_STALL_S", "0"))
# STORM_TASKSET=CPUS: the node pinned to those CPUs (`taskset -c CPUS`), to crowd its threads.
TASKSET = os.environ.get("STORM_TASKSET", "")
LOW, HIGH, TRIANGLE_S = 1.5, 2.7, 2.0
MAX_PENDING = 100_000  # twin::setpoint::MAX_PENDING
BEYOND = 10  # setpoints sent beyond the bound
FAR_NS = 3600 * 1_000_000_000  # the bound's setpoints: an hour ahead
SCENE_SPEED = 2.0  # scenes/small.toml, drive.speed_m_s
# (value, stamp override in ns or None, what the node must say)
BAD = [
    (3.5, None, "calibrated envelope"),
    (1.0, None, "calibrated envelope"),
    (float("nan"), None, "not finite"),
    (float("inf"), None, "not finite"),
    (10.5, None, "is outside [0, 10]"),
    (-0.5, None, "is outside [0, 10]"),
    (2.0, -1_000_000_000, "stamped before sim time 0"),
]


def triangle(k):
    """The storm's k-th speed: a triangle of period TRIANGLE_S (in setpoints sent)."""
    phase = (k / RATE_HZ / TRIANGLE_S) % 1.0
    return LOW + (HIGH - LOW) * (2 * phase if phase < 0.5 else 2 - 2 * phase)


def send(binary, seconds, out):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import TwistStamped
    from rosgraph_msgs.msg import Clock

    out.mkdir(parents=True, exist_ok=True)
    log = out / "storm.mcap"
    if log.exists():
        log.unlink()
    os.environ.update(ROS_DOMAIN_ID="84", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    pin = ["taskset", "-c", TASKSET] if TASKSET else []
    node_proc = subprocess.Popen(
        pin + [binary, "run", "--scene", str(ROOT / "scenes/small.toml"), "--tier", "surrogate",
               "--mcap", str(log)],
        env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=open(out / "node.stderr", "w"))
    rclpy.init()
    node = rclpy.create_node("sheartwin_storm")
    # The channel table's QoS for setpoint/speed: reliable, volatile, keep last 1000.
    history = HistoryPolicy.KEEP_ALL if HISTORY == "keep_all" else HistoryPolicy.KEEP_LAST
    qos = QoSProfile(depth=1000, history=history, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pub = node.create_publisher(TwistStamped, "/sheartwin/setpoint/speed", qos)
    latest = [None]  # (clock ns, monotonic ns when it came)

    def on_clock(m):
        latest[0] = (m.clock.sec * 1_000_000_000 + m.clock.nanosec, time.monotonic_ns())

    node.create_subscription(Clock, "/clock", on_clock, QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinning = threading.Thread(target=executor.spin, daemon=True)
    spinning.start()
    limit = time.monotonic() + 60
    while latest[0] is None or pub.get_subscription_count() < 1:
        assert node_proc.poll() is None, (out / "node.stderr").read_text()
        assert time.monotonic() < limit, "no /clock or no setpoint subscriber within 60 s"
        time.sleep(0.05)
    time.sleep(1.0)  # let the reliable match settle both ways

    msg = TwistStamped()
    msg.header.frame_id = "sheartwin_cell"
    sent = []  # (kind, value, stamp_ns, send monotonic ns, lead over the latest /clock ns)

    def publish(value, stamp_ns, kind):
        clock_ns, at_ns = latest[0]
        now = time.monotonic_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.twist.linear.x = value
        pub.publish(msg)
        sent.append((kind, value, stamp_ns, now, stamp_ns - clock_ns))

    last_stamp = [0]

    def ahead():
        """LEAD_NS past the node's sim time now (the latest /clock and the wall time since it
        came), never before the previous storm stamp: the stamps of one stream run forward."""
        clock_ns, at_ns = latest[0]
        last_stamp[0] = max(last_stamp[0] + 1, clock_ns + (time.monotonic_ns() - at_ns) + LEAD_NS)
        return last_stamp[0]

    n = int(seconds * RATE_HZ)
    start = time.monotonic_ns()
    bad_at = {RATE_HZ * s + RATE_HZ // 2: s for s in range(int(seconds))}
    for k in range(n):
        target = start + k * 1_000_000_000 // RATE_HZ
        wait = target - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait * 1e-9)
        if STALL_S > 0 and k == n // 2:
            node_proc.send_signal(signal.SIGSTOP)
            threading.Timer(STALL_S, node_proc.send_signal, (signal.SIGCONT,)).start()
        publish(triangle(k), ahead(), "storm")
        if k in bad_at:
            value, stamp, _ = BAD[bad_at[k] % len(BAD)]
            publish(value, last_stamp[0] if stamp is None else stamp, "bad")
    storm_end = time.monotonic_ns()
    # The storm's last setpoints fall due within their lead; then the queue is empty.
    time.sleep(0.2 + 4 * LEAD_NS * 1e-9)
    # Each in a block of its own (a refused one is logged at the sim time it was refused,
    # which the log's time rule raises to the last accepted one's block: never its own).
    far = (latest[0][0] + FAR_NS) // 50_000 * 50_000 + 25_000
    fill_start = time.monotonic_ns()
    for k in range(MAX_PENDING + BEYOND):
        publish(SCENE_SPEED, far + k * 50_000, "bound")
    fill_end = time.monotonic_ns()
    time.sleep(3.0)  # a /diagnostics report after the last setpoint
    node_proc.send_signal(signal.SIGINT)
    node_proc.wait(timeout=60)
    executor.shutdown()
    rclpy.try_shutdown()
    stderr = (out / "node.stderr").read_text()
    assert node_proc.returncode == 0, stderr
    (out / "sent.json").write_text(json.dumps({
        "seconds": seconds, "lead_ns": LEAD_NS, "history": HISTORY, "stall_s": STALL_S, "taskset": TASKSET,
        "storm_wall_s": (storm_end - start) * 1e-9,
        "bound_wall_s": (fill_end - fill_start) * 1e-9,
        "sent": [[k, None if math.isnan(v) else v, s, t - start, lead] for k, v, s, t, lead in sent],
    }))


def f64_bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def check(out):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    doc = json.loads((out / "sent.json").read_text())
    sent = [(k, float("nan") if v is None else v, s, t, lead) for k, v, s, t, lead in doc["sent"]]
    storm = [x for x in sent if x[0] == "storm"]
    bad = [x for x in sent if x[0] == "bad"]
    bound = [x for x in sent if x[0] == "bound"]

    with open(out / "storm.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        period_s = None
        for m in reader.iter_metadata():
            if m.name == "sheartwin":
                period_s = float(m.metadata["engine.period_s"])
        f.seek(0)
        logged, speeds, refusals, diagnostics, late_notes = [], {}, [], [], []
        # File order: the node writes a setpoint record as its simulation takes it.
        for schema, channel, message, ros in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic == "/sheartwin/setpoint/speed":
                st = ros.header.stamp
                logged.append((ros.twist.linear.x, st.sec * 1_000_000_000 + st.nanosec, message.log_time))
            elif channel.topic == "/sheartwin/trough/velocity":
                st = ros.header.stamp
                speeds[st.sec * 1_000_000_000 + st.nanosec] = ros.twist.linear.x
            elif channel.topic == "/rosout":
                if ros.msg.startswith("refused setpoint:"):
                    refusals.append(ros.msg)
                elif "further late setpoints" in ros.msg:
                    late_notes.append(ros.msg)
            elif channel.topic == "/diagnostics":
                diagnostics.append({kv.key: kv.value for kv in ros.status[0].values})
    assert period_s is not None and not math.isnan(period_s), "no period_s in the log's metadata"
    stats = {c.topic: summary.statistics.channel_message_counts.get(i, 0)
             for i, c in summary.channels.items()}

    # 1. Every setpoint sent is in the log once, in the order sent, with its stamp and value:
    # the log is matched against the sent sequence; what the node never got is a gap.
    def same(x, y):
        return x[2] == y[1] and (f64_bits(x[1]) == f64_bits(y[0]) or math.isnan(x[1]) and math.isnan(y[0]))

    matched, missing, j = [], [], 0  # matched: (sent index, logged index)
    for i, x in enumerate(sent):
        if j < len(logged) and same(x, logged[j]):
            matched.append((i, j))
            j += 1
        else:
            missing.append(i)
    unmatched_logged = len(logged) - j
    gaps = []
    for i in missing:
        if gaps and gaps[-1][1] == i - 1:
            gaps[-1][1] = i
        else:
            gaps.append([i, i])
    gaps = [{"first": a, "count": b - a + 1, "kind": sent[a][0], "sent_at_s": round(sent[a][3] * 1e-9, 4)}
            for a, b in gaps]

    # 2. Refusals: the bad ones and those beyond the bound, with their reasons.
    last = diagnostics[-1]
    bad_reasons = [r for r in refusals if "queue's bound" not in r]
    bound_reasons = [r for r in refusals if "queue's bound" in r]
    reasons_ok = all(BAD[i % len(BAD)][2] in r for i, r in enumerate(bad_reasons))

    # 3. Where each setpoint the node got is logged: an accepted one at the start of the block it
    # takes effect in (its stamp's first block at or after it, or for a late one the next block
    # after it came), a refused one at the sim time it was refused.
    def due(stamp_ns):
        return max(0, math.ceil(stamp_ns * 1e-9 / period_s - 1e-6))

    accepted = []  # (block it takes effect in, value), in arrival order
    at_stamp = late = before_stamp = off_block = 0
    bound_accepted = bound_refused = bad_logged = bad_late = 0
    late_at = []
    for i, j in matched:
        kind, value, stamp, t, _ = sent[i]
        log_ns = logged[j][2]
        if kind == "bad":
            bad_logged += 1
            # Refused after its stamp had passed: the node counts it late too (its log time is
            # the sim time it was refused, or the one before it, which was at its stamp).
            bad_late += stamp > 0 and log_ns > round(due(stamp) * period_s * 1e9)
            continue
        block = due(stamp)
        log_block = round(log_ns * 1e-9 / period_s)
        if abs(log_ns - round(log_block * period_s * 1e9)) > 1:
            off_block += 1  # not at a block start
        if kind == "bound":
            if log_block == block:
                bound_accepted += 1
            else:
                bound_refused += 1
            continue
        if log_block == block:
            at_stamp += 1
        elif log_block > block:
            late += 1
            late_at.append(t)
        else:
            before_stamp += 1
        accepted.append((log_block, value))
    late_per_second = {}
    for t in late_at:
        late_per_second[int(t * 1e-9)] = late_per_second.get(int(t * 1e-9), 0) + 1
    want_refused = bad_logged + bound_refused

    # 4. Each sample's trough speed (the mean of its blocks) against the speed rebuilt from
    # setpoints taking effect at their blocks, in arrival order within a block: (a) those the
    # log says the node took, where it says (the sent value; for all but the late ones, the
    # stamp's block); (b) every storm setpoint sent, at its stamp's block (what the sender asked).
    stamps = sorted(speeds)
    sample_ns = stamps[1] - stamps[0]
    blocks_per_sample = round(sample_ns * 1e-9 / period_s)
    asked = [(due(x[2]), x[1]) for x in storm]

    def rebuild(setpoints):
        setpoints = sorted(setpoints, key=lambda x: x[0])  # stable: arrival order within a block
        speed, j = SCENE_SPEED, 0
        worst, unequal, in_storm = 0.0, 0, 0
        first, last_block = setpoints[0][0], setpoints[-1][0]
        for stamp in stamps:
            end_block = round(stamp * 1e-9 / period_s)
            held = []
            for b in range(end_block - blocks_per_sample, end_block):
                while j < len(setpoints) and setpoints[j][0] <= b:
                    speed = setpoints[j][1]
                    j += 1
                held.append(speed)
            # As the twin's mean (MeterGeometry::sample): a speed held over the whole sample
            # exactly, else the sum in block order over the block count.
            total = 0.0
            for v in held:
                total += v
            rebuilt = held[0] if all(v == held[0] for v in held) else total / blocks_per_sample
            worst = max(worst, abs(rebuilt - speeds[stamp]))
            unequal += rebuilt != speeds[stamp]
            in_storm += first < end_block and end_block - blocks_per_sample <= last_block
        return worst, unequal, in_storm

    worst, unequal, in_storm = rebuild(accepted)
    worst_asked, unequal_asked, _ = rebuild(asked)

    # Rate and queue.
    times = [x[3] for x in storm]
    storm_s = (times[-1] - times[0]) * 1e-9 if len(times) > 1 else float("nan")
    per_second = {}
    for t in times:
        per_second[int((t - times[0]) * 1e-9)] = per_second.get(int((t - times[0]) * 1e-9), 0) + 1
    full = [per_second[s] for s in sorted(per_second)][:-1] or list(per_second.values())
    behind = [x[3] - k * 1_000_000_000 // RATE_HZ for k, x in enumerate(storm)]
    leads = [x[4] for x in storm]
    # Every setpoint waiting at sim time t has a stamp in (t, t + the largest lead over the
    # latest /clock]: the most stamps in any such window bounds the queue during the storm.
    max_lead = max(leads)
    s_sorted = sorted(x[2] for x in storm)
    most, lo = 0, 0
    for hi in range(len(s_sorted)):
        while s_sorted[hi] - s_sorted[lo] >= max_lead:
            lo += 1
        most = max(most, hi - lo + 1)

    report = {
        "seconds": doc["seconds"], "lead_ms": doc["lead_ns"] * 1e-6, "history": doc["history"],
        "stall_s": doc.get("stall_s", 0), "taskset": doc.get("taskset", ""),
        "sent": {"storm": len(storm), "bad": len(bad), "bound": len(bound), "all": len(sent)},
        "rate": {"storm_wall_s": round(doc["storm_wall_s"], 3),
                 "achieved_hz": round(len(storm) / storm_s, 1) if storm_s == storm_s else None,
                 "per_second_least": min(full), "per_second_most": max(full),
                 "behind_schedule_ms_max": round(max(behind) * 1e-6, 2),
                 "behind_schedule_ms_at_end": round(behind[-1] * 1e-6, 2),
                 "lead_over_clock_ms": {"least": round(min(leads) * 1e-6, 3),
                                        "median": round(sorted(leads)[len(leads) // 2] * 1e-6, 3),
                                        "most": round(max_lead * 1e-6, 3)},
                 "bound_phase_hz": round(len(bound) / doc["bound_wall_s"], 1)},
        "log": {"setpoint_records": len(logged), "setpoint_channel_count": stats.get("/sheartwin/setpoint/speed"),
                "matched_in_order": len(matched), "logged_but_not_sent": unmatched_logged,
                "never_reached_the_node": len(missing), "gaps": gaps[:20],
                "storm_at_their_stamps_block": at_stamp, "storm_late_at_next_block": late,
                "storm_before_their_stamp": before_stamp, "bad_late": bad_late, "not_at_a_block_start": off_block,
                "late_per_second_of_storm": [late_per_second.get(k, 0) for k in range(int(doc["seconds"]) + 1)],
                "late_notes": late_notes},
        "refusals": {"bad_sent": len(bad), "bad_logged": bad_logged, "bad_refused": len(bad_reasons),
                     "bound_accepted": bound_accepted, "bound_refused_in_log": bound_refused,
                     "bound_refused_rosout": len(bound_reasons), "rosout_all": len(refusals),
                     "reasons_match": reasons_ok, "examples": sorted(set(bad_reasons))[:7] + bound_reasons[:1]},
        "diagnostics": {"reports": len(diagnostics),
                        "received": int(last["received_setpoints"]), "late": int(last["late_setpoints"]),
                        "refused": int(last["refused_setpoints"]), "dropped_samples": int(last["dropped_samples"]),
                        "publish_failures": int(last["publish_failures"])},
        "speed": {"samples_compared": len(stamps), "samples_in_storm": in_storm,
                  "as_logged": {"not_bit_equal": unequal, "worst_abs_m_s": worst},
                  "as_sent_at_stamps": {"not_bit_equal": unequal_asked, "worst_abs_m_s": worst_asked},
                  "blocks_per_sample": blocks_per_sample, "period_s": period_s},
        "queue": {"max_pending_bound": MAX_PENDING, "storm_pending_at_most": most},
    }
    report["ok"] = {
        "every_sent_setpoint_logged_in_order": not missing and not unmatched_logged,
        "every_logged_setpoint_was_sent_in_order": not unmatched_logged,
        "bad_ones_refused_with_their_reason": bad_logged == len(bad_reasons) == len(bad) and reasons_ok,
        "bound_holds": bound_accepted == MAX_PENDING and bound_refused == len(bound_reasons) > 0,
        "diagnostics_received": report["diagnostics"]["received"] == len(logged),
        "diagnostics_refused": report["diagnostics"]["refused"] == len(refusals) == want_refused,
        "diagnostics_late": report["diagnostics"]["late"] == late + bad_late,
        "none_before_its_stamp_or_off_a_block": before_stamp == 0 and off_block == 0,
        "trough_speed_rebuilt_in_every_sample": worst <= 1e-12 * HIGH,
    }
    text = json.dumps(report, indent=1)
    (out / "storm.json").write_text(text)
    print(text)
    return 0 if all(report["ok"].values()) else 1


if __name__ == "__main__":
    if sys.argv[1] == "send":
        send(sys.argv[2], float(sys.argv[3]), Path(sys.argv[4]))
    else:
        sys.exit(check(Path(sys.argv[2])))
