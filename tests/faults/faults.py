"""Faults an unattended twin meets (issue 16): SIGKILL at seeded moments of `record` and of
`run`, and a disk that fills while logging. Usage: faults.py SHEARTWIN_BINARY SCRATCH_DIR, as
root inside a private network namespace (`run` starts DDS), with `.venv-mcap`'s Python (the
readers). tests/run.sh runs it; SHEARTWIN_FAULT_TRIALS=N runs N kill trials of each command
instead of 5.

- SIGKILL, 5 trials of each command at moments drawn from random.Random(16): 2 in start-up (50
  to 600 ms after the start, while the bed is packed and the log is made) and 3 while it steps
  (0.3 to 3 s after its log appeared). Each: `recover` either refuses a file that holds no
  header yet (nothing was logged, nothing lost) or writes a log that `export`, Foxglove's
  `mcap` reader and `rosbags` open whole; its `/clock` runs from the first period without a
  gap; and, killed while stepping, it lacks at most the last chunk interval: the last message
  it holds was written (publish time, wall clock) at most LOSS_BOUND_S before the kill (or,
  holding none, the kill came at most that long after the log appeared).
- Disk full: the log on a 1 MiB tmpfs mounted in a private mount namespace (`unshare -m`). The
  command stops within 30 s with exit status 1, an error naming the file and `No space left on
  device`, no panic; `recover` gives a log the readers open, with the messages of every chunk
  completed before the disk filled.
"""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

BIN = sys.argv[1]
SCRATCH = Path(sys.argv[2])
SCRATCH.mkdir(parents=True, exist_ok=True)
ROOT = Path(__file__).resolve().parents[2]
SCENE = str(ROOT / "scenes" / "small.toml")
TRIALS = int(os.environ.get("SHEARTWIN_FAULT_TRIALS", "5"))
# The writer closes a chunk when it is a second old (mcap_log::CHUNK_MAX_AGE), checked at every
# sample; half a second more for a sample in flight and the kill's own latency.
LOSS_BOUND_S = 1.5
ENV = dict(os.environ, ROS_DOMAIN_ID="71", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
COMMANDS = {
    # Offline, the reference tier (about 5 samples a second here).
    "record": ["record", "--scene", SCENE, "--sim-time", "1000"],
    # The node, on the surrogate tier paced to wall time (1000 samples a second).
    "run": ["run", "--scene", SCENE, "--tier", "surrogate"],
}
passed = []
lost = []


def sheartwin(*args, ok=True):
    r = subprocess.run([BIN, *args], capture_output=True, text=True, timeout=120, env=ENV)
    assert "panicked" not in r.stderr, r.stderr
    if ok:
        assert r.returncode == 0, f"{args}: {r.stderr}"
    return r


def read_whole(path):
    """Every message with both readers; (publish times, /clock log times)."""
    publish, clocks = [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for _, channel, message, _ in reader.iter_decoded_messages():
            publish.append(message.publish_time)
            if channel.topic == "/clock":
                clocks.append(message.log_time)
    assert summary.statistics.message_count == len(publish)
    with AnyReader([Path(path)]) as r:
        count = sum(1 for c, _, raw in r.messages() if r.deserialize(raw, c.msgtype) is not None)
    assert count == len(publish), (count, len(publish))
    return publish, clocks


def recovered_and_read(cut, name):
    """Recovers `cut`; None when it held nothing to recover, else what the readers read."""
    fixed = SCRATCH / f"{name}.recovered.mcap"
    r = sheartwin("recover", str(cut), "--out", str(fixed), ok=False)
    if r.returncode != 0:
        # Killed before the header reached the disk: a clear refusal, nothing was logged.
        assert r.returncode == 2 and str(cut) in r.stderr, r.stderr
        assert cut.stat().st_size < 4096, (cut.stat().st_size, r.stderr)
        return None
    sheartwin("export", str(fixed), "--csv", str(SCRATCH / f"{name}_csv"))
    publish, clocks = read_whole(fixed)
    # Every period from the first, no gap: nothing lost but the end.
    assert clocks == [1_000_000 * (k + 1) for k in range(len(clocks))], name
    return publish


def check(name):
    def wrap(f):
        f()
        passed.append(name)
        print(f"ok: {name}", flush=True)
        return f
    return wrap


def kill_trials(command):
    rng = random.Random(16)
    for trial in range(TRIALS):
        cut = SCRATCH / f"{command}_killed_{trial}.mcap"
        startup = trial < 2
        delay = rng.uniform(0.05, 0.6) if startup else rng.uniform(0.3, 3.0)
        p = subprocess.Popen([BIN, *COMMANDS[command], "--mcap", str(cut)], env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if not startup:
            limit = time.monotonic() + 60
            while not cut.exists():
                assert p.poll() is None and time.monotonic() < limit, f"{command}: no log"
                time.sleep(0.01)
        time.sleep(delay)
        killed_ns = time.time_ns()
        p.send_signal(signal.SIGKILL)
        p.wait()
        if not cut.exists():
            assert startup, f"{command} trial {trial}: the log vanished"
            print(f"  {command} trial {trial}: killed {delay:.3f} s after the start, before its log existed")
            continue
        publish = recovered_and_read(cut, f"{command}_{trial}")
        if publish is None:
            print(f"  {command} trial {trial}: killed {delay:.3f} s in, before its header was written")
            continue
        # No message yet: no chunk had closed since the log appeared, which is the loss then.
        loss_s = (killed_ns - max(publish)) / 1e9 if publish else delay
        when = "after the start" if startup else "after its log appeared"
        last = f"the last written {loss_s:.3f} s before the kill" if publish else "no chunk closed yet"
        print(f"  {command} trial {trial}: killed {delay:.3f} s {when}; {len(publish)} messages "
              f"recovered, {last}")
        if not startup:
            lost.append(loss_s)
            assert loss_s <= LOSS_BOUND_S, (command, trial, loss_s)


@check(f"SIGKILL at {TRIALS} seeded moments of record: recover gives a whole log, losing at most the last chunk interval")
def _():
    kill_trials("record")


@check(f"SIGKILL at {TRIALS} seeded moments of run: recover gives a whole log, losing at most the last chunk interval")
def _():
    kill_trials("run")


def disk_full(command, extra):
    """`command` logging to a 1 MiB tmpfs of its own mount namespace."""
    mnt = SCRATCH / f"{command}_tmpfs"
    mnt.mkdir(exist_ok=True)
    log = mnt / "full.mcap"
    kept = SCRATCH / f"{command}_full.mcap"
    err = SCRATCH / f"{command}_full.stderr"
    # The cut log is copied out before the namespace, and its tmpfs, go.
    script = (f"mount -t tmpfs -o size=1m tmpfs '{mnt}' && "
              f"timeout 30 '{BIN}' {' '.join(COMMANDS[command] + extra)} --mcap '{log}' 2>'{err}'; "
              f"status=$?; cp '{log}' '{kept}'; exit $status")
    started = time.monotonic()
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], env=ENV, timeout=60)
    took = time.monotonic() - started
    text = err.read_text()
    assert r.returncode == 1, (r.returncode, text)
    assert "panicked" not in text, text
    assert f"{log}: writing the MCAP log failed" in text and "No space left on device" in text, text
    publish = recovered_and_read(kept, f"{command}_full")
    assert publish and len(publish) > 1000, len(publish or [])
    print(f"  {command}: stopped {took:.1f} s after the start, exit 1: "
          f"{text.strip().splitlines()[-1]}; {len(publish)} messages recovered")


@check("disk full while record logs: exit 1 naming the file, no panic, the log up to there recovered")
def _():
    # The surrogate tier offline: the 1 MiB fill in a fraction of a second.
    disk_full("record", ["--tier", "surrogate"])


@check("disk full while run logs: exit 1 naming the file, no panic, the log up to there recovered")
def _():
    disk_full("run", [])


print(f"  loss while stepping: at most {max(lost):.3f} s of {len(lost)} trials (bound {LOSS_BOUND_S} s)")
print(f"faults: {len(passed)} passed, 0 failed")
