"""A JSON-friendly summary of a map (what ``geovla map info`` prints)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from geovla_core.maps.junctions import count_arms, junction_kind
from geovla_core.maps.roadmap import RoadMap
from geovla_core.maps.tracks import LoggedTrack

__all__ = ["summarize"]


def summarize(rmap: RoadMap, tracks: Sequence[LoggedTrack] = ()) -> dict[str, Any]:
    lines = Counter()
    for lane in rmap.lanes.values():
        lines[lane.left.line_type.value] += 1
        lines[lane.right.line_type.value] += 1
    kinds = [junction_kind(count_arms(rmap, i)) for i in rmap.intersections]
    return {
        "file": rmap.source_path,
        "name": rmap.name,
        "format": rmap.source_format,
        "lanes": len(rmap.lanes),
        "drivable_lanes": sum(lane.drivable for lane in rmap.lanes.values()),
        "lanes_in_intersections": sum(lane.in_intersection for lane in rmap.lanes.values()),
        "intersections": len(rmap.intersections),
        "intersection_kinds": kinds,
        "crosswalks": len(rmap.crosswalks),
        "areas": len(rmap.areas),
        "boundaries": len(rmap.boundaries),
        "total_lane_length_m": round(rmap.total_lane_length, 3),
        "extent": [round(v, 3) for v in rmap.extent],
        "line_types": dict(sorted(lines.items())),
        "speed_limits_mps": sorted({round(lane.speed_limit, 3) for lane in rmap.lanes.values() if lane.speed_limit}),
        "tracks": len(tracks),
        "track_types": dict(Counter(t.obstacle_type for t in tracks)),
    }
