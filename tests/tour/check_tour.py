"""The tour's commands still run: every command in a fenced `sh` block of README.md and of the
book's pages (docs/src/*.md, in SUMMARY.md's order) runs against the built binary, in that
order in one scratch directory (the book goes on from the README's tour, as a reader does),
each with a time limit; it must exit 0.

    python3 check_tour.py SHEARTWIN_BINARY

Markers, words in a command's trailing comment:
- `long-running`: not run here (the main job, the whole suite, full traces and studies,
  commands that run until Ctrl-C, wait for a second terminal or are an interactive shell);
  `needs the network` likewise (installs; the test runs without a network);
- `with the node`: run while `sheartwin run` of the small scene is up in the background (an
  rclpy client of the live node), which stops before the next command without the marker;
- `exits N`: the command is meant to exit with status N (a failing verdict).

`cargo run --release --` and a leading `sheartwin` become the binary. The scratch directory
sees the repository's inputs (scenes, recordings, examples, studies, test data, venvs) through
links and keeps what the commands write (runs/, out/). Run only inside `unshare -n` with
loopback up (tests/run.sh): the DDS commands stay in a private network namespace.
"""

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SKIP = ("long-running", "needs the network")
WITH_NODE = "with the node"
EXITS = re.compile(r"\bexits (\d+)")
LIMIT_S = 120
# What the commands read, linked into each scratch directory.
INPUTS = ["scenes", "recordings", "examples", "studies", "bridge", "tests", ".venv-ros", ".venv-mcap"]


def pages():
    summary = (ROOT / "docs/src/SUMMARY.md").read_text()
    book = [ROOT / "docs/src" / p for p in re.findall(r"\]\(([^)]+\.md)\)", summary)]
    return [ROOT / "README.md"] + book


def commands(page):
    """The page's shell commands in order, continuation lines joined."""
    out = []
    for block in re.findall(r"^```sh\n(.*?)^```", page.read_text(), re.S | re.M):
        line = ""
        for raw in block.splitlines():
            if raw.rstrip().endswith("\\"):
                line += raw.rstrip()[:-1] + " "
                continue
            line += raw
            if line.strip() and not line.strip().startswith("#"):
                out.append(line.strip())
            line = ""
    return out


def comment(command):
    """The trailing comment: after the last ` #` (no command here has one inside quotes)."""
    return command.rsplit(" #", 1)[1] if " #" in command else ""


def as_run(command, binary):
    command = command.replace("cargo run --release --", binary)
    return re.sub(r"^sheartwin\b", binary, command)


def start_node(binary, scratch, env):
    log = open(scratch / "node.stderr", "w")
    node = subprocess.Popen([binary, "run", "--scene", "scenes/small.toml", "--no-log"],
                            cwd=scratch, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=log)
    time.sleep(1.0)
    return node


def stop(node):
    node.terminate()
    node.wait(timeout=10)


def main():
    binary = str(Path(sys.argv[1]).resolve())
    env = dict(os.environ, ROS_DOMAIN_ID="93", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    ran = skipped = 0
    failures = []
    with tempfile.TemporaryDirectory(prefix="sheartwin-tour-") as tmp:
        scratch = Path(tmp)
        for name in INPUTS:
            if (ROOT / name).exists():
                (scratch / name).symlink_to(ROOT / name)
        for page in pages():
            node = None
            for command in commands(page):
                where = f"{page.relative_to(ROOT)}: {command}"
                note = comment(command)
                if any(word in note for word in SKIP):
                    skipped += 1
                    continue
                expected = int(EXITS.search(note).group(1)) if EXITS.search(note) else 0
                if WITH_NODE in note and node is None:
                    node = start_node(binary, scratch, env)
                elif WITH_NODE not in note and node is not None:
                    # Gone before the next command, which may start a node of its own (hil).
                    stop(node)
                    node = None
                started = time.monotonic()
                try:
                    done = subprocess.run(["bash", "-c", as_run(command, binary)], cwd=scratch,
                                          env=env, stdin=subprocess.DEVNULL, capture_output=True,
                                          text=True, timeout=LIMIT_S)
                    wall_s = time.monotonic() - started
                    ok = done.returncode == expected
                    if not ok:
                        failures.append(f"{where}\n  exit {done.returncode}, expected {expected}: {done.stderr.strip()[-600:]}")
                    print(f"{'ok  ' if ok else 'FAIL'} {wall_s:6.1f} s  {where}", flush=True)
                except subprocess.TimeoutExpired:
                    failures.append(f"{where}\n  still running after {LIMIT_S} s")
                    print(f"FAIL {LIMIT_S:6.1f} s  {where} (time limit)", flush=True)
                ran += 1
            if node is not None:
                stop(node)
    for f in failures:
        print(f"tour: {f}", file=sys.stderr)
    print(f"tour: {ran - len(failures)} passed, {len(failures)} failed, {skipped} skipped")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
