"""Thread scaling of the particle tier, two builds side by side (issue 11, item 5): each build's
`sheartwin simulate` on the paper scene from the pre-sheared bed, on 1 and 2 threads
(RAYON_NUM_THREADS), the builds and thread counts alternating, ROUNDS rounds. Reports, per build
and thread count, the median wall time and particle-steps per second of the run and of each
stage of the step (the summary's `stage_times`), and checks that every run gave the same
numbers (the summaries without their timings), bit for bit.

    python3 benches/scaling/threads.py BEFORE_BIN AFTER_BIN [ROUNDS] [SIM_TIME_S] [KEY=VALUE ...]

Defaults: 5 rounds of 0.002 s (4000 steps of 0.5 us); KEY=VALUE: scene overrides for both
builds (`--set`), e.g. time.step_s=5e-6. Run it on a quiet machine: a second
process on one of the two cores halves what the second thread can give.
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BINS = {"before": sys.argv[1], "after": sys.argv[2]}
ROUNDS = int(sys.argv[3]) if len(sys.argv) > 3 else 5
SIM_TIME_S = sys.argv[4] if len(sys.argv) > 4 else "0.002"
SETS = [a for kv in sys.argv[5:] for a in ("--set", kv)]
TIMING_KEYS = {"wall_time_s", "particle_steps_per_s", "real_time_factor", "stage_times", "threads"}


def run(binary, threads, out):
    subprocess.run([binary, "simulate", "--scene", str(ROOT / "scenes/paper.toml"),
                    "--load-state", str(ROOT / "docs/paper_step2us_presheared_0.25s.json"),
                    "--set", "measure.warmup_s=0", *SETS, "--sim-time", SIM_TIME_S, "--json", str(out)],
                   env=dict(os.environ, RAYON_NUM_THREADS=str(threads)), check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return json.loads(out.read_text())


def seconds(d):
    return d["secs"] + d["nanos"] * 1e-9


results = {}
physics = {}
with tempfile.TemporaryDirectory() as tmp:
    for _ in range(ROUNDS):
        for name, binary in BINS.items():
            for threads in (1, 2):
                s = run(binary, threads, Path(tmp) / "run.json")
                results.setdefault((name, threads), []).append(s)
                physics[(name, threads)] = json.dumps({k: v for k, v in s.items() if k not in TIMING_KEYS},
                                                      sort_keys=True)
report = {"load_average_after": os.getloadavg(), "rounds": ROUNDS, "sim_time_s": float(SIM_TIME_S),
          "sets": sys.argv[5:],
          "same_numbers_everywhere": len(set(physics.values())) == 1, "runs": {}}
for (name, threads), runs in results.items():
    steps = runs[0]["stage_times"]["steps"]
    stages = {k: statistics.median(seconds(r["stage_times"][k]) for r in runs) / steps * 1e6
              for k in runs[0]["stage_times"] if k != "steps"}
    report["runs"][f"{name} {threads} thread(s)"] = {
        "wall_s": statistics.median(r["wall_time_s"] for r in runs),
        "particle_steps_per_s": statistics.median(r["particle_steps_per_s"] for r in runs),
        "us_per_step": {k: round(v, 1) for k, v in stages.items()},
    }
for name in BINS:
    one, two = (report["runs"][f"{name} {t} thread(s)"]["particle_steps_per_s"] for t in (1, 2))
    report[f"{name}: 2 threads / 1"] = round(two / one, 3)
print(json.dumps(report, indent=1))
