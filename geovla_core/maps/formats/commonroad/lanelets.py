"""CommonRoad lanelet network -> :class:`geovla_core.maps.RoadMap`."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import shapely
from lxml import etree
from shapely.errors import GEOSException

from geovla_core.maps import (
    Crosswalk,
    Intersection,
    Lane,
    LaneBoundary,
    LineType,
    MapError,
    MapWarning,
    RoadMap,
)
from geovla_core.maps.geometry import centerline_from_bounds
from geovla_core.maps.model import polygonal

from .xmlutil import ctx, parse, points, ref, text_float

__all__ = ["LINE_MARKINGS", "NOT_DRIVABLE", "read_roadmap"]

LINE_MARKINGS: dict[str, LineType] = {
    "solid": LineType.SOLID,
    "broad_solid": LineType.SOLID,
    "dashed": LineType.DASHED,
    "broad_dashed": LineType.DASHED,
    "dashed_dashed": LineType.DASHED,
    "solid_solid": LineType.SOLID,
    "solid_dashed": LineType.SOLID,
    "dashed_solid": LineType.DASHED,
    "no_marking": LineType.VIRTUAL,
    "curb": LineType.CURB,
    "lowered_curb": LineType.CURB,
    "unknown": LineType.UNKNOWN,
}
NOT_DRIVABLE = frozenset({"sidewalk", "crosswalk", "bicyclelane", "border", "parking", "restricted", "busstop"})
#: CommonRoad traffic-sign ids that give a maximum speed in ``additionalValue`` (m/s)
MAX_SPEED_SIGNS = frozenset({"274", "R2-1", "r301", "274.1"})
TOP_LEVEL = frozenset({
    "location", "scenarioTags", "lanelet", "trafficSign", "trafficLight", "intersection", "staticObstacle",
    "dynamicObstacle", "environmentObstacle", "phantomObstacle", "obstacle", "planningProblem",
})
LANELET_CHILDREN = frozenset({
    "leftBound", "rightBound", "predecessor", "successor", "adjacentLeft", "adjacentRight", "stopLine",
    "laneletType", "userOneWay", "userBidirectional", "trafficSignRef", "trafficLightRef", "speedLimit",
})
BOUND_CHILDREN = frozenset({"point", "lineMarking"})


class _Unknown:
    """Collects unknown element tags (with the first place seen) for a single warning per file."""

    def __init__(self, path: Path) -> None:
        self.path, self.seen = path, {}

    def check(self, elem: etree._Element, allowed: frozenset[str], where: str) -> None:
        for child in elem:
            if isinstance(child.tag, str) and child.tag not in allowed and child.tag not in self.seen:
                self.seen[child.tag] = f"{where} line {child.sourceline}"

    def warn(self) -> None:
        if self.seen:
            listed = "; ".join(f"<{t}> in {w}" for t, w in self.seen.items())
            warnings.warn(f"{self.path}: skipped unknown CommonRoad elements: {listed}", MapWarning, stacklevel=4)


def _bound(elem: etree._Element | None, where: str, side: str, unknown: _Unknown) -> tuple[np.ndarray, LineType]:
    if elem is None:
        raise MapError(f"{where}: missing <{side}>")
    unknown.check(elem, BOUND_CHILDREN, f"{where} <{side}>")
    pts = points(elem, f"{where} <{side}>")
    if len(pts) < 2:
        raise MapError(f"{where}: <{side}> needs at least 2 points, has {len(pts)}")
    mark = elem.findtext("lineMarking")
    if mark is None:
        return pts, LineType.UNKNOWN
    mark = mark.strip()
    if mark not in LINE_MARKINGS:
        warnings.warn(f"{where}: unknown lineMarking {mark!r} read as unknown", MapWarning, stacklevel=3)
    return pts, LINE_MARKINGS.get(mark, LineType.UNKNOWN)


def _speed_signs(root: etree._Element, path: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    for sign in root.iterfind("trafficSign"):
        where = ctx(path, sign)
        for el in sign.iterfind("trafficSignElement"):
            if (el.findtext("trafficSignID") or "").strip() in MAX_SPEED_SIGNS and el.find("additionalValue") is not None:
                v = text_float(el.find("additionalValue"), where, "additionalValue")
                if v > 0:
                    out[sign.get("id", "")] = v
    return out


def _lane(elem: etree._Element, path: Path, signs: dict[str, float], unknown: _Unknown) -> Lane:
    lid = elem.get("id")
    if lid is None or not lid.strip():
        raise MapError(f"{path}: <lanelet> without id (line {elem.sourceline})")
    where = ctx(path, elem)
    unknown.check(elem, LANELET_CHILDREN, where)
    left, lt = _bound(elem.find("leftBound"), where, "leftBound", unknown)
    right, rt = _bound(elem.find("rightBound"), where, "rightBound", unknown)
    if len(left) == len(right):
        center = 0.5 * (left + right)  # CommonRoad pairs the bound vertices (commonroad-io does the same)
    else:
        center = centerline_from_bounds(left, right)
    types = [(t.text or "").strip() for t in elem.iterfind("laneletType") if (t.text or "").strip()]
    speed = elem.find("speedLimit")
    speed_limit = text_float(speed, where, "speedLimit") if speed is not None else None
    if speed_limit is None:
        found = [signs[ref(r, where)] for r in elem.iterfind("trafficSignRef") if ref(r, where) in signs]
        speed_limit = min(found) if found else None
    if speed_limit is not None and speed_limit <= 0:
        raise MapError(f"{where}: speed limit must be positive, got {speed_limit}")
    neighbours = {}
    for side in ("adjacentLeft", "adjacentRight"):
        adj = elem.find(side)
        if adj is not None:
            direction = (adj.get("drivingDir") or "same").strip()
            if direction not in ("same", "opposite"):
                raise MapError(f"{where}: <{side}> drivingDir must be same or opposite, got {direction!r}")
            neighbours[side] = (ref(adj, where), direction == "same")
    attrs = {"lanelet_types": types, "xml_line": elem.sourceline}
    lights = [ref(r, where) for r in elem.iterfind("trafficLightRef")]
    if lights:
        attrs["traffic_lights"] = lights
    stop = elem.find("stopLine")
    if stop is not None:
        sp = points(stop, f"{where} <stopLine>")
        attrs["stop_line"] = sp if len(sp) >= 2 else np.vstack([left[-1], right[-1]])
    low = {t.lower() for t in types}
    try:
        return Lane(
            id=lid.strip(),
            centerline=center,
            left=LaneBoundary(left, lt),
            right=LaneBoundary(right, rt),
            speed_limit=speed_limit,
            lane_type=types[0] if types else "unknown",
            predecessors=[ref(r, where) for r in elem.iterfind("predecessor")],
            successors=[ref(r, where) for r in elem.iterfind("successor")],
            left_neighbor=neighbours.get("adjacentLeft", (None, True))[0],
            left_same_direction=neighbours.get("adjacentLeft", (None, True))[1],
            right_neighbor=neighbours.get("adjacentRight", (None, True))[0],
            right_same_direction=neighbours.get("adjacentRight", (None, True))[1],
            in_intersection="intersection" in low,
            drivable=not (low & NOT_DRIVABLE),
            attributes=attrs,
        )
    except ValueError as exc:
        raise MapError(f"{where}: {exc}") from None


def _intersections(root: etree._Element, path: Path, lanes: dict[str, Lane]) -> list[Intersection]:
    out = []
    for inter in root.iterfind("intersection"):
        iid = inter.get("id")
        if iid is None:
            continue  # the <intersection/> scenario tag has no id and lives in scenarioTags anyway
        where = ctx(path, inter)
        members: list[str] = []
        arms: list[tuple[str, ...]] = []
        incomings = {}
        for inc in inter.iterfind("incoming"):
            w = ctx(path, inc, owner=f"intersection {iid}")
            arm = tuple(ref(r, w) for r in inc.iterfind("incomingLanelet"))
            turns = {t: [ref(r, w) for r in inc.iterfind(f"successors{t.capitalize()}")] for t in ("left", "straight", "right")}
            for turn, ids in turns.items():
                for lid in ids:
                    if lid not in lanes:
                        raise MapError(f"{w}: successors{turn.capitalize()} lanelet {lid!r} does not exist")
                    lanes[lid].attributes.setdefault("turn", turn)
                    if lid not in members:
                        members.append(lid)
            if arm:
                arms.append(arm)
            incomings[inc.get("id", str(len(incomings)))] = {"incoming": list(arm), **turns}
        crossings = [ref(r, where) for c in inter.iterfind("crossing") for r in c.iterfind("crossingLanelet")]
        out.append(Intersection(iid, tuple(members), None, tuple(arms), {"incomings": incomings, "crossings": crossings}))
    return out


def read_roadmap(path: str | Path) -> RoadMap:
    """Read the lanelet network, traffic signs (speed limits) and intersections of a CommonRoad file."""
    path = Path(path)
    root = parse(path)
    version = root.get("commonRoadVersion", "unknown")
    unknown = _Unknown(path)
    unknown.check(root, TOP_LEVEL, "<commonRoad>")
    signs = _speed_signs(root, path)
    lanes: dict[str, Lane] = {}
    for elem in root.iterfind("lanelet"):
        lane = _lane(elem, path, signs, unknown)
        if lane.id in lanes:
            raise MapError(f"{ctx(path, elem)}: duplicate lanelet id {lane.id}")
        lanes[lane.id] = lane
    if not lanes:
        raise MapError(f"{path}: CommonRoad file has no <lanelet> elements")
    inters = _intersections(root, path, lanes)
    for inter in inters:
        _extend_members(inter, lanes)
    crosswalk_ids = {c for i in inters for c in i.attributes["crossings"]}
    crosswalk_ids |= {lid for lid, lane in lanes.items() if "crosswalk" in {t.lower() for t in lane.attributes["lanelet_types"]}}
    for lid in crosswalk_ids:
        if lid not in lanes:
            raise MapError(f"{path}: crossing lanelet {lid!r} does not exist")
        lanes[lid].drivable = False
    _assign_roads(lanes)
    unknown.warn()
    try:
        crosswalks = [Crosswalk(lid, polygonal(lanes[lid].polygon)) for lid in sorted(crosswalk_ids)]
        return RoadMap(
            name=root.get("benchmarkID") or path.stem,
            source_format=f"commonroad-{version}",
            source_path=str(path),
            lanes=lanes,
            intersections=inters,
            crosswalks=crosswalks,
            metadata={"commonroad_version": version, "time_step": root.get("timeStepSize"),
                      "author": root.get("author"), "source": root.get("source")},
        )
    except (GEOSException, ValueError) as exc:
        raise MapError(f"{path}: invalid geometry: {exc}") from None


INSIDE_SHARE = 0.6


def _extend_members(inter: Intersection, lanes: dict[str, Lane]) -> None:
    """Add the lanelets that lie inside the junction but are not listed in it.

    CommonRoad lists only the first lanelet after each incoming (successorsLeft/Straight/Right);
    maps like USA_Peach split the crossing into several lanelets, so the later ones would look like
    ordinary road. A lanelet joins the intersection (``attributes["inferred_member"] = True``) when at
    least 60 % of its area lies in the convex hull of the listed members and it is not an incoming.
    """
    if not inter.lane_ids:
        return
    hull = shapely.convex_hull(shapely.union_all([lanes[i].polygon for i in inter.lane_ids]))
    skip = set(inter.lane_ids) | {p for arm in inter.incoming for p in arm}
    ids = [lid for lid in lanes if lid not in skip and lanes[lid].drivable]
    if not ids:
        return
    polys = np.array([lanes[i].polygon for i in ids], dtype=object)
    share = shapely.area(shapely.intersection(polys, hull)) / np.maximum(shapely.area(polys), 1e-12)
    extra = [lid for lid, f in zip(ids, share) if f >= INSIDE_SHARE]
    for lid in extra:
        lanes[lid].attributes["inferred_member"] = True
    inter.lane_ids = inter.lane_ids + tuple(extra)


def _assign_roads(lanes: dict[str, Lane]) -> None:
    """``road_id`` = connected component over lateral adjacency (both directions), named by its
    smallest lanelet id: the lanelets side by side across one road."""
    parent = {lid: lid for lid in lanes}

    def find(a: str) -> str:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for lid, lane in lanes.items():
        for nb in (lane.left_neighbor, lane.right_neighbor):
            if nb is not None and nb in lanes:
                ra, rb = find(lid), find(nb)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    for lid, lane in lanes.items():
        lane.road_id = find(lid)

