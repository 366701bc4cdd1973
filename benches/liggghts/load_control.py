#!/usr/bin/env python3
"""Slow flow under load control: LIGGGHTS at several moduli against the twin.

The shared traces (a LIGGGHTS servo lid at E = 1e7 Pa, recordings/PROVENANCE.md) put the
lid's shear at 0.4 m/s and 5 kPa at half the twin's. This runs `load_control.in` (the paper
scene's 5315 beads, a servo lid at P, pre-sheared at 2 m/s, then U) at each modulus, and
prints per modulus the lid's friction coefficient (shear / normal force), the floor's, and
the film (lid height), with standard errors from batch means; with --twin, the same from a
twin `simulate --json` summary beside them.

    load_control.py --out /tmp/sheartwin-liggghts/load [--moduli 1e7:3e-6,5e7:1.5e-6,2.5e8:0.7e-6]
        [--speed 0.4] [--load 5000] [--pre-shear 0.2] [--warmup 0.04] [--measure 0.08]
        [--twin SUMMARY.json ...] [--reuse]

Not in CI: a run is 4 (E 1e7) to 15 (E 2.5e8) minutes on one core; prefix `nice -n 15` on a
shared machine.
"""
import argparse
import json
import os
import subprocess
import time

from compare import HERE, block_stats

AREA_M2 = 0.030 * 0.019


def run(out, modulus, step, a):
    os.makedirs(out, exist_ok=True)
    subprocess.run(["python3", os.path.join(HERE, "make_bed.py"), out, "--count", "5315",
                    "--gap-m", "4.6e-3", "--wall-height-m", "6e-3", "--seed", str(a.seed)],
                   check=True, stdout=subprocess.DEVNULL)
    cmd = ["liggghts", "-echo", "none", "-log", "log.liggghts", "-in",
           os.path.join(HERE, "load_control.in"), "-var", "E", str(modulus), "-var", "dt",
           str(step), "-var", "P", str(a.load), "-var", "pre_s", str(a.pre_shear), "-var", "U",
           str(a.speed), "-var", "warmup", str(a.warmup), "-var", "measure", str(a.measure),
           "-var", "dir", "."]
    print("+", " ".join(cmd), flush=True)
    start = time.monotonic()
    subprocess.run(cmd, check=True, cwd=out, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, "wall_time_s.txt"), "w") as f:
        f.write(f"{time.monotonic() - start:.2f}\n")


def read(out):
    rows = []
    with open(os.path.join(out, "load_control.txt")) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            rows.append([float(v) for v in line.split()[1:]])
    film = block_stats([r[0] for r in rows])
    floor_n = block_stats([abs(r[2]) / AREA_M2 for r in rows])
    floor_s = block_stats([abs(r[1]) / AREA_M2 for r in rows])
    lid_n = block_stats([abs(r[5]) / AREA_M2 for r in rows])
    lid_s = block_stats([abs(r[4]) / AREA_M2 for r in rows])
    return {"film": film, "lid normal": lid_n, "lid shear": lid_s,
            "floor normal": floor_n, "floor shear": floor_s}


def read_twin(path):
    with open(path) as f:
        s = json.load(f)
    pick = lambda st: (abs(st["mean"]), st["sem"])  # noqa: E731
    return {"film": pick(s["film_thickness_m"]),
            "lid normal": pick(s["normal_stress_pa"]["top"]),
            "lid shear": pick(s["shear_stress_pa"]["top"]),
            "floor normal": pick(s["normal_stress_pa"]["bottom"]),
            "floor shear": pick(s["shear_stress_pa"]["bottom"])}


def ratio(num, den):
    (n, ne), (d, de) = num, den
    r = n / d
    return r, r * ((ne / n) ** 2 + (de / d) ** 2) ** 0.5


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--moduli", default="1e7:3e-6,5e7:1.5e-6,2.5e8:0.7e-6")
    p.add_argument("--speed", type=float, default=0.4)
    p.add_argument("--load", type=float, default=5000.0)
    p.add_argument("--pre-shear", type=float, default=0.2)
    p.add_argument("--warmup", type=float, default=0.04)
    p.add_argument("--measure", type=float, default=0.08)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--twin", action="append", default=[], help="twin summary JSON")
    p.add_argument("--out", default="/tmp/sheartwin-liggghts/load")
    p.add_argument("--reuse", action="store_true")
    a = p.parse_args()

    columns = []
    for pair in a.moduli.split(","):
        modulus, step = (float(v) for v in pair.split(":"))
        out = os.path.join(a.out, f"U{a.speed}_P{a.load:g}_E{modulus:g}")
        if not (a.reuse and os.path.exists(os.path.join(out, "load_control.txt"))):
            run(out, modulus, step, a)
        columns.append((f"LIGGGHTS E={modulus:g}", read(out)))
    for path in a.twin:
        columns.append((f"twin {os.path.basename(path)}", read_twin(path)))

    print(f"\nload control, U = {a.speed} m/s, P = {a.load:g} Pa, after {a.pre_shear} s at 2 m/s "
          f"and {a.warmup} s at U; {a.measure} s measured")
    print("| | " + " | ".join(name for name, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    rows = [("film (mm)", lambda c: (c["film"][0] * 1e3, c["film"][1] * 1e3)),
            ("lid normal (Pa)", lambda c: c["lid normal"]),
            ("lid shear (Pa)", lambda c: c["lid shear"]),
            ("floor shear (Pa)", lambda c: c["floor shear"]),
            ("lid shear / normal", lambda c: ratio(c["lid shear"], c["lid normal"])),
            ("floor shear / normal", lambda c: ratio(c["floor shear"], c["floor normal"]))]
    for label, get in rows:
        cells = []
        for _, c in columns:
            v, e = get(c)
            cells.append(f"{v:.4g} ± {e:.2g}")
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
