#!/usr/bin/env python3
"""The soft-sphere DEM beside the paper's comparison (issue 14): LIGGGHTS at the operating
points of `studies/comparison.toml`, written as the JSON file its report reads.

Under load control (`load_control.in`: the paper scene's 5315 beads, a servo lid at P, as
the shared traces were made) at U = 1.4, 2.0, 2.8 m/s and P = 2.5, 5, 10 kPa; on the 0.52
fixed gap (`fixed_gap.in`, lid fixed at 4 mm) at the same speeds. E = 1e7 Pa (the traces'
modulus). LIGGGHTS has no curvature force; the twin's paper scene has one (the report says
so). Each point's film thickness and wall stresses, with standard errors of batch means.

    nice -n 5 python3 comparison.py --out /tmp/sheartwin-liggghts/comparison \
        --json benches/liggghts/comparison.json [--reuse]

Not in CI: about 3 to 5 minutes per point on one core, 12 points.
"""
import argparse
import datetime
import json
import os
import subprocess
import time

import compare
import load_control
from compare import HERE

SPEEDS_M_S = (1.4, 2.0, 2.8)
LOADS_PA = (2500.0, 5000.0, 10000.0)
MODULUS_PA = 1.0e7
LOAD_STEP_S = 5.0e-6  # the traces' step (recordings/PROVENANCE.md)
GAP_STEP_S = 3.0e-6  # the fixed-gap runs' step (README.md, "Time step")


def load_point(out, speed, load, a):
    run_dir = os.path.join(out, f"load_U{speed}_P{load:g}")
    args = argparse.Namespace(seed=a.seed, load=load, pre_shear=a.pre_shear, speed=speed,
                              warmup=a.load_warmup, measure=a.load_measure)
    if not (a.reuse and os.path.exists(os.path.join(run_dir, "load_control.txt"))):
        load_control.run(run_dir, MODULUS_PA, LOAD_STEP_S, args)
    c = load_control.read(run_dir)
    return {"label": f"U{speed} P{load / 1e3:g}k", "control": "load", "speed_m_s": speed,
            "load_pa": load, "film_thickness_m": c["film"],
            "normal_stress_pa": {"top": c["lid normal"], "bottom": c["floor normal"]},
            "shear_stress_pa": {"top": c["lid shear"], "bottom": c["floor shear"]},
            "wall_time_s": wall_time(run_dir)}


def gap_point(out, speed, a):
    run_dir = os.path.join(out, f"gap_U{speed}")
    if not (a.reuse and os.path.exists(os.path.join(run_dir, "wall_forces.txt"))):
        subprocess.run(["bash", os.path.join(HERE, "run.sh"), run_dir, str(speed),
                        str(MODULUS_PA), str(GAP_STEP_S), str(a.gap_warmup),
                        str(a.gap_measure), str(a.seed)], check=True,
                       stdout=subprocess.DEVNULL)
    c, _ = compare.read_liggghts(run_dir)
    return {"label": f"gap U{speed}", "control": "gap", "speed_m_s": speed,
            "film_thickness_m": [compare.GAP_M, 0.0],
            "normal_stress_pa": {"top": c["normal top"], "bottom": c["normal bottom"]},
            "shear_stress_pa": {"top": c["shear top"], "bottom": c["shear bottom"]},
            "wall_time_s": wall_time(run_dir)}


def wall_time(run_dir):
    with open(os.path.join(run_dir, "wall_time_s.txt")) as f:
        return float(f.read())


def liggghts_version():
    out = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "liggghts"],
                         capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="/tmp/sheartwin-liggghts/comparison")
    p.add_argument("--json", required=True, help="where the points are written")
    p.add_argument("--pre-shear", type=float, default=0.15)
    p.add_argument("--load-warmup", type=float, default=0.04)
    p.add_argument("--load-measure", type=float, default=0.06)
    p.add_argument("--gap-warmup", type=float, default=0.06)
    p.add_argument("--gap-measure", type=float, default=0.08)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--reuse", action="store_true")
    a = p.parse_args()
    started = time.monotonic()
    points = []
    for speed in SPEEDS_M_S:
        for load in LOADS_PA:
            points.append(load_point(a.out, speed, load, a))
            print(f"{points[-1]['label']}: {points[-1]['wall_time_s']:.0f} s", flush=True)
    for speed in SPEEDS_M_S:
        points.append(gap_point(a.out, speed, a))
        print(f"{points[-1]['label']}: {points[-1]['wall_time_s']:.0f} s", flush=True)
    doc = {
        "source": f"LIGGGHTS E={MODULUS_PA:g}",
        "code": f"LIGGGHTS {liggghts_version()} (Debian package liggghts)",
        "contacts": f"Hertz-Mindlin, tangential history, E {MODULUS_PA:g} Pa, Poisson 0.3, "
                    "restitution 0.9, friction 0.5; no curvature force",
        "load_control": f"load_control.in, step {LOAD_STEP_S:g} s, bed pre-sheared "
                        f"{a.pre_shear} s at 2 m/s, {a.load_warmup} s at the point, "
                        f"{a.load_measure} s measured",
        "fixed_gap": f"fixed_gap.in, step {GAP_STEP_S:g} s, {a.gap_warmup} s warm-up, "
                     f"{a.gap_measure} s measured",
        "errors": "[mean, standard error of batch means]",
        "command": "benches/liggghts/comparison.py --json benches/liggghts/comparison.json",
        "date": datetime.date.today().isoformat(),
        "cpu_s": sum(pt["wall_time_s"] for pt in points),
        "points": points,
    }
    with open(a.json, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(f"{len(points)} points in {time.monotonic() - started:.0f} s -> {a.json}")


if __name__ == "__main__":
    main()
