"""Writes small Lanelet2 OSM maps for the tests from metric coordinates (a local tangent plane)."""

from __future__ import annotations

import math

LAT0, LON0 = 48.137, 11.575  # somewhere the sample map is not (Munich)
M_PER_DEG_LAT = 111_132.0


def latlon(x: float, y: float) -> tuple[float, float]:
    return LAT0 + y / M_PER_DEG_LAT, LON0 + x / (111_320.0 * math.cos(math.radians(LAT0)))


class Osm:
    def __init__(self) -> None:
        self.nodes: list[str] = []
        self.ways: list[str] = []
        self.relations: list[str] = []
        self._next = 1000
        self._at: dict[tuple[float, float], int] = {}

    def _id(self) -> int:
        self._next += 1
        return self._next

    def node(self, x: float, y: float) -> int:
        key = (round(x, 3), round(y, 3))
        if key not in self._at:
            nid = self._id()
            lat, lon = latlon(x, y)
            self.nodes.append(f"<node id='{nid}' lat='{lat:.10f}' lon='{lon:.10f}'/>")
            self._at[key] = nid
        return self._at[key]

    def way(self, points, **tags: str) -> int:
        wid = self._id()
        nds = "".join(f"<nd ref='{self.node(x, y)}'/>" for x, y in points)
        tg = "".join(f"<tag k='{k}' v='{v}'/>" for k, v in tags.items())
        self.ways.append(f"<way id='{wid}'>{nds}{tg}</way>")
        return wid

    def relation(self, members: list[tuple[str, int, str]], **tags: str) -> int:
        rid = self._id()
        mem = "".join(f"<member type='{t}' ref='{r}' role='{role}'/>" for t, r, role in members)
        tg = "".join(f"<tag k='{k.replace('_colon_', ':')}' v='{v}'/>" for k, v in tags.items())
        self.relations.append(f"<relation id='{rid}'>{mem}{tg}</relation>")
        return rid

    def lanelet(self, left: int, right: int, **tags: str) -> int:
        base = {"type": "lanelet", "subtype": "road", "location": "urban", "one_way": "yes"}
        base.update(tags)
        return self.relation([("way", left, "left"), ("way", right, "right")], **base)

    def text(self) -> str:
        body = "\n".join(self.nodes + self.ways + self.relations)
        return f"<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6' generator='geovla-tests'>\n{body}\n</osm>\n"


def two_lane_road() -> tuple[str, dict[str, int]]:
    """A 100 m two-lane one-way road heading east, split at x=50, with a crosswalk and a parking area.

    Lane A (right, y in [-3.5, 0]) and B (left, y in [0, 3.5]) are separated by a dashed line and
    continue as C and D behind x=50 (separated by a virtual line there). A's right bound is a curb,
    B's and D's left bound a solid line, C's right bound a road border.
    """
    o = Osm()
    mid1 = o.way([(0, 0), (25, 0), (50, 0)], type="line_thin", subtype="dashed")
    right1 = o.way([(0, -3.5), (25, -3.5), (50, -3.5)], type="curbstone", subtype="high")
    left1 = o.way([(0, 3.5), (25, 3.5), (50, 3.5)], type="line_thin", subtype="solid")
    mid2 = o.way([(50, 0), (75, 0), (100, 0)], type="virtual")
    right2 = o.way([(50, -3.5), (75, -3.5), (100, -3.5)], type="road_border")
    left2 = o.way([(50, 3.5), (75, 3.5), (100, 3.5)], type="line_thin", subtype="solid")
    ids = {
        "A": o.lanelet(mid1, right1),
        "B": o.lanelet(left1, mid1),
        "C": o.lanelet(mid2, right2),
        "D": o.lanelet(left2, mid2),
    }
    cw_l = o.way([(72, -3.5), (72, 3.5)], type="pedestrian_marking")
    cw_r = o.way([(76, -3.5), (76, 3.5)], type="pedestrian_marking")
    ids["crosswalk"] = o.lanelet(cw_l, cw_r, subtype="crosswalk", one_way="no")
    ring = o.way([(10, 5), (30, 5), (30, 12), (10, 12), (10, 5)], type="curbstone")
    ids["parking"] = o.relation([("way", ring, "outer")], type="multipolygon", subtype="parking")
    return o.text(), ids
