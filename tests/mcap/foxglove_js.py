"""The Python readers' view of a log, handed to Foxglove's npm readers (tests/mcap/js) to
compare: every message as decoded by mcap + mcap-ros2-support, in file order, as JSON."""

import json
import math
import subprocess
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

JS = Path(__file__).resolve().parent / "js"


def plain(value):
    if hasattr(value, "__slots__"):
        return {k: plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{value}: JSON has no non-finite numbers")
    return value


def check_with_js(log, scratch):
    """Writes what the Python readers decode from `log` and has check_log.mjs compare."""
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        metadata = sorted(m.name for m in reader.iter_metadata())
        messages = [[c.topic, s.name, m.log_time, plain(d)]
                    for s, c, m, d in reader.iter_decoded_messages(log_time_order=False)]
    expected = Path(scratch) / f"{Path(log).stem}.expected.json"
    expected.write_text(json.dumps({
        "path": str(Path(log).resolve()),
        "message_count": summary.statistics.message_count,
        "channel_count": summary.statistics.channel_count,
        "metadata": metadata,
        "messages": messages,
    }))
    r = subprocess.run(["node", str(JS / "check_log.mjs"), str(expected)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr + r.stdout
    return r.stdout.strip()
