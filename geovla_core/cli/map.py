"""``geovla map info FILE`` and ``geovla map plot FILE -o map.png``."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("map", help="inspect road maps (CommonRoad, Lanelet2, OpenDRIVE, ...)")
    sub = p.add_subparsers(dest="map_command", metavar="ACTION", required=True)
    info = sub.add_parser("info", help="format, lanes, intersections, total lane length, extent")
    info.add_argument("file", help="map file")
    info.add_argument("--source", help="map source to use (default: chosen by suffix and content)")
    info.add_argument("--json", action="store_true", help="print machine-readable JSON")
    info.set_defaults(func=run_info)
    plot = sub.add_parser("plot", help="draw lanes, boundaries by line type and intersections to an image")
    plot.add_argument("file", help="map file")
    plot.add_argument("-o", "--output", default="map.png", help="image to write (png, svg, pdf; default map.png)")
    plot.add_argument("--source", help="map source to use")
    plot.add_argument("--dpi", type=int, default=150)
    plot.add_argument("--ids", action="store_true", help="label lanes with their ids")
    plot.set_defaults(func=run_plot)


def run_info(args: argparse.Namespace) -> int:
    from geovla_core.maps import load_map, load_tracks
    from geovla_core.maps.summary import summarize

    rmap = load_map(args.file, args.source)
    tracks = load_tracks(args.file, args.source)
    info = summarize(rmap, tracks)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    x0, y0, x1, y1 = info["extent"]
    print(f"{info['file']}")
    print(f"  name:              {info['name']}")
    print(f"  format:            {info['format']}")
    print(f"  lanes:             {info['lanes']} ({info['drivable_lanes']} drivable, {info['lanes_in_intersections']} in intersections)")
    print(f"  intersections:     {info['intersections']}" + (f" ({', '.join(info['intersection_kinds'])})" if info["intersection_kinds"] else ""))
    print(f"  crosswalks:        {info['crosswalks']}")
    print(f"  areas:             {info['areas']}")
    print(f"  road boundaries:   {info['boundaries']}")
    print(f"  total lane length: {info['total_lane_length_m']:.1f} m")
    print(f"  extent:            x {x0:.1f} .. {x1:.1f}, y {y0:.1f} .. {y1:.1f} ({x1 - x0:.1f} m x {y1 - y0:.1f} m)")
    print(f"  line types:        {', '.join(f'{k} {v}' for k, v in info['line_types'].items())}")
    if info["speed_limits_mps"]:
        print(f"  speed limits:      {', '.join(f'{v:.1f}' for v in info['speed_limits_mps'])} m/s")
    print(f"  logged tracks:     {info['tracks']}")
    return 0


def run_plot(args: argparse.Namespace) -> int:
    from geovla_core.maps import load_map
    from geovla_core.maps.plot import plot_map

    if args.dpi <= 0:
        from geovla_core.errors import ConfigError

        raise ConfigError(f"--dpi must be positive, got {args.dpi}")
    rmap = load_map(args.file, args.source)
    out = plot_map(rmap, args.output, dpi=args.dpi, label_ids=args.ids)
    print(f"wrote {out}")
    return 0
