#!/usr/bin/env python3
"""Wall-stress slopes of the 0.52 fixed gap between two speeds (issue 11 item 3's benchmark).

Rigid frictional inelastic spheres in a fixed gap without gravity have no time scale of
their own, so every wall stress scales as U^2: the log-log slope between two speeds is 2.
This runs `sheartwin simulate` on `scenes/fixed_gap.toml` at both speeds (one thread per
run, the runs of a seed in parallel), and prints each wall's normal- and shear-stress slope
`ln(s2 / s1) / ln(U2 / U1)` with its error from the means' standard errors
(autocorrelation-corrected, as the twin computes them). With several seeds the mean over
seeds is used and the error is the larger of the propagated one and the seed-to-seed
standard error. Not in CI: two runs of 0.14-0.18 s of sim time take 5-10 minutes here.

    python3 benches/scaling/slope.py --out /tmp/slope [--no-gravity] [--seeds 1,2] \\
        [--set contact.tangential_restitution=0.19] [--reuse]
"""
import argparse
import json
import math
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.normpath(os.path.join(HERE, "..", ".."))
WALLS = ("bottom", "top", "inner", "outer")


def run(binary, out, speed, warmup, measure, seed, sets, reuse):
    json_path = os.path.join(out, f"U{speed}_seed{seed}.json")
    if reuse and os.path.exists(json_path):
        return json_path
    cmd = [binary, "simulate", "--scene", os.path.join(REPO, "scenes", "fixed_gap.toml"),
           "--set", f"drive.speed_m_s={speed}", "--set", f"measure.warmup_s={warmup}",
           "--set", f"seed={seed}", "--sim-time", str(warmup + measure), "--json", json_path]
    for s in sets:
        cmd += ["--set", s]
    print("+", " ".join(cmd), flush=True)
    with open(json_path.replace(".json", ".out"), "w") as log:
        subprocess.run(cmd, check=True, stdout=log, stderr=subprocess.STDOUT,
                       env={**os.environ, "RAYON_NUM_THREADS": "1"})
    return json_path


def channels(path):
    with open(path) as f:
        summary = json.load(f)
    out = {}
    for kind, key in (("normal", "normal_stress_pa"), ("shear", "shear_stress_pa")):
        for wall in WALLS:
            stats = summary[key].get(wall)
            if stats and stats.get("mean") is not None:
                out[f"{kind} {wall}"] = (abs(stats["mean"]), stats["sem"])
    return out


def combine(per_seed):
    """Mean over seeds; error: the larger of the propagated sem and the seeds' spread."""
    means = [m for m, _ in per_seed]
    mean = sum(means) / len(means)
    propagated = math.sqrt(sum(e * e for _, e in per_seed)) / len(per_seed)
    if len(means) > 1:
        sd = math.sqrt(sum((m - mean) ** 2 for m in means) / (len(means) - 1))
        return mean, max(propagated, sd / math.sqrt(len(means)))
    return mean, propagated


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--twin", default=os.path.join(REPO, "target", "release", "sheartwin"))
    p.add_argument("--speeds", default="1.4,2.8")
    p.add_argument("--warmups", default="0.1,0.06",
                   help="warm-up per speed, s (the start-up transient lasts about 0.08 m / U)")
    p.add_argument("--measure", type=float, default=0.08)
    p.add_argument("--seeds", default="1")
    p.add_argument("--no-gravity", action="store_true")
    p.add_argument("--centripetal", action="store_true",
                   help="keep the curvature force (off by default, as in the LIGGGHTS comparison)")
    p.add_argument("--set", action="append", default=[], help="extra scene override")
    p.add_argument("--out", default="/tmp/sheartwin-slope")
    p.add_argument("--reuse", action="store_true", help="use runs already in --out")
    a = p.parse_args()

    speeds = [float(s) for s in a.speeds.split(",")]
    warmups = [float(w) for w in a.warmups.split(",")]
    seeds = [int(s) for s in a.seeds.split(",")]
    if len(speeds) != 2 or len(warmups) != 2:
        sys.exit("--speeds and --warmups take two values each")
    sets = list(a.set)
    if not a.centripetal:
        sets.append("effects.centripetal=false")
    if a.no_gravity:
        sets.append("effects.gravity=false")
    os.makedirs(a.out, exist_ok=True)
    jobs = [(u, w, s) for s in seeds for u, w in zip(speeds, warmups)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        paths = list(pool.map(
            lambda j: run(a.twin, a.out, j[0], j[1], a.measure, j[2], sets, a.reuse), jobs))
    by_speed = {u: [channels(paths[i]) for i, j in enumerate(jobs) if j[0] == u] for u in speeds}
    ratio = math.log(speeds[1] / speeds[0])
    print(f"\nfixed gap, overrides: {' '.join(sets) or 'none'}; seeds {a.seeds}; "
          f"{a.measure} s measured after {a.warmups} s")
    print(f"| channel | {speeds[0]} m/s (Pa) | {speeds[1]} m/s (Pa) | slope |")
    print("|---|---|---|---|")
    for name in by_speed[speeds[0]][0]:
        lo = combine([c[name] for c in by_speed[speeds[0]]])
        hi = combine([c[name] for c in by_speed[speeds[1]]])
        slope = math.log(hi[0] / lo[0]) / ratio
        err = math.hypot(lo[1] / lo[0], hi[1] / hi[0]) / ratio
        print(f"| {name} | {lo[0]:.1f} ± {lo[1]:.1f} | {hi[0]:.1f} ± {hi[1]:.1f} | "
              f"{slope:.3f} ± {err:.3f} |")


if __name__ == "__main__":
    main()
