"""Reading ``<road>`` elements: links, lane offset, lane sections, lanes (widths or borders, road
marks, speed, lane links) and sampling their boundaries along the reference line.

Lane geometry follows the standard: a lane's inner border is the outer border of the lane next to
it towards the centre lane (lane 0 sits on the lane-offset line), its outer border is the inner
border plus ``width(ds)`` (``ds`` from the section start plus the record's ``sOffset``), or, for
``<border>`` records, the lane-offset line plus ``border(ds)``. Offsets grow to the left (+t) for
positive lane ids and to the right for negative ones. A lane's ``<roadMark>`` describes its outer
border; the centre lane's marks describe the border between lanes 1 and -1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from lxml import etree

from geovla_core.errors import MapError
from geovla_core.maps.formats.opendrive._xml import Ctx
from geovla_core.maps.formats.opendrive.planview import ReferenceLine, read_plan_view

__all__ = ["LaneRec", "Link", "RoadRec", "SectionGeometry", "SectionRec", "read_road", "sample_section"]

#: lane types that cars drive on; everything else (sidewalk, shoulder, border, ...) is not drivable
DRIVABLE_TYPES = frozenset(
    {"driving", "entry", "exit", "onramp", "offramp", "connectingramp", "slipLane".lower(), "bidirectional"}
)
#: lane types kept in the map as non-drivable lanes (rendered, ignored by ego-road queries)
KEPT_TYPES = frozenset({"sidewalk", "biking", "parking", "shoulder", "stop", "restricted", "walking", "bus", "taxi", "hov"})

_SPEED_UNITS = {"m/s": 1.0, "km/h": 1.0 / 3.6, "mph": 0.44704}


@dataclass(frozen=True)
class Link:
    """A road's ``<predecessor>``/``<successor>``: element type, id and (for roads) contact point."""

    element_type: str
    element_id: str
    contact_point: str | None


@dataclass
class LaneRec:
    road_id: str
    section: int
    lane_id: int
    lane_type: str
    records: list[tuple[float, float, float, float, float]]  # (sOffset, a, b, c, d)
    uses_border: bool
    marks: list[tuple[float, str]]  # (sOffset, type)
    predecessors: list[int]
    successors: list[int]
    speeds: list[tuple[float, float]]  # (sOffset, m/s)
    line: int | None = None

    @property
    def drivable(self) -> bool:
        return self.lane_type.lower() in DRIVABLE_TYPES


@dataclass
class SectionRec:
    index: int
    s0: float
    s1: float
    lanes: dict[int, LaneRec] = field(default_factory=dict)  # including the centre lane 0


@dataclass
class RoadRec:
    id: str
    junction: str
    length: float
    rule: str
    ref: ReferenceLine
    offsets: list[tuple[float, float, float, float, float]]  # (s, a, b, c, d)
    sections: list[SectionRec]
    predecessor: Link | None
    successor: Link | None
    speeds: list[tuple[float, float | None]]  # (s, m/s) from <type><speed>
    name: str = ""

    @property
    def in_junction(self) -> bool:
        return self.junction not in ("-1", "")


def _link(link_el: etree._Element | None, tag: str, owner: str, ctx: Ctx) -> Link | None:
    if link_el is None:
        return None
    found = link_el.findall(tag)
    if not found:
        return None
    if len(found) > 1:
        raise ctx.error(found[1], owner, f"more than one <{tag}> link")
    el = found[0]
    etype = ctx.text(el, "elementType", owner, "road")
    if etype not in ("road", "junction"):
        raise ctx.error(el, owner, f"unknown link elementType {etype!r}")
    eid = ctx.text(el, "elementId", owner)
    cp = el.get("contactPoint")
    if etype == "road":
        if cp is None:
            raise ctx.error(el, owner, f"link to road {eid} without contactPoint")
        cp = cp.strip()
        if cp not in ("start", "end"):
            raise ctx.error(el, owner, f"unknown contactPoint {cp!r}")
    return Link(etype, eid, cp)


def _speed(el: etree._Element, owner: str, ctx: Ctx) -> float | None:
    raw = (el.get("max") or "").strip()
    if raw in ("no limit", "undefined", ""):
        return None
    v = ctx.num(el, "max", owner)
    unit = ctx.text(el, "unit", owner, "m/s")
    if unit not in _SPEED_UNITS:
        raise ctx.error(el, owner, f"unknown speed unit {unit!r}")
    return v * _SPEED_UNITS[unit] if v > 0 else None


def _lane(lane_el: etree._Element, road_id: str, section: int, side: int, ctx: Ctx) -> LaneRec:
    owner = f"road {road_id}, laneSection {section}"
    lid = ctx.integer(lane_el, "id", owner)
    if (side > 0 and lid <= 0) or (side < 0 and lid >= 0) or (side == 0 and lid != 0):
        raise ctx.error(lane_el, owner, f"lane id {lid} on the wrong side of the centre lane")
    owner = f"road {road_id}, laneSection {section}, lane {lid}"
    widths = lane_el.findall("width")
    borders = lane_el.findall("border")
    if widths and borders:
        raise ctx.error(lane_el, owner, "lane has both <width> and <border> records")
    recs = [(ctx.num(w, "sOffset", owner, 0.0), *ctx.poly(w, owner)) for w in (widths or borders)]
    if lid != 0 and not recs:
        raise ctx.error(lane_el, owner, "lane has neither <width> nor <border>")
    recs.sort(key=lambda r: r[0])
    marks = sorted(
        ((ctx.num(m, "sOffset", owner, 0.0), ctx.text(m, "type", owner, "none").lower()) for m in lane_el.findall("roadMark")),
        key=lambda m: m[0],
    )
    link = lane_el.find("link")
    preds = [ctx.integer(p, "id", owner) for p in link.findall("predecessor")] if link is not None else []
    succs = [ctx.integer(p, "id", owner) for p in link.findall("successor")] if link is not None else []
    speeds = []
    for sp in lane_el.findall("speed"):
        v = _speed(sp, owner, ctx)
        if v is not None:
            speeds.append((ctx.num(sp, "sOffset", owner, 0.0), v))
    return LaneRec(
        road_id, section, lid, ctx.text(lane_el, "type", owner, "none"), recs, bool(borders), marks,
        [p for p in preds if p != 0], [s for s in succs if s != 0], sorted(speeds), lane_el.sourceline,
    )  # fmt: skip


def read_road(road_el: etree._Element, ctx: Ctx) -> RoadRec:
    """Read one ``<road>`` (no geometry is sampled yet)."""
    rid = ctx.text(road_el, "id", "road")
    owner = f"road {rid}"
    length = ctx.num(road_el, "length", owner, 0.0)
    rule = ctx.text(road_el, "rule", owner, "RHT").upper()
    if rule not in ("RHT", "LHT"):
        raise ctx.error(road_el, owner, f"unknown traffic rule {rule!r}")
    ref = read_plan_view(road_el, owner, length, ctx)
    link_el = road_el.find("link")
    offsets = sorted(
        ((ctx.num(o, "s", owner, 0.0), *ctx.poly(o, owner)) for o in road_el.findall("lanes/laneOffset")),
        key=lambda o: o[0],
    )
    speeds = []
    for t in road_el.findall("type"):
        sp = t.find("speed")
        if sp is not None:
            speeds.append((ctx.num(t, "s", owner, 0.0), _speed(sp, owner, ctx)))
    section_els = road_el.findall("lanes/laneSection")
    if not section_els:
        raise MapError(f"{ctx.path}: {owner}: no <laneSection>")
    starts = [ctx.num(el, "s", owner) for el in section_els]
    order = sorted(range(len(section_els)), key=lambda i: starts[i])
    sections: list[SectionRec] = []
    for k, i in enumerate(order):
        s0 = min(max(starts[i], 0.0), ref.length)
        s1 = ref.length if k + 1 == len(order) else min(max(starts[order[k + 1]], 0.0), ref.length)
        sec = SectionRec(k, s0, s1)
        for side, tag in ((1, "left"), (0, "center"), (-1, "right")):
            for lane_el in section_els[i].findall(f"{tag}/lane"):
                lane = _lane(lane_el, rid, k, side, ctx)
                if lane.lane_id in sec.lanes:
                    raise ctx.error(lane_el, f"road {rid}, laneSection {k}", f"duplicate lane id {lane.lane_id}")
                sec.lanes[lane.lane_id] = lane
        for side in (1, -1):
            ids = sorted(abs(i) for i in sec.lanes if i * side > 0)
            if ids != list(range(1, len(ids) + 1)):
                raise ctx.error(section_els[i], owner, f"lane ids on one side are not consecutive: {ids}")
        sections.append(sec)
    return RoadRec(
        rid, ctx.text(road_el, "junction", owner, "-1"), length, rule, ref, offsets, sections,
        _link(link_el, "predecessor", owner, ctx), _link(link_el, "successor", owner, ctx), sorted(speeds, key=lambda x: x[0]),
        road_el.get("name", ""),
    )  # fmt: skip


def _piecewise_cubic(records, x: np.ndarray, origin: float = 0.0) -> np.ndarray:
    """Evaluate ``(start, a, b, c, d)`` records at ``x`` (each record applies from its start on)."""
    if not records:
        return np.zeros_like(x)
    starts = np.array([origin + r[0] for r in records])
    idx = np.clip(np.searchsorted(starts, x + 1e-9, side="right") - 1, 0, len(records) - 1)
    coef = np.array([r[1:] for r in records])[idx]
    d = x - starts[idx]
    return coef[:, 0] + d * (coef[:, 1] + d * (coef[:, 2] + d * coef[:, 3]))


@dataclass
class SectionGeometry:
    """Samples of one lane section: ``s``, reference pose, and each lane's (inner, outer) t offsets."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    hdg: np.ndarray
    t: dict[int, tuple[np.ndarray, np.ndarray]]
    clamped: set[int] = field(default_factory=set)  # lanes whose negative width was clamped to 0

    def points(self, t: np.ndarray) -> np.ndarray:
        """Points at lateral offsets ``t`` (positive left of the reference line)."""
        return np.column_stack([self.x - t * np.sin(self.hdg), self.y + t * np.cos(self.hdg)])


def sample_section(road: RoadRec, sec: SectionRec, resolution: float, ctx: Ctx) -> SectionGeometry | None:
    """Sample ``sec`` every ``resolution`` metres (ends included); None for a zero-length section."""
    span = sec.s1 - sec.s0
    if span <= 1e-6:
        return None
    n = max(int(np.ceil(span / resolution)), 1) + 1
    s = np.linspace(sec.s0, sec.s1, n)
    x, y, h = road.ref.evaluate(s)
    base = _piecewise_cubic(road.offsets, s)
    ds = s - sec.s0
    t: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    clamped: set[int] = set()
    for side in (1, -1):
        inner = base
        k = side
        while k in sec.lanes:
            lane = sec.lanes[k]
            val = _piecewise_cubic(lane.records, ds)
            if not np.isfinite(val).all():
                raise MapError(f"{ctx.path}: road {road.id}, laneSection {sec.index}, lane {k}: non-finite width")
            if lane.uses_border:
                outer = base + side * val
            else:
                if (val < -1e-6).any():
                    clamped.add(k)  # negative widths are not allowed: clamp, the caller warns
                outer = inner + side * np.maximum(val, 0.0)
            t[k] = (inner, outer)
            inner = outer
            k += side
    return SectionGeometry(s, x, y, h, t, clamped)


def dominant_mark(marks: list[tuple[float, str]], span: float) -> str | None:
    """The road-mark type covering most of a section of length ``span`` (None if there is none)."""
    if not marks:
        return None
    cover: dict[str, float] = {}
    for i, (s0, kind) in enumerate(marks):
        s1 = marks[i + 1][0] if i + 1 < len(marks) else span
        cover[kind] = cover.get(kind, 0.0) + max(min(s1, span) - max(s0, 0.0), 0.0)
    best = max(cover.items(), key=lambda kv: kv[1])
    return best[0] if best[1] > 0 else marks[-1][1]
