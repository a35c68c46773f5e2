"""Crosswalk ``<object>``s of a road -> :class:`Crosswalk` polygons.

An object sits at ``(s, t)`` on its road with heading ``hdg`` relative to the reference line. Its
outline (``<outline>`` or ``<outlines><outline>``) is given by ``<cornerRoad s t>`` (road
coordinates) or ``<cornerLocal u v>`` (the object's own frame); without an outline, ``length`` (along
the object's heading) and ``width`` span a rectangle centred on the object.
"""

from __future__ import annotations

import warnings

import numpy as np
from shapely.geometry import Polygon

from geovla_core.maps import Crosswalk, MapWarning
from geovla_core.maps.formats.opendrive._xml import Ctx
from geovla_core.maps.formats.opendrive.roads import RoadRec

__all__ = ["read_crosswalks"]


def _road_points(road: RoadRec, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    x, y, h = road.ref.evaluate(np.clip(s, 0.0, road.ref.length))
    return np.column_stack([x - t * np.sin(h), y + t * np.cos(h)])


def read_crosswalks(road_el, road: RoadRec, ctx: Ctx) -> list[Crosswalk]:
    out = []
    for obj in road_el.iterfind("objects/object"):
        if (obj.get("type") or "").strip().lower() != "crosswalk":
            continue
        owner = f"road {road.id}, object {obj.get('id', '?')}"
        s, t = ctx.num(obj, "s", owner), ctx.num(obj, "t", owner, 0.0)
        hdg = ctx.num(obj, "hdg", owner, 0.0)
        centre = _road_points(road, np.array([s]), np.array([t]))[0]
        _, _, ref_h = road.ref.evaluate(np.array([min(max(s, 0.0), road.ref.length)]))
        heading = float(ref_h[0]) + hdg
        outline = obj.find("outline")
        if outline is None:
            outline = obj.find("outlines/outline")
        pts: np.ndarray | None = None
        if outline is not None:
            road_c = outline.findall("cornerRoad")
            local_c = outline.findall("cornerLocal")
            if road_c:
                cs = np.array([ctx.num(c, "s", owner) for c in road_c])
                ct = np.array([ctx.num(c, "t", owner) for c in road_c])
                pts = _road_points(road, cs, ct)
            elif local_c:
                uv = np.array([(ctx.num(c, "u", owner), ctx.num(c, "v", owner)) for c in local_c]).reshape(-1, 2)
                pts = _rotate(uv, heading) + centre
        if pts is None:
            length, width = ctx.num(obj, "length", owner, 0.0), ctx.num(obj, "width", owner, 0.0)
            half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) * [length / 2, width / 2]
            pts = _rotate(half, heading) + centre
        poly = Polygon(pts) if len(pts) >= 3 else Polygon()
        if poly.is_empty or poly.area <= 0.0:
            warnings.warn(f"{ctx.path}: {owner}: crosswalk without an area; skipped", MapWarning, stacklevel=3)
            continue
        out.append(Crosswalk(f"{road.id}:{obj.get('id', len(out))}", poly))
    return out


def _rotate(uv: np.ndarray, heading: float) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    return np.column_stack([c * uv[:, 0] - s * uv[:, 1], s * uv[:, 0] + c * uv[:, 1]])
