"""sheartwin's MCAP logs opened with independent readers from PyPI: Foxglove's `mcap` with
`mcap-ros2-support` (decodes from the schemas in the file) and `rosbags` (AnyReader on the bare
.mcap, the way rosbag2 lays bags out), and from npm: Foxglove's TypeScript readers
(tests/mcap/js, `npm ci` first). Usage: check_logs.py SHEARTWIN_BINARY SCRATCH_DIR

Checks: every message decodes to what the twin reported (its samples, written as a JSON
sidecar by `sheartwin record`), summary, statistics, chunk indexes, QoS and metadata; the npm
readers decode the same values; the pandas example (examples/mcap) loads the same values and
draws its PNG; the golden file opens; a run killed with SIGKILL is recovered and read; export
writes the CSVs; bad input gives a clear error and never a panic; the imported traces in
recordings/ decode with both readers and hold their CSVs' values.
"""

import csv
import importlib.util
import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from foxglove_js import check_with_js

BIN = sys.argv[1]
SCRATCH = Path(sys.argv[2])
SCRATCH.mkdir(parents=True, exist_ok=True)
ROOT = Path(__file__).resolve().parents[2]
SCENE = str(ROOT / "scenes" / "small.toml")
sys.path.insert(0, str(ROOT / "tests"))
from channel_list import NS, TYPES  # noqa: E402

ALL_TOPICS = list(TYPES)
TRACE_COLUMNS = ["time_s", "trough_speed_m_s", "load_setpoint_pa", "film_thickness_m",
                 "lid_normal_force_n", "lid_shear_force_n", "bottom_normal_force_n",
                 "bottom_shear_force_n", "frictional_torque_n_m", "supporting_load_n"]
passed = []


def check(name):
    def wrap(f):
        f()
        passed.append(name)
        print(f"ok: {name}", flush=True)
        return f
    return wrap


def sheartwin(*args, ok=True):
    r = subprocess.run([BIN, *args], capture_output=True, text=True, timeout=300)
    assert "panicked" not in r.stderr, r.stderr
    if ok:
        assert r.returncode == 0, f"{args}: {r.stderr}"
    return r


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def expected(topic, s, mean_radius_m):
    """The fields the channel table says each message carries, from the twin's sample."""
    t = topic.removeprefix(NS + "/")
    b, top = s["bottom"], s["top"]
    return {
        "trough/velocity": {"twist.linear.x": s["trough_speed_m_s"],
                            "twist.angular.z": s["trough_speed_m_s"] / mean_radius_m},
        "film/thickness": {"range": f32(s["film_thickness_m"])},
        "lid/load_cell": {"wrench.force.z": s["supporting_load_n"],
                          "wrench.torque.z": s["frictional_torque_n_m"]},
        "bottom/normal_stress": {"fluid_pressure": b["normal_pa"],
                                 "variance": b["normal_sd_pa"] * b["normal_sd_pa"]},
        "bottom/shear_stress": {"fluid_pressure": b["shear_pa"],
                                "variance": b["shear_sd_pa"] * b["shear_sd_pa"]},
        "lid/normal_stress": {"fluid_pressure": top["normal_pa"],
                              "variance": top["normal_sd_pa"] * top["normal_sd_pa"]},
        "lid/shear_stress": {"fluid_pressure": top["shear_pa"],
                             "variance": top["shear_sd_pa"] * top["shear_sd_pa"]},
        "section/lid_force": {"wrench.force.x": s["lid_shear_force_n"],
                              "wrench.force.z": s["lid_normal_force_n"]},
        "section/bottom_force": {"wrench.force.x": -s["bottom_shear_force_n"],
                                 "wrench.force.z": -s["bottom_normal_force_n"]},
        "bulk/solid_fraction": {"relative_humidity": s["solid_fraction"]},
        "bulk/granular_temperature": {"temperature": s["granular_temperature_m2_s2"]},
    }.get(t, {})


def field(msg, dotted):
    for part in dotted.split("."):
        msg = getattr(msg, part)
    return msg


def stamp_ns(s):
    # Rust's (time_s * 1e9).round(): the same double product, rounded half away from zero.
    x = s["time_s"] * 1e9
    return int(x + 0.5) if x >= 0 else 0


def read_mcap(path):
    """(header, summary, metadata, [(topic, schema name, log, publish, decoded)])"""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        msgs = [(c.topic, s.name, m.log_time, m.publish_time, d)
                for s, c, m, d in reader.iter_decoded_messages(log_time_order=False)]
    return header, summary, metadata, msgs


def read_rosbags(path):
    with AnyReader([Path(path)]) as reader:
        conns = {c.topic: c for c in reader.connections}
        msgs = [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages()]
    return conns, msgs


def compare_with_samples(msgs, samples, mean_radius_m, exact=True):
    by_time = {stamp_ns(s): s for s in samples}
    n = 0
    last = {}
    for topic, _, log_time, *_rest in msgs:
        assert log_time >= last.get(topic, 0), f"{topic}: log_time went back"
        last[topic] = log_time
    for topic, _, log_time, _, m in msgs:
        s = by_time.get(log_time)
        if s is None:
            assert not exact, f"{topic}: no sample at {log_time} ns"
            continue
        if topic == "/clock":
            assert m.clock.sec * 10**9 + m.clock.nanosec == log_time
        else:
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == log_time, topic
        for name, value in expected(topic, s, mean_radius_m).items():
            got = field(m, name)
            assert got == value, f"{topic} {name}: {got!r} != {value!r} at {log_time} ns"
        n += 1
    return n


def mean_radius(meta):
    import tomllib
    return tomllib.loads(meta["sheartwin"]["scene_toml"])["cell"]["mean_radius_m"]


RUN = SCRATCH / "run.mcap"
SIDE = SCRATCH / "samples.json"
sheartwin("record", "--scene", SCENE, "--sim-time", "0.02", "--mcap", str(RUN),
          "--samples-json", str(SIDE))
SAMPLES = json.loads(SIDE.read_text())
assert len(SAMPLES) == 20, len(SAMPLES)


@check("mcap reader: header, summary, statistics, indexes, schemas, channel metadata")
def _():
    header, summary, meta, msgs = read_mcap(RUN)
    assert header.profile == "ros2"
    st = summary.statistics
    assert st.message_count == len(msgs) == 12 * len(SAMPLES)
    # The run's record, rosbag2's, and the solver's convergence at the end of a particle run.
    assert st.channel_count == len(ALL_TOPICS) and st.metadata_count == 3
    assert st.message_start_time == stamp_ns(SAMPLES[0])
    assert st.message_end_time == stamp_ns(SAMPLES[-1])
    assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
    # Every channel with messages is indexed (the first chunk holds only schemas and channels).
    indexed = {i for c in summary.chunk_indexes for i in c.message_index_offsets}
    assert {summary.channels[i].topic for i in indexed} == {t for t, *_ in msgs}
    assert sorted(c.topic for c in summary.channels.values()) == sorted(ALL_TOPICS)
    for c in summary.channels.values():
        s = summary.schemas[c.schema_id]
        assert s.encoding == "ros2msg" and "/msg/" in s.name and c.message_encoding == "cdr"
        assert c.metadata["topic_type_hash"].startswith("RIHS01_")
        assert "- history: 1\n" in c.metadata["offered_qos_profiles"]
    m = meta["sheartwin"]
    assert m["seed"] == "3" and m["scene_name"] == "small" and m["pace"] == "fast"
    assert m["version"] and m["host"] and m["start_time_utc"].endswith("Z")
    assert int(m["start_time_unix_ns"]) > 1.7e18
    assert meta["rosbag2"] == {"ROS_DISTRO": "kilted"}
    solver = meta["sheartwin_solver"]
    assert int(solver["solver.steps"]) > 0
    assert 0.0 <= float(solver["solver.at_sweep_cap_fraction"]) <= 1.0
    # publish_time is the wall clock: after the start, in order.
    pubs = [p for *_, p, _ in msgs]
    assert pubs == sorted(pubs) and pubs[0] >= int(m["start_time_unix_ns"])


@check("mcap reader: every message decodes to the twin's sample values, bit for bit")
def _():
    _, _, meta, msgs = read_mcap(RUN)
    n = compare_with_samples(msgs, SAMPLES, mean_radius(meta))
    assert n == 12 * len(SAMPLES)


@check("rosbags AnyReader on the bare .mcap: types, QoS, same values")
def _():
    conns, msgs = read_rosbags(RUN)
    assert sorted(conns) == sorted(ALL_TOPICS)
    assert conns[f"{NS}/lid/load_cell"].msgtype == "geometry_msgs/msg/WrenchStamped"
    assert conns["/clock"].msgtype == "rosgraph_msgs/msg/Clock"
    qos = conns[f"{NS}/lid/load_cell"].ext.offered_qos_profiles[0]
    assert (qos.history.name, qos.depth, qos.reliability.name, qos.durability.name) == (
        "KEEP_LAST", 100, "RELIABLE", "VOLATILE"), qos
    assert conns["/rosout"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    _, _, meta, mmsgs = read_mcap(RUN)
    assert [(t, ty, lt) for t, ty, lt, _ in msgs] == [(t, s, lt) for t, s, lt, _, _ in mmsgs]
    n = compare_with_samples([(t, ty, lt, 0, m) for t, ty, lt, m in msgs], SAMPLES,
                             mean_radius(meta))
    assert n == len(mmsgs)


@check("golden file opens with both readers")
def _():
    golden = ROOT / "bridge" / "tests" / "data" / "small.mcap"
    _, summary, meta, msgs = read_mcap(golden)
    assert meta["sheartwin"]["version"] == "reproducible"
    assert all(lt == pt for _, _, lt, pt, _ in msgs)
    # The golden file is made from fixed samples: exactly their values.
    fixed = json.loads((ROOT / "bridge" / "tests" / "data" / "small.samples.json").read_text())
    assert compare_with_samples(msgs, fixed, mean_radius(meta)) == len(msgs) == 12 * len(fixed)
    conns, rmsgs = read_rosbags(golden)
    assert len(rmsgs) == len(msgs) == summary.statistics.message_count


@check("Foxglove's npm readers (@mcap/core, @foxglove/rosmsg, rosmsg2-serialization): same values")
def _():
    for log in [RUN, ROOT / "bridge" / "tests" / "data" / "small.mcap"]:
        print(check_with_js(log, SCRATCH))


@check("pandas example: rosbags-dataframe gives the twin's load and torque, the PNG is drawn")
def _():
    example = ROOT / "examples" / "mcap" / "load_torque_pandas.py"
    spec = importlib.util.spec_from_file_location("load_torque_pandas", example)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    df = module.load_cell_frame(RUN)
    # rosbags-dataframe's index: log time as datetimes (sim time 0 at the Unix epoch).
    assert list(df.index.asi8) == [stamp_ns(s) for s in SAMPLES]
    assert list(df["sim_time_s"]) == [stamp_ns(s) / 1e9 for s in SAMPLES]
    assert list(df["load_n"]) == [s["supporting_load_n"] for s in SAMPLES]
    assert list(df["torque_n_m"]) == [s["frictional_torque_n_m"] for s in SAMPLES]
    png = SCRATCH / "load_torque.png"
    r = subprocess.run([sys.executable, str(example), str(RUN), "--out", str(png)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    data = png.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000, len(data)


@check("export: one CSV per channel with SI column names; --wide with the traces' columns")
def _():
    out = SCRATCH / "csv"
    sheartwin("export", str(RUN), "--csv", str(out))
    with open(out / "sheartwin__lid__load_cell.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["log_time_s", "stamp_s", "supporting_load_n", "frictional_torque_n_m"]
    assert [float(r["supporting_load_n"]) for r in rows] == [s["supporting_load_n"] for s in SAMPLES]
    assert len(list(out.glob("*.csv"))) == 12
    sheartwin("export", str(RUN), "--csv", str(out), "--wide")
    with open(out / "wide.csv") as f:
        wide = list(csv.DictReader(f))
    traces = sorted((Path("/work/shared/traces")).glob("*.csv"))
    columns = TRACE_COLUMNS
    if traces:
        with open(traces[0]) as f:
            columns = next(csv.reader(f))
    assert list(wide[0]) == columns
    for r, s in zip(wide, SAMPLES, strict=True):
        assert float(r["time_s"]) == stamp_ns(s) / 1e9
        for c in columns[1:]:
            want = f32(s[c]) if c == "film_thickness_m" else s[c]
            assert float(r[c]) == want, (c, r[c], want)


@check("SIGKILL mid-run: completed chunks recovered, read by both readers, values right")
def _():
    cut = SCRATCH / "killed.mcap"
    p = subprocess.Popen([BIN, "record", "--scene", SCENE, "--sim-time", "1000", "--mcap",
                          str(cut)], stderr=subprocess.DEVNULL)
    time.sleep(3.5)  # chunks close at least every second of wall time
    p.send_signal(signal.SIGKILL)
    p.wait()
    r = sheartwin("export", str(cut), "--csv", str(SCRATCH / "cut_csv"), ok=False)
    assert r.returncode == 2 and "truncated" in r.stderr and "recover" in r.stderr, r.stderr
    fixed = SCRATCH / "recovered.mcap"
    r = sheartwin("recover", str(cut), "--out", str(fixed))
    assert "recovered" in r.stderr
    _, summary, meta, msgs = read_mcap(fixed)
    assert meta["sheartwin"]["seed"] == "3" and meta["rosbag2"]["ROS_DISTRO"] == "kilted"
    clocks = [lt for t, _, lt, _, _ in msgs if t == "/clock"]
    # At least two chunks' worth; /clock every 1 ms of sim time from the start, no gap.
    assert len(clocks) >= 2, len(clocks)
    assert clocks == [1_000_000 * (k + 1) for k in range(len(clocks))]
    assert summary.statistics.message_count == len(msgs)
    compare_with_samples(msgs, SAMPLES, mean_radius(meta), exact=False)
    _, rmsgs = read_rosbags(fixed)
    assert len(rmsgs) == len(msgs)


@check("SIGTERM and SIGINT mid-run: record ends its log complete, read by both readers")
def _():
    for sig in [signal.SIGTERM, signal.SIGINT]:
        stopped = SCRATCH / f"stopped_{sig.name}.mcap"
        samples = SCRATCH / f"stopped_{sig.name}.json"
        p = subprocess.Popen([BIN, "record", "--scene", SCENE, "--sim-time", "1000", "--mcap",
                              str(stopped), "--samples-json", str(samples)],
                             stderr=subprocess.PIPE, text=True)
        time.sleep(1.5)
        p.send_signal(sig)
        _, err = p.communicate(timeout=10)
        assert p.returncode == 128 + sig.value and f"interrupted by {sig.name}" in err, err
        _, summary, meta, msgs = read_mcap(stopped)
        assert summary is not None and summary.statistics.message_count == len(msgs)
        assert meta["sheartwin"]["seed"] == "3"
        ran = json.loads(samples.read_text())
        assert ran, err
        compare_with_samples(msgs, ran, mean_radius(meta))
        _, rmsgs = read_rosbags(stopped)
        assert len(rmsgs) == len(msgs)


@check("bad input to recover and export: a clear error, exit status 2, no panic")
def _():
    empty = SCRATCH / "empty.mcap"
    empty.write_bytes(b"")
    text = SCRATCH / "text.mcap"
    text.write_text("time_s,load\n0,1\n")
    half = SCRATCH / "half.mcap"
    half.write_bytes(RUN.read_bytes()[:50])
    for path, says in [(empty, "empty file"), (text, "not an MCAP file"),
                       (SCRATCH / "missing.mcap", "No such file"), (half, "truncated")]:
        r = sheartwin("export", str(path), "--csv", str(SCRATCH / "bad"), ok=False)
        assert r.returncode == 2 and says in r.stderr and "error:" in r.stderr, r.stderr
        if path != half:
            r = sheartwin("recover", str(path), "--out", str(SCRATCH / "bad.mcap"), ok=False)
            assert r.returncode == 2 and says in r.stderr, r.stderr
    # Cut inside its schemas: nothing to keep, and recover says so without failing.
    r = sheartwin("recover", str(half), "--out", str(SCRATCH / "half_fixed.mcap"))
    assert "recovered 0 messages" in r.stderr, r.stderr

@check("recordings: both readers decode every message of the imported traces, CSV values")
def _():
    area = 0.030 * 0.019
    for name in ["traceA_speed_steps", "traceB_load_steps"]:
        trace = ROOT / "recordings" / f"{name}.mcap"
        _, summary, meta, msgs = read_mcap(trace)
        assert meta["trace"]["source"] == f"{name}.csv" and meta["rosbag2"]["ROS_DISTRO"] == "kilted"
        _, rmsgs = read_rosbags(trace)
        assert len(rmsgs) == len(msgs) == summary.statistics.message_count
        with open(ROOT / "recordings" / f"{name}.csv") as f:
            rows = {round(float(r["time_s"]) * 1e9): {k: float(v) for k, v in r.items()}
                    for r in csv.DictReader(f)}
        assert int(meta["trace"]["rows"]) == len(rows)
        want = {
            "trough/velocity": lambda r: {"twist.linear.x": r["trough_speed_m_s"]},
            "film/thickness": lambda r: {"range": f32(r["film_thickness_m"])},
            "lid/load_cell": lambda r: {"wrench.force.z": r["supporting_load_n"],
                                        "wrench.torque.z": r["frictional_torque_n_m"]},
            "section/lid_force": lambda r: {"wrench.force.x": r["lid_shear_force_n"],
                                            "wrench.force.z": r["lid_normal_force_n"]},
            "section/bottom_force": lambda r: {"wrench.force.x": -r["bottom_shear_force_n"],
                                               "wrench.force.z": -r["bottom_normal_force_n"]},
            "lid/normal_stress": lambda r: {"fluid_pressure": r["lid_normal_force_n"] / area},
            "bottom/shear_stress": lambda r: {"fluid_pressure": r["bottom_shear_force_n"] / area},
        }
        checked = 0
        for topic, _, log_time, publish_time, m in msgs:
            assert publish_time == log_time, topic
            if topic.endswith("/setpoint/speed") or topic.endswith("/setpoint/load"):
                assert log_time not in rows, f"{topic}: a setpoint at a row time"
                continue
            row = rows[log_time]
            for field_name, value in want.get(topic.removeprefix(NS + "/"), lambda r: {})(row).items():
                assert field(m, field_name) == value, (name, topic, field_name, log_time)
                checked += 1
        assert checked == 10 * len(rows), checked


print(f"mcap logs: {len(passed)} passed, 0 failed")
