"""Command line of the Python client: ``python -m stereoflow_client watch`` prints one line per
published flow summary (or flow frame, with ``--points``), ``status`` prints the daemon's status.

    python -m stereoflow_client watch [--pub EP] [--count N] [--timeout S] [--points] [--json]
    python -m stereoflow_client status [--control EP] [--json]

Exit status: 0 on success, 1 when the daemon did not answer or published nothing within the
timeout, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Dict, List, Optional

from google.protobuf import json_format

from .arrays import points_array
from .client import (DEFAULT_CONTROL, DEFAULT_PUB, TOPIC_FRAME, TOPIC_SUMMARY, Client,
                     StereoflowError, Subscriber)


def summary_fields(topic: str, msg: Any) -> Dict[str, Any]:
    """One published message as a flat dict: sequence, flow, counts, average (metres), width;
    with the points' count and their mean z when the message is a flow frame."""
    s = msg.summary
    out: Dict[str, Any] = {"topic": topic, "sequence": msg.header.sequence,
                           "t_left_ns": msg.header.t_left_ns, "flow": bool(s.flow),
                           "n_points": s.n_points, "n_points_avg": s.n_points_avg}
    if s.flow and s.n_points_avg > 0:
        out.update(avg=[s.avg.x, s.avg.y, s.avg.z], width_m=s.width_m, length_m=s.length_m)
    d = s.flow_dynamics  # the stream model
    out["fit"] = d.fit
    if d.landing_valid:
        p = d.landing_point
        out.update(landing=[p.x, p.y, p.z], landing_sigma_m=d.landing_sigma_m,
                   landing_plane=d.landing_plane)
    if d.speed_source not in ("", "none"):
        out.update(flow_speed_mps=d.flow_speed_mps, speed_source=d.speed_source)
    if topic == TOPIC_FRAME:
        pts = points_array(msg.points)
        out["points"] = len(pts)
        if len(pts):
            out["points_mean_z"] = float(pts["z"].mean())
    return out


def format_line(d: Dict[str, Any]) -> str:
    """A watch line for a terminal."""
    line = f"#{d['sequence']:<7} flow={'yes' if d['flow'] else 'no ':3} points={d['n_points']:<5}"
    if "avg" in d:
        x, y, z = d["avg"]
        line += f" avg=({x:+.4f}, {y:+.4f}, {z:+.4f}) m width={d['width_m'] * 1000:.1f} mm"
    if "landing" in d:
        x, y, z = d["landing"]
        line += f" land=({x:+.4f}, {y:+.4f}, {z:+.4f}) m"
    if "flow_speed_mps" in d:
        line += f" v={d['flow_speed_mps']:.2f} m/s"
    if "points" in d:
        line += f" blob={d['points']}"
    return line


def cmd_watch(args: argparse.Namespace) -> int:
    topic = TOPIC_FRAME if args.points else TOPIC_SUMMARY
    received = 0
    with Subscriber(args.pub, topics=(topic,)) as sub:
        while args.count == 0 or received < args.count:
            got = sub.recv(timeout_s=args.timeout)
            if got is None:
                print(f"stereoflow_client: nothing published on {args.pub} ({topic}) within "
                      f"{args.timeout:g} s", file=sys.stderr)
                return 1
            d = summary_fields(*got)
            print(json.dumps(d) if args.json else format_line(d), flush=True)
            received += 1
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    try:
        st = Client(args.pub, args.control, timeout_s=args.timeout).status()
    except StereoflowError as e:
        print(f"stereoflow_client: status: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json_format.MessageToJson(st, preserving_proto_field_name=True))
    else:
        for key, value in json_format.MessageToDict(st, preserving_proto_field_name=True).items():
            print(f"{key}: {json.dumps(value) if isinstance(value, (dict, list)) else value}")
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m stereoflow_client",
                                 description="stereoflowd from Python: watch its flow, ask its "
                                             "status.")
    sub = ap.add_subparsers(dest="command", required=True)
    w = sub.add_parser("watch", help="print one line per published flow summary")
    w.add_argument("--pub", default=DEFAULT_PUB, help=f"the daemon's PUB endpoint ({DEFAULT_PUB})")
    w.add_argument("--count", type=int, default=0, help="stop after N messages (0: never)")
    w.add_argument("--timeout", type=float, default=5.0,
                   help="give up when nothing arrives for this long (s, default 5)")
    w.add_argument("--points", action="store_true",
                   help="subscribe to the flow frames (with their points) instead of summaries")
    w.add_argument("--json", action="store_true", help="one JSON object per line")
    w.set_defaults(run=cmd_watch)
    s = sub.add_parser("status", help="print the daemon's status")
    s.add_argument("--pub", default=DEFAULT_PUB, help=f"the daemon's PUB endpoint ({DEFAULT_PUB})")
    s.add_argument("--control", default=DEFAULT_CONTROL,
                   help=f"the daemon's control endpoint ({DEFAULT_CONTROL})")
    s.add_argument("--timeout", type=float, default=2.0, help="reply timeout (s, default 2)")
    s.add_argument("--json", action="store_true", help="pretty-printed JSON")
    s.set_defaults(run=cmd_status)
    return ap


def main(argv: Optional[List[str]] = None) -> int:
    args = parser().parse_args(argv)
    if getattr(args, "count", 0) < 0:
        parser().error("--count must be >= 0")
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
