"""What the solver settings do to the paper scene under load control (issue 11, item 4): the
paper scene from the pre-sheared bed in `docs/`, one run per setting, each channel's mean and
its autocorrelation-corrected standard error, and the deviation from the finest, converged
run (0.5 us, chained impacts, a converged solve), with its combined error.

    python3 benches/scaling/solver_settings.py --out DIR [--twin BIN] [--speed 2.0]
                                               [--warmup 0.03] [--sim-time 0.13] [--jobs 1]

Runs are cached in DIR (one JSON summary per setting; delete one to rerun it); the table goes
to DIR/solver_settings.json and to stdout (Markdown). One thread per run, `--jobs` runs at a
time: about 20 CPU-minutes at 2 m/s on the 2-core machine the docs name.
"""

import argparse
import concurrent.futures
import json
import math
import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
STATE = ROOT / "docs" / "paper_step2us_presheared_0.25s.json"
CONVERGED = ["contact.solver_iterations=512", "contact.restitution_rounds=4",
             "contact.solver_tolerance=2e-4"]
# name: (step, further scene overrides); the first is the reference.
SETTINGS = {
    "d05_chained": (5e-7, CONVERGED),
    "d05_default": (5e-7, []),
    "d2_default": (2e-6, []),
    "d2_chained": (2e-6, CONVERGED),
    "d5_chained": (5e-6, CONVERGED),
}
REFERENCE = next(iter(SETTINGS))
CHANNELS = [("normal_stress_pa", w) for w in ("bottom", "top", "inner", "outer")] + \
           [("shear_stress_pa", w) for w in ("bottom", "top", "inner", "outer")] + \
           [("film_thickness_m", None)]


def run(a, name, step, sets):
    path = Path(a.out) / f"{name}.json"
    if not path.exists():
        args = [a.twin, "simulate", "--load-state", str(STATE), "--sim-time", str(a.sim_time),
                "--json", str(path), "--set", f"time.step_s={step}",
                "--set", f"measure.warmup_s={a.warmup}", "--set", f"drive.speed_m_s={a.speed}"]
        for kv in sets:
            args += ["--set", kv]
        subprocess.run(args, check=True, env={**os.environ, "RAYON_NUM_THREADS": "1"},
                       stdout=subprocess.DEVNULL)
    return json.loads(path.read_text())


def channel(summary, key, wall):
    s = summary[key] if wall is None else summary[key][wall]
    return s["mean"], s["sem"]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--twin", default=str(ROOT / "target" / "release" / "sheartwin"))
    p.add_argument("--speed", type=float, default=2.0)
    p.add_argument("--warmup", type=float, default=0.03)
    p.add_argument("--sim-time", type=float, default=0.13)
    p.add_argument("--jobs", type=int, default=1)
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    with concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
        done = pool.map(lambda item: run(a, item[0], *item[1]), SETTINGS.items())
        runs = dict(zip(SETTINGS, done))
    ref = runs[REFERENCE]
    rows = []
    for name, (step, sets) in SETTINGS.items():
        s = runs[name]
        row = {"setting": name, "step_s": step, "set": sets,
               "wall_s_per_sim_s": 1.0 / s["real_time_factor"],
               "mean_sweeps": s["solver"]["mean_sweeps"],
               "unconverged_fraction": s["solver"]["unconverged_fraction"], "channels": {}}
        for key, wall in CHANNELS:
            m, e = channel(s, key, wall)
            rm, re = channel(ref, key, wall)
            row["channels"][f"{key}:{wall}" if wall else key] = {
                "mean": m, "sem": e, "deviation": m / rm - 1.0,
                "deviation_err": math.hypot(e, re) / rm if s is not ref else 0.0}
        rows.append(row)
    out = {"speed_m_s": a.speed, "warmup_s": a.warmup, "sim_time_s": a.sim_time,
           "state": STATE.name, "reference": REFERENCE, "rows": rows}
    (Path(a.out) / "solver_settings.json").write_text(json.dumps(out, indent=1))
    names = [f"{k.split('_')[0]} {w}" if w else "film" for k, w in CHANNELS]
    print(f"paper scene, U = {a.speed} m/s, 5 kPa; deviation from {REFERENCE}, per cent +- error")
    print("| setting | sweeps | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for r in rows:
        cells = []
        for key, c in r["channels"].items():
            if r["setting"] == REFERENCE:
                cells.append(f"{c['mean']:.4g}")
            else:
                digits = 2 if key == "film_thickness_m" else 1  # film errors are ~0.02 %
                dev, err = 100 * c["deviation"], 100 * c["deviation_err"]
                cells.append(f"{dev:+.{digits}f} +- {err:.{digits}f}")
        print(f"| {r['setting']} | {r['mean_sweeps']:.0f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
