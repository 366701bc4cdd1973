#!/usr/bin/env python3
"""A speed-ramp trace from LIGGGHTS, made as the shared traces were (issue 14).

Runs `ramp_trace.in` (the paper scene's 5315 beads, a servo lid at 5 kPa, E = 1e7 Pa, 5 us,
0.25 s of pre-shear at 2 m/s) through the program below, a 1 ms block at a time, and writes
the rows in the shared traces' CSV columns (recordings/PROVENANCE.md): 1 ms block means,
`time_s` the block centre, t = 0 the end of a 0.04 s conditioning segment at the first speed.

    ramp_trace.py --out /tmp/sheartwin-liggghts/ramp [--csv recordings/traceC_speed_ramp.csv]

Program: conditioning 0.04 s at 1.4 m/s; then 0.04 s at 1.4 m/s, a ramp to 2.8 m/s in 200
steps of 1 ms (7 mm/s each), 0.04 s at 2.8 m/s. Not in CI: about 5 minutes on one core.
"""
import argparse
import os
import subprocess
import time

HERE = os.path.dirname(os.path.abspath(__file__))
BLOCK_S = 1e-3
SECTION_TO_ANNULUS = 0.479 / 0.030
MEAN_RADIUS_M = 0.0762


def program(low, high, hold_s, ramp_blocks):
    """Speed of each block: conditioning, then the record (as the trace's rows)."""
    hold = round(hold_s / BLOCK_S)
    conditioning = [low] * hold
    record = [low] * hold
    record += [low + (high - low) * (k + 1) / ramp_blocks for k in range(ramp_blocks)]
    record += [high] * hold
    return conditioning, record


def schedule(speeds, steps_per_block, directory):
    lines = []
    previous = None
    for k, speed in enumerate(speeds):
        if speed != previous:
            lines += ["unfix walls"] + [f"unfix {m}" for m in ("floor", "inner", "outer")]
            lines += [f"fix {m} all mesh/surface/stress file {directory}/{m}.stl type 1 "
                      f"surface_vel {speed!r} 0. 0." for m in ("floor", "inner", "outer")]
            lines.append("fix walls all wall/gran model hertz tangential history mesh n_meshes 4 "
                         "meshes floor lid inner outer")
            previous = speed
        lines.append(f"fix rec all ave/time 1 {steps_per_block} {steps_per_block} f_lid[8] "
                     "f_floor[1] f_floor[2] f_lid[1] f_lid[2]")
        lines.append(f"run {steps_per_block}")
        lines.append(f'print "{k} {speed!r} $(f_rec[1]) $(f_rec[2]) $(f_rec[3]) $(f_rec[4]) '
                     f'$(f_rec[5])" append {directory}/ramp.txt screen no')
        lines.append("unfix rec")
    return "\n".join(lines) + "\n"


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="/tmp/sheartwin-liggghts/ramp")
    p.add_argument("--csv", help="write the trace's CSV here")
    p.add_argument("--modulus", type=float, default=1.0e7)
    p.add_argument("--step", type=float, default=5.0e-6)
    p.add_argument("--load", type=float, default=5000.0)
    p.add_argument("--pre-shear", type=float, default=0.25)
    p.add_argument("--low", type=float, default=1.4)
    p.add_argument("--high", type=float, default=2.8)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--reuse", action="store_true")
    a = p.parse_args()

    conditioning, record = program(a.low, a.high, 0.04, 200)
    out = os.path.abspath(a.out)
    result = os.path.join(out, "ramp.txt")
    if not (a.reuse and os.path.exists(result)):
        os.makedirs(out, exist_ok=True)
        if os.path.exists(result):
            os.remove(result)
        subprocess.run(["python3", os.path.join(HERE, "make_bed.py"), out, "--count", "5315",
                        "--gap-m", "4.6e-3", "--wall-height-m", "6e-3", "--seed", str(a.seed)],
                       check=True, stdout=subprocess.DEVNULL)
        steps = round(BLOCK_S / a.step)
        with open(os.path.join(out, "schedule.in"), "w") as f:
            f.write(schedule(conditioning + record, steps, out))
        cmd = ["liggghts", "-echo", "none", "-log", "log.liggghts", "-in",
               os.path.join(HERE, "ramp_trace.in"), "-var", "E", str(a.modulus), "-var", "dt",
               str(a.step), "-var", "P", str(a.load), "-var", "pre_s", str(a.pre_shear),
               "-var", "dir", out]
        print("+", " ".join(cmd), flush=True)
        start = time.monotonic()
        subprocess.run(cmd, check=True, cwd=out, stdout=subprocess.DEVNULL)
        print(f"{time.monotonic() - start:.0f} s wall", flush=True)

    rows = []
    with open(result) as f:
        for line in f:
            k, speed, film, floor_x, floor_y, lid_x, lid_y = line.split()
            j = int(k) - len(conditioning)
            if j < 0:
                continue
            lid_x, lid_y = float(lid_x), float(lid_y)
            rows.append(f"{(j + 0.5) * BLOCK_S:.4f},{float(speed):.4f},{a.load:.1f},"
                        f"{float(film):.7e},{lid_y:.6e},{lid_x:.6e},{-float(floor_y):.6e},"
                        f"{-float(floor_x):.6e},{lid_x * SECTION_TO_ANNULUS * MEAN_RADIUS_M:.7e},"
                        f"{lid_y * SECTION_TO_ANNULUS:.7e}")
    assert len(rows) == len(record), (len(rows), len(record))
    header = ("time_s,trough_speed_m_s,load_setpoint_pa,film_thickness_m,lid_normal_force_n,"
              "lid_shear_force_n,bottom_normal_force_n,bottom_shear_force_n,"
              "frictional_torque_n_m,supporting_load_n")
    text = header + "\n" + "\n".join(rows) + "\n"
    if a.csv:
        with open(a.csv, "w") as f:
            f.write(text)
    print(f"{len(rows)} rows; film {rows[0].split(',')[3]} m at the start, "
          f"{rows[-1].split(',')[3]} m at the end")


if __name__ == "__main__":
    main()
