"""OpenDRIVE file -> :class:`geovla_core.maps.RoadMap`.

Each lane of each lane section becomes one :class:`Lane` with id ``"<road>:<section>:<lane>"``
(e.g. ``"0:0:-1"``), sampled every ``resolution`` metres along the reference line, its centerline at
the mid offset between its borders, oriented in its driving direction. Drivable lane types
(``driving``, ``entry``/``exit``, ramps, ...) are drivable lanes; sidewalks, shoulders, parking and
the like are kept as non-drivable lanes; ``none``/``border``/``median``/``curb`` lanes are not lanes.

Line types of a lane boundary come from the road mark of that border (``solid``/``solid solid`` ->
solid, ``broken``/``broken broken``/``botts dots`` -> dashed, mixed ``solid broken`` -> solid (the
conservative reading), ``curb`` -> curb, ``edge``/``grass`` -> road border, ``none`` -> virtual). An
unmarked outer border with no drivable lane beyond is a curb when a sidewalk (or curb lane) lies
beyond it, possibly behind border strips, and a road border otherwise. When marks change along a section, the one covering most of it is used.

Roads inside a junction (``junction != -1``) give lanes with ``in_intersection`` and one
:class:`Intersection` per junction (member lanes, incoming lanes per incoming road; its polygon
is the union of its lanes, filled in by the map). Objects of type ``crosswalk`` become
:class:`Crosswalk` polygons (:mod:`geovla_core.maps.formats.opendrive.objects`).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from geovla_core.errors import MapError
from geovla_core.maps import (
    Intersection,
    Lane,
    LaneBoundary,
    LineType,
    MapWarning,
    RoadMap,
)
from geovla_core.maps.formats.opendrive._xml import Ctx, parse_root
from geovla_core.maps.limits import check_lane_length
from geovla_core.maps.formats.opendrive.objects import read_crosswalks
from geovla_core.maps.formats.opendrive.roads import (
    KEPT_TYPES,
    RoadRec,
    SectionRec,
    dominant_mark,
    read_road,
    sample_section,
)
from geovla_core.maps.formats.opendrive.topology import (
    Connection,
    check_references,
    collect_contacts,
    forward,
    lateral_neighbours,
    orient,
)

__all__ = ["lane_key", "read_opendrive"]

_MARKS = {
    "solid": LineType.SOLID,
    "solid solid": LineType.SOLID,
    "solid broken": LineType.SOLID,
    "broken solid": LineType.SOLID,
    "broken": LineType.DASHED,
    "broken broken": LineType.DASHED,
    "botts dots": LineType.DASHED,
    "curb": LineType.CURB,
    "edge": LineType.ROAD_BORDER,
    "grass": LineType.ROAD_BORDER,
    "none": LineType.VIRTUAL,
    "custom": LineType.UNKNOWN,
}
_MIN_WIDTH = 0.01  # m: a lane narrower than this everywhere is a placeholder, not a lane
_TAPER_WIDTH = 0.1  # m: a lane end narrower than this is a taper (the lane opens or closes there)


def lane_key(road_id: str, section: int, lane_id: int) -> str:
    """The map id of lane ``lane_id`` in section ``section`` of road ``road_id``."""
    return f"{road_id}:{section}:{lane_id}"


def _warn(ctx: Ctx, msg: str) -> None:
    warnings.warn(f"{ctx.path}: {msg}", MapWarning, stacklevel=4)


def _connections(root, ctx: Ctx) -> tuple[set[str], list[Connection]]:
    ids: set[str] = set()
    conns: list[Connection] = []
    for j in root.iterfind("junction"):
        jid = ctx.text(j, "id", "junction")
        if jid in ids:
            raise ctx.error(j, f"junction {jid}", "duplicate junction id")
        ids.add(jid)
        for c in j.iterfind("connection"):
            owner = f"junction {jid}"
            other = c.get("connectingRoad") or c.get("linkedRoad")
            if other is None:
                raise ctx.error(c, owner, "connection has neither connectingRoad nor linkedRoad")
            cp = ctx.text(c, "contactPoint", owner, "start")
            if cp not in ("start", "end"):
                raise ctx.error(c, owner, f"unknown contactPoint {cp!r}")
            links = tuple((ctx.integer(ll, "from", owner), ctx.integer(ll, "to", owner)) for ll in c.iterfind("laneLink"))
            conns.append(Connection(jid, c.get("id", "?"), ctx.text(c, "incomingRoad", owner), other.strip(), cp, links, c.sourceline))
    return ids, conns


def _beyond(sec: SectionRec, lid: int, side: int) -> str | None:
    """What lies outside lane ``lid``: None if a drivable lane, ``"sidewalk"`` if a sidewalk or curb
    lane comes (possibly behind border strips) before anything drivable, else ``"none"``."""
    k = lid + side
    while k in sec.lanes:
        kind = sec.lanes[k].lane_type.lower()
        if sec.lanes[k].drivable:
            return None if k == lid + side else "none"
        if kind in ("sidewalk", "curb"):
            return "sidewalk"
        k += side
    return "none"


def _line_type(mark: str | None, outer_beyond: str | None) -> LineType:
    """Line type of a border from its dominant road mark and the type of the lane beyond it."""
    lt = _MARKS.get(mark, LineType.UNKNOWN) if mark is not None else LineType.VIRTUAL
    if lt is LineType.VIRTUAL and outer_beyond is not None:
        return LineType.CURB if outer_beyond == "sidewalk" else LineType.ROAD_BORDER
    return lt


def _speed(road: RoadRec, sec: SectionRec, lane) -> float | None:
    if lane.speeds:
        return lane.speeds[0][1]
    active = [v for s, v in road.speeds if s <= sec.s0 + 1e-6]
    return active[-1] if active else (road.speeds[0][1] if road.speeds else None)


def _link_tapers(kept: dict, widths: dict, succ: dict, pred: dict) -> None:
    """Splits and merges: OpenDRIVE draws a lane that opens (closes) by a width tapering from (to)
    zero with no predecessor (successor). Such a lane branches off the same-direction neighbour it
    is attached to, so it inherits that neighbour's predecessors (successors): the lane before the
    taper then has two successors (a split), the lane after it two predecessors (a merge), as in
    lanelet-based formats. Marked in ``attributes["opens_from"]`` / ``["closes_into"]``."""
    key_of = {lane_key(*k): k for k in kept}
    for key, rec in kept.items():
        if not rec["drivable"]:
            continue
        w0, w1 = widths[key]
        for at_start, w, own, other in ((True, w0, pred, succ), (False, w1, succ, pred)):
            if own[key] or w > _TAPER_WIDTH:
                continue
            cands = [
                rec[f"{side}_neighbor"] for side in ("left", "right")
                if rec.get(f"{side}_neighbor") is not None and rec.get(f"{side}_same_direction", True)
            ]  # fmt: skip
            cands.sort(key=lambda nb: abs(key_of[nb][2]) > abs(key[2]))  # the inner neighbour first
            for nb in cands:
                nkey = key_of[nb]
                links = own[nkey]
                if not links:
                    continue
                me = lane_key(*key)
                for ref in links:
                    rk = key_of[ref]
                    own[key].append(ref)
                    if me not in other[rk]:
                        other[rk].append(me)
                rec["attributes"]["opens_from" if at_start else "closes_into"] = nb
                break


def _check_budget(roads: dict[str, RoadRec], ctx: Ctx) -> None:
    """Before sampling anything: the lane length the file asks for is bounded (see maps.limits), and a lane
    section that starts beyond its road's end (it would silently give no lanes) is named."""
    total = 0.0
    for road in roads.values():
        for sec in road.sections:
            if sec.s1 - sec.s0 <= 1e-6 and any(i != 0 for i in sec.lanes):
                _warn(ctx, f"road {road.id}, laneSection {sec.index}: starts at or beyond the road's end "
                           f"(length {road.ref.length:g} m); its lanes are dropped")
            total += (sec.s1 - sec.s0) * sum(1 for i in sec.lanes if i != 0)
    check_lane_length(ctx.path, total, f"{len(roads)} roads")


def read_opendrive(path: Path, resolution: float = 0.5) -> RoadMap:
    """Read ``path`` into a :class:`RoadMap` (see the module docstring for the mapping)."""
    if not resolution > 0:
        raise ValueError(f"resolution must be positive, got {resolution}")
    ctx = Ctx(Path(path))
    root = parse_root(ctx.path)
    roads: dict[str, RoadRec] = {}
    crosswalks = []
    for road_el in root.iterfind("road"):
        road = read_road(road_el, ctx)
        if road.id in roads:
            raise ctx.error(road_el, f"road {road.id}", "duplicate road id")
        roads[road.id] = road
        crosswalks += read_crosswalks(road_el, road, ctx)
    if not roads:
        raise MapError(f"{ctx.path}: no <road> elements")
    junction_ids, connections = _connections(root, ctx)
    check_references(roads, junction_ids, connections, ctx)
    _check_budget(roads, ctx)

    # -- geometry: one Lane per kept lane of each section ------------------------------------------
    kept: dict[tuple[str, int, int], dict] = {}
    widths: dict[tuple[str, int, int], tuple[float, float]] = {}  # width at the driving start / end
    for road in roads.values():
        for sec in road.sections:
            geo = sample_section(road, sec, resolution, ctx)
            if geo is None:
                continue
            for k in sorted(geo.clamped):
                _warn(ctx, f"road {road.id}, laneSection {sec.index}, lane {k}: negative width clamped to 0")
            drivable_ids = {i for i, ln in sec.lanes.items() if i != 0 and ln.drivable}
            for lid, lane in sec.lanes.items():
                if lid == 0 or not (lane.drivable or lane.lane_type.lower() in KEPT_TYPES):
                    continue
                t_in, t_out = geo.t[lid]
                if float(np.max(np.abs(t_out - t_in))) < _MIN_WIDTH:
                    if lane.drivable:
                        _warn(ctx, f"road {road.id}, laneSection {sec.index}, lane {lid}: zero width everywhere; lane dropped")
                    drivable_ids.discard(lid)
                    continue
                side = 1 if lid > 0 else -1
                inner_lane = sec.lanes.get(lid - side)
                inner_marks = inner_lane.marks if inner_lane is not None else []
                span = sec.s1 - sec.s0
                beyond_type = _beyond(sec, lid, side)
                lt_out = _line_type(dominant_mark(lane.marks, span), beyond_type)
                lt_in = _line_type(dominant_mark(inner_marks, span), None)
                # border with the larger t is the outer one for left lanes, the inner one for right lanes
                big, small = ((t_out, lt_out), (t_in, lt_in)) if lid > 0 else ((t_in, lt_in), (t_out, lt_out))
                centre = geo.points(0.5 * (t_in + t_out))
                pb, ps = geo.points(big[0]), geo.points(small[0])
                fwd = forward(road, lid)
                try:
                    if fwd:
                        left, right = LaneBoundary(pb, big[1]), LaneBoundary(ps, small[1])
                    else:
                        left, right = LaneBoundary(ps[::-1], small[1]), LaneBoundary(pb[::-1], big[1])
                        centre = centre[::-1]
                except ValueError as exc:
                    raise MapError(f"{ctx.path}: road {road.id}, laneSection {sec.index}, lane {lid}: {exc}") from None
                kept[(road.id, sec.index, lid)] = dict(
                    centerline=centre, left=left, right=right, lane_type=lane.lane_type,
                    speed_limit=_speed(road, sec, lane), drivable=lane.drivable, road_id=road.id,
                    in_intersection=road.in_junction,
                    attributes={"road": road.id, "section": sec.index, "lane": lid, "s0": sec.s0, "s1": sec.s1},
                )  # fmt: skip
                w = np.abs(t_out - t_in)
                widths[(road.id, sec.index, lid)] = (float(w[0]), float(w[-1])) if fwd else (float(w[-1]), float(w[0]))
            for lid in list(drivable_ids):
                if (road.id, sec.index, lid) not in kept:
                    continue
                nb = lateral_neighbours(road, sec.index, lid, drivable_ids)
                rec = kept[(road.id, sec.index, lid)]
                for side in ("left", "right"):
                    if nb[side] is not None and (road.id, sec.index, nb[side][0]) in kept:
                        rec[f"{side}_neighbor"] = lane_key(road.id, sec.index, nb[side][0])
                        rec[f"{side}_same_direction"] = nb[side][1]

    # -- topology ---------------------------------------------------------------------------------
    contacts = collect_contacts(roads, connections, set(kept), ctx)
    edges, problems = orient(roads, contacts)
    for msg in contacts.problems + problems:
        _warn(ctx, msg)
    succ: dict[tuple, list[str]] = {k: [] for k in kept}
    pred: dict[tuple, list[str]] = {k: [] for k in kept}
    for a, b in edges:
        ka, kb = a[:3], b[:3]
        if lane_key(*kb) not in succ[ka]:
            succ[ka].append(lane_key(*kb))
        if lane_key(*ka) not in pred[kb]:
            pred[kb].append(lane_key(*ka))

    _link_tapers(kept, widths, succ, pred)

    lanes = []
    for key, rec in kept.items():
        try:
            lanes.append(Lane(lane_key(*key), predecessors=pred[key], successors=succ[key], **rec))
        except ValueError as exc:
            raise MapError(f"{ctx.path}: road {key[0]}, laneSection {key[1]}, lane {key[2]}: {exc}") from None

    # -- junctions --------------------------------------------------------------------------------
    intersections = []
    for jid in sorted(junction_ids):
        members = [lane_key(*k) for k, r in kept.items() if roads[k[0]].junction == jid and r["drivable"]]
        arms: dict[str, list[str]] = {}
        for a, b in edges:
            if roads[b[0]].junction == jid and roads[a[0]].junction != jid and kept[a[:3]]["drivable"]:
                arms.setdefault(a[0], [])
                if lane_key(*a[:3]) not in arms[a[0]]:
                    arms[a[0]].append(lane_key(*a[:3]))
        if not members:
            _warn(ctx, f"junction {jid}: no drivable connecting lanes; junction skipped")
            continue
        intersections.append(
            Intersection(jid, tuple(members), None, tuple(tuple(v) for _, v in sorted(arms.items())),
                         attributes={"incoming_roads": tuple(sorted(arms))})
        )  # fmt: skip

    header = root.find("header")
    meta = {"roads": len(roads), "junctions": len(junction_ids), "resolution": resolution}
    if header is not None:
        meta.update({k: header.get(k) for k in ("name", "revMajor", "revMinor", "date") if header.get(k) is not None})
        geo_ref = header.findtext("geoReference")
        if geo_ref and geo_ref.strip():
            meta["geo_reference"] = geo_ref.strip()
    return RoadMap(ctx.path.stem, "opendrive", str(ctx.path), lanes, intersections, crosswalks, metadata=meta)
