#!/usr/bin/env python3
"""Plots a CSV written by record_summaries.py: the average flow position (x, y, z) and the
number of points over time, with the no-flow updates left as gaps. Needs matplotlib (Debian:
python3-matplotlib); writes a PNG, no display needed.

    plot_summaries.py SUMMARIES.csv OUT.png
"""

import argparse
import csv
import sys

import numpy as np


def load(path):
    """The CSV's columns as numpy arrays (NaN where the row has no average)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"plot_summaries: {path} has no rows")

    def column(name):
        return np.array([float(r[name]) if r[name] != "" else np.nan for r in rows])

    t = column("t_left_ns")
    return {"t_s": (t - t[0]) * 1e-9, "x": column("avg_x"), "y": column("avg_y"),
            "z": column("avg_z"), "n": column("n_points")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", help="a CSV of record_summaries.py")
    ap.add_argument("out", help="the PNG to write")
    args = ap.parse_args(argv)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("plot_summaries: matplotlib is not installed (apt install python3-matplotlib)",
              file=sys.stderr)
        return 1
    d = load(args.csv)
    fig, (ax_pos, ax_n) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for key, colour in (("x", "tab:red"), ("y", "tab:green"), ("z", "tab:blue")):
        ax_pos.plot(d["t_s"], d[key] * 1000.0, color=colour, label=key)
    ax_pos.set_ylabel("average flow position (mm)")
    ax_pos.legend(loc="upper right")
    ax_n.plot(d["t_s"], d["n"], color="black")
    ax_n.set_ylabel("flow points")
    ax_n.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"plot_summaries: {len(d['t_s'])} updates -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
