#!/usr/bin/env python3
"""The twin against LIGGGHTS at matched accuracy (issue 11, item 6), on the 0.52 fixed gap.

Each code is run at a ladder of time steps (the twin: rigid contacts; LIGGGHTS: Hertz-Mindlin
at one modulus) and judged against its own finest step: a step is *within 5 %* when every wall
stress channel's mean is within 5 % of the finest step's (means over seeds). Each code's
matched step is the largest step that is within 5 % and all of whose finer steps are too.
Then both codes are timed at their matched steps, alternating, equal core counts, median of
the rounds: wall seconds per simulated second and their ratio.

  matched.py accuracy --out DIR [--speed 2.8] [--seeds 1 2] [--jobs 2]
  matched.py timing   --out DIR [--rounds 3] [--cores 1 2] [--stretch 0.01]
  matched.py report   --out DIR             (the Markdown tables; DIR/matched.json)

`accuracy` skips runs already in DIR or `--runs` (so it resumes), and `timing` reads the
matched steps that `accuracy` left in DIR/accuracy.json. Runs go under `nice -n 15`; the
timing wants a quiet machine (it records the load average of each round).
"""

import argparse
import concurrent.futures
import json
import math
import os
import re
import statistics
import subprocess

from compare import REPO, WALLS, read_liggghts, read_twin, run_liggghts, run_twin

HERE = os.path.dirname(os.path.abspath(__file__))
TWIN_STEPS = [5e-7, 1e-6, 2e-6, 5e-6, 1e-5, 2.5e-5]  # whole divisors of the 50 us block
LIGGGHTS_STEPS = [1.5e-6, 3e-6, 4.5e-6, 6e-6]  # t_c / 44 ... t_c / 11 at E 1e7, 2.8 m/s
TOLERANCE = 0.05


def run_dir(out, code, step, seed):
    return os.path.join(out, f"{code}_dt{step * 1e6:g}us_seed{seed}")


def one_run(a, code, step, seed):
    d = run_dir(a.runs or a.out, code, step, seed)
    if code == "liggghts":
        if not os.path.exists(os.path.join(d, "run.json")):
            run_liggghts(d, a.speed, a.modulus, step, a.warmup, a.measure, seed)
        return read_liggghts(d)[0]
    path = os.path.join(d, "twin.json")
    if not os.path.exists(path):
        run_twin(a.twin, d, a.speed, a.warmup, a.measure, seed,
                 [f"time.step_s={step}"] + a.twin_set)
    return read_twin(path)[0]


def seed_mean(runs):
    """Per channel: the mean over seeds and its standard error, the larger of the one from
    each run's own standard error and the one from the seeds' spread (the runs drift
    slowly, so one run's error can understate the spread between seeds)."""
    out = {}
    for channel in runs[0]:
        means = [r[channel][0] for r in runs]
        within = math.sqrt(sum(r[channel][1] ** 2 for r in runs)) / len(runs)
        between = statistics.stdev(means) / math.sqrt(len(means)) if len(means) > 1 else 0.0
        out[channel] = {"mean": statistics.fmean(means), "sem": max(within, between),
                        "sem_within_runs": within, "sem_between_seeds": between}
    return out


def judge(ladder):
    """Deviations from the finest step, and the matched step."""
    finest = ladder[0]["channels"]
    matched = ladder[0]["step_s"]
    still_within = True
    for rung in ladder:
        worst = 0.0
        for channel, s in rung["channels"].items():
            ref = finest[channel]
            dev = s["mean"] / ref["mean"] - 1.0
            err = math.hypot(s["sem"], ref["sem"]) / ref["mean"] if rung is not ladder[0] else 0.0
            s["deviation"], s["deviation_err"] = dev, err
            worst = max(worst, abs(dev))
        rung["worst_deviation"] = worst
        rung["within"] = worst <= TOLERANCE
        still_within = still_within and rung["within"]
        if still_within:
            matched = rung["step_s"]
    return matched


def accuracy(a):
    os.makedirs(a.out, exist_ok=True)
    jobs = [(code, step, seed) for code, steps in (("twin", a.twin_steps), ("liggghts", a.liggghts_steps))
            for step in steps for seed in a.seeds]
    with concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
        results = dict(zip(jobs, pool.map(lambda job: one_run(a, *job), jobs)))
    summary = {"speed_m_s": a.speed, "modulus_pa": a.modulus, "warmup_s": a.warmup,
               "measure_s": a.measure, "seeds": a.seeds, "tolerance": TOLERANCE,
               "twin_set": a.twin_set}
    for code, steps in (("twin", a.twin_steps), ("liggghts", a.liggghts_steps)):
        ladder = [{"step_s": s, "channels": seed_mean([results[(code, s, k)] for k in a.seeds])}
                  for s in steps]
        summary[code] = {"ladder": ladder, "matched_step_s": judge(ladder)}
    with open(os.path.join(a.out, "accuracy.json"), "w") as f:
        json.dump(summary, f, indent=1)
    report(a)


def loadavg():
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


def time_liggghts(a, step, cores, round_no):
    d = os.path.join(a.out, f"timing_liggghts_{cores}cores_round{round_no}")
    env = {**os.environ, "LIGGGHTS_NP": str(cores)}
    cmd = [os.path.join(HERE, "run.sh"), d, str(a.speed), str(a.modulus), str(step),
           str(a.timing_warmup), str(a.stretch), str(round_no)]
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    with open(os.path.join(d, "log.liggghts")) as f:
        loops = re.findall(r"Loop time of ([0-9.eE+-]+) on", f.read())
    return float(loops[-1]) / a.stretch


def twin_sets(a):
    return [arg for kv in a.twin_set for arg in ("--set", kv)]


def time_twin(a, step, cores, checkpoint, round_no):
    path = os.path.join(a.out, f"timing_twin_{cores}threads_round{round_no}.json")
    cmd = [a.twin, "simulate", "--scene", os.path.join(REPO, "scenes", "fixed_gap.toml"),
           "--set", f"drive.speed_m_s={a.speed}", "--set", "effects.centripetal=false",
           "--set", f"time.step_s={step}", "--load-state", checkpoint,
           "--sim-time", str(a.stretch), "--json", path] + twin_sets(a)
    subprocess.run(cmd, check=True, env={**os.environ, "RAYON_NUM_THREADS": str(cores)},
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with open(path) as f:
        return json.load(f)["wall_time_s"] / a.stretch


def timing(a):
    with open(os.path.join(a.out, "accuracy.json")) as f:
        acc = json.load(f)
    twin_step, lg_step = acc["twin"]["matched_step_s"], acc["liggghts"]["matched_step_s"]
    checkpoint = os.path.join(a.out, "timing_checkpoint.json")
    if not os.path.exists(checkpoint):
        subprocess.run([a.twin, "simulate", "--scene", os.path.join(REPO, "scenes", "fixed_gap.toml"),
                        "--set", f"drive.speed_m_s={a.speed}", "--set", "effects.centripetal=false",
                        "--set", f"time.step_s={twin_step}", "--sim-time", str(a.timing_warmup),
                        "--save-state", checkpoint] + twin_sets(a), check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
    rows = []
    for round_no in range(1, a.rounds + 1):
        for cores in a.cores:
            for code in ("liggghts", "twin"):
                load = loadavg()
                value = (time_liggghts(a, lg_step, cores, round_no) if code == "liggghts"
                         else time_twin(a, twin_step, cores, checkpoint, round_no))
                rows.append({"code": code, "cores": cores, "round": round_no,
                             "wall_s_per_sim_s": value, "load_average": load})
                print(f"round {round_no} {code} {cores} core(s): {value:.0f} wall s per sim s "
                      f"(load {load:.2f})", flush=True)
    with open(os.path.join(a.out, "timing.json"), "w") as f:
        json.dump({"twin_step_s": twin_step, "liggghts_step_s": lg_step, "stretch_s": a.stretch,
                   "warmup_s": a.timing_warmup, "rows": rows}, f, indent=1)
    report(a)


def report(a):
    with open(os.path.join(a.out, "accuracy.json")) as f:
        acc = json.load(f)
    print(f"\n0.52 fixed gap, U = {acc['speed_m_s']} m/s, curvature force off; "
          f"{acc['warmup_s']} s warm-up, {acc['measure_s']} s measured, seeds {acc['seeds']}; "
          f"LIGGGHTS E = {acc['modulus_pa']:g} Pa")
    for code in ("twin", "liggghts"):
        ladder = acc[code]["ladder"]
        channels = [f"{kind} {wall}" for kind in ("normal", "shear") for wall in WALLS]
        print(f"\n{code}: deviation from its finest step ({ladder[0]['step_s'] * 1e6:g} us), "
              f"per cent, +- its standard error; matched step {acc[code]['matched_step_s'] * 1e6:g} us")
        print("| step (us) | " + " | ".join(channels) + " | worst | within 5 % |")
        print("|---" * (len(channels) + 3) + "|")
        for rung in ladder:
            cells = []
            for c in channels:
                s = rung["channels"][c]
                if rung is ladder[0]:
                    cells.append(f"{s['mean']:.0f} Pa")
                else:
                    cells.append(f"{100 * s['deviation']:+.1f} +- {100 * s['deviation_err']:.1f}")
            print(f"| {rung['step_s'] * 1e6:g} | " + " | ".join(cells) +
                  f" | {100 * rung['worst_deviation']:.1f} | {'yes' if rung['within'] else 'no'} |")
    result = {"accuracy": acc}
    timing_path = os.path.join(a.out, "timing.json")
    if os.path.exists(timing_path):
        with open(timing_path) as f:
            t = json.load(f)
        result["timing"] = t
        print(f"\ntiming at the matched steps (twin {t['twin_step_s'] * 1e6:g} us, LIGGGHTS "
              f"{t['liggghts_step_s'] * 1e6:g} us), {t['stretch_s']} s stretches, median of rounds")
        print("| cores | LIGGGHTS (wall s / sim s) | twin (wall s / sim s) | LIGGGHTS / twin | load |")
        print("|---|---|---|---|---|")
        for cores in sorted({r["cores"] for r in t["rows"]}):
            med = {code: statistics.median(r["wall_s_per_sim_s"] for r in t["rows"]
                                           if r["code"] == code and r["cores"] == cores)
                   for code in ("liggghts", "twin")}
            loads = [r["load_average"] for r in t["rows"] if r["cores"] == cores]
            print(f"| {cores} | {med['liggghts']:.0f} | {med['twin']:.0f} | "
                  f"{med['liggghts'] / med['twin']:.2f} | {min(loads):.1f}-{max(loads):.1f} |")
    with open(os.path.join(a.out, "matched.json"), "w") as f:
        json.dump(result, f, indent=1)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("phase", choices=("accuracy", "timing", "report"))
    p.add_argument("--out", required=True)
    p.add_argument("--runs", help="folder of the runs, if not --out (to judge the same runs "
                   "against another finest step)")
    p.add_argument("--twin", default=os.path.join(REPO, "target", "release", "sheartwin"))
    p.add_argument("--speed", type=float, default=2.8)
    p.add_argument("--modulus", type=float, default=1.0e7)
    p.add_argument("--warmup", type=float, default=0.06)
    p.add_argument("--measure", type=float, default=0.08)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    p.add_argument("--twin-steps", type=float, nargs="+", default=TWIN_STEPS)
    p.add_argument("--liggghts-steps", type=float, nargs="+", default=LIGGGHTS_STEPS)
    p.add_argument("--twin-set", action="append", default=[], metavar="KEY=VALUE",
                   help="a further scene override for every twin run (repeatable), e.g. "
                   "contact.solver_iterations=512 for a solve that converges")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--cores", type=int, nargs="+", default=[1, 2])
    p.add_argument("--stretch", type=float, default=0.01, help="timed sim time per round, s")
    p.add_argument("--timing-warmup", type=float, default=0.04,
                   help="sim time before the timed stretch (LIGGGHTS), or of the twin's checkpoint, s")
    a = p.parse_args()
    {"accuracy": accuracy, "timing": timing, "report": report}[a.phase](a)


if __name__ == "__main__":
    main()
