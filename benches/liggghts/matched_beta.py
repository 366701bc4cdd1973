#!/usr/bin/env python3
"""The twin with its tangential restitution matched to LIGGGHTS, modulus by modulus.

A Hertz-Mindlin contact gives back part of a sticking impact's slip through its tangential
spring; the paper's rigid operator (the twin's default) gives back none. For each Young's
modulus E this measures LIGGGHTS's tangential restitution beta(E) with `checks/oblique.in`
(one bead landing on the floor at 45 degrees and 1.4 m/s), runs the twin on the fixed gap
with `contact.tangential_restitution = beta(E)`, and prints, per wall channel, LIGGGHTS at
E, the twin at beta(E) and their ratio. LIGGGHTS runs are read from --out (made by run.sh or
compare.py: `liggghts_U{speed}_E{E:g}`) and made there when missing.

    matched_beta.py --speed 2.8 --warmup 0.06 --measure 0.08 --out /tmp/sheartwin-liggghts/long \\
        [--moduli 1e7:3e-6,5e7:1.5e-6,2.5e8:0.9e-6] [--betas 0.19,0.144,0.125] [--twin BIN] [--reuse]

Not in CI: a twin run is 5-10 minutes on one core, a LIGGGHTS run 2-15.
"""
import argparse
import os
import re
import subprocess
import tempfile

from compare import HERE, REPO, read_liggghts, read_twin, run_liggghts, run_twin


def oblique_beta(modulus, step):
    """LIGGGHTS's tangential restitution of a sticking wall impact at this modulus."""
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(["python3", os.path.join(HERE, "make_bed.py"), d, "--count", "1"],
                       check=True, stdout=subprocess.DEVNULL)
        out = subprocess.run(["liggghts", "-echo", "none", "-log", "none", "-in",
                              os.path.join(HERE, "checks", "oblique.in"), "-var", "E", str(modulus),
                              "-var", "dt", str(step)], cwd=d, check=True, capture_output=True,
                             text=True).stdout
    return float(re.search(r"beta=([-0-9.eE+]+)", out).group(1))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--twin", default=os.path.join(REPO, "target", "release", "sheartwin"))
    p.add_argument("--speed", type=float, default=2.8)
    p.add_argument("--moduli", default="1e7:3e-6,5e7:1.5e-6,2.5e8:0.9e-6",
                   help="E:step pairs of the LIGGGHTS runs")
    p.add_argument("--warmup", type=float, default=0.06)
    p.add_argument("--measure", type=float, default=0.08)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="/tmp/sheartwin-liggghts")
    p.add_argument("--betas", default=None,
                   help="the twin's beta per modulus instead of measuring it (comma-separated)")
    p.add_argument("--reuse", action="store_true", help="reuse twin runs already in --out")
    a = p.parse_args()

    rows = []
    given = [float(b) for b in a.betas.split(",")] if a.betas else None
    for k, pair in enumerate(a.moduli.split(",")):
        modulus, step = (float(v) for v in pair.split(":"))
        beta = given[k] if given else oblique_beta(modulus, step)
        soft_dir = os.path.join(a.out, f"liggghts_U{a.speed}_E{modulus:g}")
        if not os.path.exists(os.path.join(soft_dir, "wall_forces.txt")):
            run_liggghts(soft_dir, a.speed, modulus, step, a.warmup, a.measure, a.seed)
        twin_dir = os.path.join(a.out, f"twin_U{a.speed}_beta{beta:.3f}")
        twin_json = os.path.join(twin_dir, "twin.json")
        if not (a.reuse and os.path.exists(twin_json)):
            run_twin(a.twin, twin_dir, a.speed, a.warmup, a.measure, a.seed,
                     [f"contact.tangential_restitution={beta:.3f}"])
        soft, _ = read_liggghts(soft_dir)
        twin, _ = read_twin(twin_json)
        rows.append((modulus, beta, soft, twin))

    print(f"\n0.52 fixed gap, U = {a.speed} m/s, curvature force off; {a.warmup} s warm-up, "
          f"{a.measure} s measured; the twin at LIGGGHTS's measured beta(E)")
    head = ["channel"]
    for modulus, beta, _, _ in rows:
        head += [f"LIGGGHTS E={modulus:g}", f"twin beta={beta:.3f}", "twin/LIGGGHTS"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for channel in rows[0][2]:
        cells = [channel]
        for _, _, soft, twin in rows:
            s, se = soft[channel]
            t, te = twin.get(channel, (float("nan"), float("nan")))
            cells += [f"{s:.1f} ± {se:.1f}", f"{t:.1f} ± {te:.1f}", f"{t / s:.3f}"]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
