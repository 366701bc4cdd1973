#!/usr/bin/env python3
"""The twin against LIGGGHTS on the 0.52 fixed gap cell, curvature force off in both.

Runs LIGGGHTS (run.sh) at two Young's moduli and the twin at the same speed, extrapolates
the soft-sphere stresses to rigid contacts and prints, per wall channel:
LIGGGHTS at E1, at E2, rigid extrapolation, twin, twin / rigid, twin / E1.

Rigid extrapolation: linear in the characteristic Hertz overlap, which at a fixed impact
speed goes as E^(-2/5): S(E) = S_rigid + k E^(-2/5), so with r = (E2/E1)^(2/5)
S_rigid = (r S(E2) - S(E1)) / (r - 1).

With --e3 (a third, stiffer modulus) it also prints the quadratic through the three
points in x = E^(-2/5), evaluated at x = 0, and the linear fit through the two stiffer ones.

  compare.py [--twin BIN] [--speed 2.8] [--e1 1e7 --dt1 3e-6] [--e2 5e7 --dt2 1.5e-6]
             [--e3 2.5e8 --dt3 0.9e-6]
             [--warmup 0.06] [--measure 0.08] [--out DIR] [--reuse]

--reuse reads runs already in DIR instead of running them again. LIGGGHTS runs on one
core; the twin on one thread (RAYON_NUM_THREADS=1). Both under `nice -n 15`.
"""

import argparse
import json
import math
import os
import subprocess
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
LENGTH_M, WIDTH_M, GAP_M = 30.0e-3, 19.0e-3, 4.0e-3
FLOOR_AREA_M2 = LENGTH_M * WIDTH_M
SIDE_AREA_M2 = LENGTH_M * GAP_M
# Columns of wall_forces.txt after the step: floor, lid, inner, outer; x y z each.
WALLS = ("bottom", "top", "inner", "outer")


def block_stats(values, batches=10):
    """Mean and its standard error from batch means (consecutive 0.1 ms blocks are
    correlated; `batches` batches of several ms each are close to independent)."""
    n = len(values)
    mean = sum(values) / n
    size = max(n // batches, 1)
    means = [sum(values[i:i + size]) / size for i in range(0, size * (n // size), size)]
    k = len(means)
    sd = math.sqrt(sum((m - mean) ** 2 for m in means) / max(k - 1, 1))
    return mean, sd / math.sqrt(k)


def read_liggghts(run_dir):
    """Wall stresses (Pa) from the block means of the wall forces: normal = |force along the
    wall normal| / area, shear = |force along x| / area (the beads drag the floor and side
    walls back and the lid forward)."""
    rows = []
    with open(os.path.join(run_dir, "wall_forces.txt")) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            rows.append([float(v) for v in line.split()[1:]])
    channels = {}
    for w, wall in enumerate(WALLS):
        fx = [r[3 * w] for r in rows]
        normal_axis = 1 if wall in ("bottom", "top") else 2
        fn = [r[3 * w + normal_axis] for r in rows]
        area = FLOOR_AREA_M2 if wall in ("bottom", "top") else SIDE_AREA_M2
        channels[f"normal {wall}"] = block_stats([abs(v) / area for v in fn])
        channels[f"shear {wall}"] = block_stats([abs(v) / area for v in fx])
    return channels, len(rows)


def read_twin(path):
    with open(path) as f:
        summary = json.load(f)
    channels = {}
    for kind, key in (("normal", "normal_stress_pa"), ("shear", "shear_stress_pa")):
        for wall in WALLS:
            stats = summary[key].get(wall)
            if stats is None:
                continue
            # BlockStats: mean and the standard error of the mean over blocks.
            mean = stats.get("mean")
            err = stats.get("standard_error", stats.get("sem", float("nan")))
            channels[f"{kind} {wall}"] = (abs(mean), err)
    return channels, summary


def run_liggghts(out, speed, modulus, step, warmup, measure, seed):
    cmd = ["nice", "-n", "15", os.path.join(HERE, "run.sh"), out, str(speed), str(modulus),
           str(step), str(warmup), str(measure), str(seed)]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def run_twin(binary, out, speed, warmup, measure, seed, sets=()):
    """The twin on the fixed gap, one thread; `sets` are further `--set KEY=VALUE`s."""
    os.makedirs(out, exist_ok=True)
    json_path = os.path.join(out, "twin.json")
    cmd = ["nice", "-n", "15", binary, "simulate",
           "--scene", os.path.join(REPO, "scenes", "fixed_gap.toml"),
           "--set", f"drive.speed_m_s={speed}", "--set", "effects.centripetal=false",
           "--set", f"measure.warmup_s={warmup}", "--set", f"seed={seed}"]
    for kv in sets:
        cmd += ["--set", kv]
    cmd += ["--sim-time", str(warmup + measure), "--json", json_path]
    print("+", " ".join(cmd), flush=True)
    start = time.monotonic()
    with open(os.path.join(out, "twin.out"), "w") as log:
        subprocess.run(cmd, check=True, stdout=log, env={**os.environ, "RAYON_NUM_THREADS": "1"})
    with open(os.path.join(out, "wall_time_s.txt"), "w") as f:
        f.write(f"{time.monotonic() - start:.2f}\n")
    return json_path


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--twin", default=os.path.join(HERE, "..", "..", "target", "release", "sheartwin"),
                   help="the sheartwin binary (default: the repository's release build, cargo build --release)")
    p.add_argument("--speed", type=float, default=2.8)
    p.add_argument("--e1", type=float, default=1.0e7)
    p.add_argument("--dt1", type=float, default=3.0e-6)
    p.add_argument("--e2", type=float, default=5.0e7)
    p.add_argument("--dt2", type=float, default=1.5e-6)
    p.add_argument("--e3", type=float, default=None)
    p.add_argument("--dt3", type=float, default=0.9e-6)
    p.add_argument("--warmup", type=float, default=0.06)
    p.add_argument("--measure", type=float, default=0.08)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="/tmp/sheartwin-liggghts")
    p.add_argument("--reuse", action="store_true")
    a = p.parse_args()

    dirs = {
        "e1": os.path.join(a.out, f"liggghts_U{a.speed}_E{a.e1:g}"),
        "e2": os.path.join(a.out, f"liggghts_U{a.speed}_E{a.e2:g}"),
        "twin": os.path.join(a.out, f"twin_U{a.speed}"),
    }
    if a.e3 is not None:
        dirs["e3"] = os.path.join(a.out, f"liggghts_U{a.speed}_E{a.e3:g}")
    if not a.reuse:
        run_liggghts(dirs["e1"], a.speed, a.e1, a.dt1, a.warmup, a.measure, a.seed)
        run_liggghts(dirs["e2"], a.speed, a.e2, a.dt2, a.warmup, a.measure, a.seed)
        if a.e3 is not None:
            run_liggghts(dirs["e3"], a.speed, a.e3, a.dt3, a.warmup, a.measure, a.seed)
        run_twin(a.twin, dirs["twin"], a.speed, a.warmup, a.measure, a.seed)
    soft1, blocks1 = read_liggghts(dirs["e1"])
    soft2, blocks2 = read_liggghts(dirs["e2"])
    twin, summary = read_twin(os.path.join(dirs["twin"], "twin.json"))

    r = (a.e2 / a.e1) ** 0.4
    print(f"\n0.52 fixed gap, U = {a.speed} m/s, curvature force off; {a.warmup} s warm-up, "
          f"{a.measure} s measured; LIGGGHTS blocks {blocks1} / {blocks2}")
    print(f"rigid = (r S(E2) - S(E1)) / (r - 1), r = (E2/E1)^0.4 = {r:.4f}")
    head = ("channel", f"LIGGGHTS E={a.e1:g}", f"LIGGGHTS E={a.e2:g}", "rigid (extrap.)",
            "twin", "twin/rigid", f"twin/E={a.e1:g}")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for channel in soft1:
        s1, e1 = soft1[channel]
        s2, e2 = soft2[channel]
        rigid = (r * s2 - s1) / (r - 1)
        rigid_err = math.hypot(r * e2, e1) / (r - 1)
        t, te = twin.get(channel, (float("nan"), float("nan")))
        print(f"| {channel} | {s1:.1f} ± {e1:.1f} | {s2:.1f} ± {e2:.1f} | "
              f"{rigid:.1f} ± {rigid_err:.1f} | {t:.1f} ± {te:.1f} | {t / rigid:.3f} | {t / s1:.3f} |")

    if a.e3 is not None:
        soft3, _ = read_liggghts(dirs["e3"])
        xs = [e ** -0.4 for e in (a.e1, a.e2, a.e3)]
        print(f"\nthird modulus E={a.e3:g}: quadratic in x = E^-0.4 through all three, at x = 0;"
              " linear through the two stiffer")
        head = ("channel", f"E={a.e3:g}", "rigid (quadratic)", f"rigid (linear {a.e2:g}-{a.e3:g})",
                "twin", "twin/quadratic", "twin/linear")
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for channel in soft1:
            ys = [soft1[channel][0], soft2[channel][0], soft3[channel][0]]
            # Lagrange polynomial through three points, evaluated at x = 0.
            quad = sum(ys[i] * math.prod(xs[j] / (xs[j] - xs[i]) for j in range(3) if j != i)
                       for i in range(3))
            lin = (ys[2] * xs[1] - ys[1] * xs[2]) / (xs[1] - xs[2])
            t = twin.get(channel, (float("nan"),))[0]
            print(f"| {channel} | {ys[2]:.1f} ± {soft3[channel][1]:.1f} | {quad:.1f} | {lin:.1f} | "
                  f"{t:.1f} | {t / quad:.3f} | {t / lin:.3f} |")

    def wall_time(d):
        with open(os.path.join(d, "wall_time_s.txt")) as f:
            return float(f.read())
    sim_s = a.warmup + a.measure
    per_sim = {k: wall_time(d) / sim_s for k, d in dirs.items() if k != "e3"}
    print(f"\nwall s per sim s (whole process, incl. setup): LIGGGHTS E1 {per_sim['e1']:.0f}, "
          f"E2 {per_sim['e2']:.0f}, twin {per_sim['twin']:.0f} "
          f"(twin/LIGGGHTS E1 {per_sim['twin'] / per_sim['e1']:.2f})")
    print(f"twin overlap mean {summary['overlap']['mean_fraction_of_d']:.2e} D, "
          f"solver mean sweeps {summary['solver']['mean_sweeps']:.1f}")


if __name__ == "__main__":
    main()
