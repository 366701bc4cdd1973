#!/usr/bin/env python3
"""Supporting load and frictional torque of a sheartwin log, through pandas, as a PNG.

    bash tests/mcap/venv.sh      # .venv-mcap: rosbags, rosbags-dataframe, pandas, matplotlib
    .venv-mcap/bin/python examples/mcap/load_torque_pandas.py runs/small.mcap --out load_torque.png

Reads `lid/load_cell` (`wrench.force.z`: supporting load, N; `wrench.torque.z`: frictional
torque, N m) with rosbags' AnyReader and rosbags-dataframe's get_dataframe, and plots both
against sim time (the header stamps). Works on run logs, records and imported traces alike.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display needed
import matplotlib.pyplot as plt  # noqa: E402
from rosbags.dataframe import get_dataframe  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402

KEYS = ["header.stamp.sec", "header.stamp.nanosec", "wrench.force.z", "wrench.torque.z"]


def load_cell_frame(path, namespace="/sheartwin"):
    """The load cell as a DataFrame: sim_time_s, load_n, torque_n_m, indexed (rosbags-dataframe's
    way) by log time as datetimes, sim time 0 being the Unix epoch."""
    with AnyReader([Path(path)]) as reader:
        df = get_dataframe(reader, f"{namespace.rstrip('/')}/lid/load_cell", KEYS)
    # Integer nanoseconds first, then one division: the stamp exactly as the twin wrote it.
    stamp_ns = df["header.stamp.sec"] * 1_000_000_000 + df["header.stamp.nanosec"]
    return df.assign(sim_time_s=stamp_ns / 1e9).rename(
        columns={"wrench.force.z": "load_n", "wrench.torque.z": "torque_n_m"}
    )[["sim_time_s", "load_n", "torque_n_m"]]


def plot(df, out, title):
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5), constrained_layout=True)
    ms = df["sim_time_s"] * 1e3
    top.plot(ms, df["load_n"], color="tab:blue", marker=".", linewidth=1)
    top.set_ylabel("supporting load (N)")
    bottom.plot(ms, df["torque_n_m"], color="tab:red", marker=".", linewidth=1)
    bottom.set_ylabel("frictional torque (N m)")
    bottom.set_xlabel("sim time (ms)")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    top.set_title(title)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="an MCAP log (run, record or imported trace)")
    ap.add_argument("--out", default="load_torque.png", help="the PNG to write")
    ap.add_argument("--namespace", default="/sheartwin")
    args = ap.parse_args()
    df = load_cell_frame(args.log, args.namespace)
    plot(df, args.out, f"{Path(args.log).name}: lid load cell, {len(df)} samples")
    print(df.describe().loc[["count", "mean", "min", "max"]].to_string())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
