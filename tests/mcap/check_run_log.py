"""The log of a `sheartwin run` that received setpoints from rclpy (tests/mcap/run_log.sh):
every DAQ channel, /clock, the setpoints as received (the refused one too, its reason in
/rosout), read with both independent Python readers and Foxglove's npm readers.
Usage: check_run_log.py FILE"""

import sys
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from foxglove_js import check_with_js

path = Path(sys.argv[1])
NS = "/sheartwin"
with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    summary = reader.get_summary()
    meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    msgs = [(c.topic, m.log_time, d) for _, c, m, d in reader.iter_decoded_messages()]
count = Counter(t for t, _, _ in msgs)
assert summary.statistics.message_count == len(msgs)
assert meta["sheartwin"]["pace"] == "fast" and meta["rosbag2"]["ROS_DISTRO"] == "kilted"
# `run` without --tier chooses with auto, and the log says what it chose and what it states.
run_meta = meta["sheartwin"]
assert run_meta["tier_asked"] == "auto", run_meta
assert run_meta["tier"] == run_meta["engine"] in ("reference", "live", "surrogate", "continuum"), run_meta
assert "tier_real_time_factor" in run_meta and "tier_stated_error" in run_meta, run_meta
assert count["/clock"] == 40, count
for t in ["trough/velocity", "lid/load_cell", "film/thickness", "bulk/solid_fraction"]:
    assert count[f"{NS}/{t}"] == 40, (t, count)
speeds = [d.twist.linear.x for t, _, d in msgs if t == f"{NS}/setpoint/speed"]
loads = [d.fluid_pressure for t, _, d in msgs if t == f"{NS}/setpoint/load"]
assert sorted(speeds) == [1.5, 50.0] and loads == [4000.0], (speeds, loads)
# A setpoint's log time is the sim time it takes effect at: its stamp.
effective = {(t.rsplit("/", 1)[1], lt) for t, lt, d in msgs if "setpoint" in t and (
    getattr(d, "fluid_pressure", None) == 4000.0 or getattr(getattr(d, "twist", None), "linear", None)
    and d.twist.linear.x == 1.5)}
assert effective == {("speed", 10_000_000), ("load", 20_000_000)}, effective
refusals = [d.msg for t, _, d in msgs if t == "/rosout" and "refused" in d.msg]
assert len(refusals) == 1 and "50" in refusals[0], refusals
# The accepted speed took effect at its stamp, 10 ms of sim time.
trough = {lt: d.twist.linear.x for t, lt, d in msgs if t == f"{NS}/trough/velocity"}
assert abs(trough[11_000_000] - 1.5) < 1e-9 and abs(trough[5_000_000] - 1.5) > 0.1, trough
last = {}
for t, lt, _ in msgs:
    assert lt >= last.get(t, 0), t
    last[t] = lt
with AnyReader([path]) as r:
    assert sum(1 for _ in r.messages()) == len(msgs)
# Diagnostics, /rosout and setpoints too, through Foxglove's npm readers.
print(check_with_js(path, path.parent))
print(f"run log: {len(msgs)} messages, setpoints {speeds} {loads}, refusal logged: ok")
