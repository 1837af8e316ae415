#!/usr/bin/env python3
"""Records stereoflowd's flow summaries to CSV, for learning flow dynamics offline.

    record_summaries.py OUT.csv [--seconds N] [--pub EP] [--control EP]
                        [--roi-cone apex_x,apex_y,apex_z,axis_x,axis_y,axis_z,half_angle_deg,length_m]

One row per stereo update: sequence, capture times, flow, point counts, average position,
principal axis, width and length (world frame, metres; empty averages when there is no flow).
Gaps in `sequence` are updates this subscriber missed.
"""

import argparse
import csv
import sys
import time

from stereoflow_client import DEFAULT_CONTROL, DEFAULT_PUB, Client, StereoflowError, cone

COLUMNS = ["sequence", "t_left_ns", "t_right_ns", "roi_version", "flow", "n_points",
           "n_points_avg", "avg_x", "avg_y", "avg_z", "axis_x", "axis_y", "axis_z", "width_m",
           "length_m"]


def row(msg):
    h, s = msg.header, msg.summary
    has_avg = s.flow and s.n_points_avg > 0
    avg = [s.avg.x, s.avg.y, s.avg.z] if has_avg else ["", "", ""]
    axis = [s.principal_axis.x, s.principal_axis.y, s.principal_axis.z] if has_avg else ["", "", ""]
    return [h.sequence, h.t_left_ns, h.t_right_ns, h.roi_version, int(s.flow), s.n_points,
            s.n_points_avg, *avg, *axis, s.width_m if has_avg else "", s.length_m if has_avg else ""]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="CSV file to write")
    ap.add_argument("--seconds", type=float, default=10.0, help="how long to record")
    ap.add_argument("--pub", default=DEFAULT_PUB, help="the daemon's PUB endpoint")
    ap.add_argument("--control", default=DEFAULT_CONTROL, help="the daemon's control endpoint")
    ap.add_argument("--roi-cone", help="set this ROI cone first (8 comma-separated numbers)")
    args = ap.parse_args(argv)

    client = Client(args.pub, args.control, timeout_s=2.0)
    if args.roi_cone:
        v = [float(x) for x in args.roi_cone.split(",")]
        if len(v) != 8:
            ap.error("--roi-cone needs 8 numbers")
        try:
            version = client.set_roi(cones=[cone(v[0:3], v[3:6], v[6], v[7])])
        except StereoflowError as e:
            print(f"record_summaries: set_roi: {e}", file=sys.stderr)
            return 1
        print(f"roi version {version}")

    n = 0
    with client.subscribe(["flow.summary"]) as sub, open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            m = sub.recv(timeout_s=min(0.5, max(0.0, end - time.monotonic())))
            if m is None:
                continue
            w.writerow(row(m[1]))
            n += 1
    print(f"wrote {n} summaries to {args.out} ({sub.gaps} missed)")
    return 0 if n > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
