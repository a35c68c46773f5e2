"""A loaded ``lanelet2.core.LaneletMap`` -> the parts of a :class:`geovla_core.maps.RoadMap`.

* Every lanelet is a :class:`Lane` with id ``"<lanelet id>"``; a lanelet vehicles may drive both ways
  (``one_way=no``) gives a second lane ``"<lanelet id>:inv"`` for the inverted direction. Whether a
  vehicle may drive it (``drivable``) and its speed limit come from Lanelet2's German traffic rules
  for vehicles (only mandatory limits become ``speed_limit``; the 130 km/h advisory speed of
  motorways is kept as ``attributes["advisory_speed"]``).
* Bound line types from the linestring ``type``/``subtype``: ``line_thin``/``line_thick`` with
  ``solid``/``solid_solid`` -> solid, ``dashed``/``dashed_dashed`` -> dashed, ``solid_dashed`` /
  ``dashed_solid`` -> dashed on the side the dashes are on and solid on the other, ``curbstone`` ->
  curb, ``road_border``/``wall``/``fence``/``guard_rail``/``keepout`` -> road border, ``virtual`` ->
  virtual; other markings -> unknown.
* Successors/predecessors and same-direction neighbours come from the Lanelet2 routing graph for
  vehicles (``left``/``right`` where a lane change is allowed, ``adjacentLeft``/``adjacentRight``
  otherwise); opposite-direction neighbours are lanes sharing the same bound linestring as their
  own left (or right) bound.
* Lanelets (or areas) with ``subtype=crosswalk`` are :class:`Crosswalk`; other areas are :class:`Area`
  (``area_type`` = subtype); ``road_border``/``curbstone``/``wall``/``fence``/``guard_rail``
  linestrings are :class:`RoadBoundary`.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon

from geovla_core.maps import Area, Crosswalk, Lane, LaneBoundary, LineType, RoadBoundary

__all__ = ["build_areas", "build_boundaries", "build_lanes", "lane_id", "line_type"]

_BORDER_TYPES = {"road_border", "wall", "fence", "guard_rail", "keepout"}
_BOUNDARY_LINESTRINGS = {"road_border": LineType.ROAD_BORDER, "curbstone": LineType.CURB,
                         "wall": LineType.ROAD_BORDER, "fence": LineType.ROAD_BORDER, "guard_rail": LineType.ROAD_BORDER}  # fmt: skip


def _attr(prim, key: str) -> str | None:
    a = prim.attributes
    return a[key] if key in a else None


def line_type(bound, lanelet_on_right_of_line: bool) -> LineType:
    """Line type of a lanelet bound; ``lanelet_on_right_of_line`` tells on which side of the
    linestring (in its own direction) the lanelet lies, for the mixed ``solid_dashed`` lines."""
    kind, sub = _attr(bound, "type"), _attr(bound, "subtype")
    if kind in ("line_thin", "line_thick"):
        if sub in ("solid", "solid_solid"):
            return LineType.SOLID
        if sub in ("dashed", "dashed_dashed"):
            return LineType.DASHED
        if sub in ("solid_dashed", "dashed_solid"):
            # Lanelet2: "solid_dashed" is solid on the left of the linestring, dashed on its right
            dashed_side_right = sub == "solid_dashed"
            return LineType.DASHED if dashed_side_right == lanelet_on_right_of_line else LineType.SOLID
        return LineType.UNKNOWN
    if kind == "curbstone":
        return LineType.CURB
    if kind in _BORDER_TYPES:
        return LineType.ROAD_BORDER
    if kind == "virtual":
        return LineType.VIRTUAL
    return LineType.UNKNOWN


def lane_id(ll) -> str:
    """Map lane id of a (possibly inverted) Lanelet2 lanelet."""
    return f"{ll.id}:inv" if ll.inverted() else str(ll.id)


def _xy(points) -> np.ndarray:
    return np.array([(p.x, p.y) for p in points], dtype=np.float64).reshape(-1, 2)


def _bound(ll, which: str) -> LaneBoundary:
    b = ll.leftBound if which == "left" else ll.rightBound
    # a left bound in its own direction has the lanelet on its right; inversion flips that
    on_right = (which == "left") != b.inverted()
    return LaneBoundary(_xy(b), line_type(b, on_right))


def build_lanes(lmap, rules, graph, where) -> tuple[list[dict], list]:
    """Lane records (keyword arguments for :class:`Lane`) and crosswalk lanelets.

    ``where(element) -> str`` formats the "file, element" prefix for errors raised by the caller.
    """
    records: list[dict] = []
    crosswalk_lanelets = []
    views = []  # (lanelet view, drivable)
    for ll in lmap.laneletLayer:
        if _attr(ll, "subtype") == "crosswalk":
            crosswalk_lanelets.append(ll)
            continue
        fwd, bwd = rules.canPass(ll), rules.canPass(ll.invert())
        if fwd or not bwd:
            views.append((ll, fwd))
        if bwd:
            views.append((ll.invert(), True))
    by_left: dict[int, list[str]] = {}
    by_right: dict[int, list[str]] = {}
    for view, drivable in views:
        if drivable:
            by_left.setdefault(view.leftBound.id, []).append(lane_id(view))
            by_right.setdefault(view.rightBound.id, []).append(lane_id(view))
    for view, drivable in views:
        lid = lane_id(view)
        rec: dict = dict(
            id=lid,
            centerline=_xy(view.centerline),
            left=_bound(view, "left"),
            right=_bound(view, "right"),
            lane_type=_attr(view, "subtype") or "road",
            drivable=drivable,
            attributes={"lanelet": view.id, "inverted": view.inverted(), "location": _attr(view, "location")},
        )
        if drivable:
            sl = rules.speedLimit(view)
            if sl.isMandatory and sl.speedLimitMPS > 0:
                rec["speed_limit"] = float(sl.speedLimitMPS)
            elif sl.speedLimitMPS > 0:
                rec["attributes"]["advisory_speed"] = float(sl.speedLimitMPS)
            rec["successors"] = [lane_id(x) for x in graph.following(view)]
            rec["predecessors"] = [lane_id(x) for x in graph.previous(view)]
            for side in ("left", "right"):
                nb = getattr(graph, side)(view) or getattr(graph, "adjacent" + side.capitalize())(view)
                if nb is not None:
                    rec[f"{side}_neighbor"] = lane_id(nb)
                    rec[f"{side}_same_direction"] = True
                    continue
                bound = view.leftBound if side == "left" else view.rightBound
                # an oncoming lane has the same linestring as its own bound on the same side
                same_side = by_left if side == "left" else by_right
                others = [o for o in same_side.get(bound.id, []) if o.split(":")[0] != str(view.id)]
                if others:
                    rec[f"{side}_neighbor"] = others[0]
                    rec[f"{side}_same_direction"] = False
        records.append(rec)
    return records, crosswalk_lanelets


def _polygon(compound) -> np.ndarray:
    return _xy(compound)


def build_areas(lmap, crosswalk_lanelets) -> tuple[list[Crosswalk], list[Area]]:
    """Crosswalks (lanelets and areas with ``subtype=crosswalk``) and all other areas."""
    crosswalks = [Crosswalk(str(ll.id), Polygon(_xy(ll.polygon2d()))) for ll in crosswalk_lanelets]
    areas = []
    for ar in lmap.areaLayer:
        shell = _polygon(ar.outerBoundPolygon())
        holes = [_polygon(h) for h in ar.innerBoundPolygons()]
        poly = Polygon(shell, [h for h in holes if len(h) >= 3]) if len(shell) >= 3 else Polygon()
        sub = _attr(ar, "subtype") or "unknown"
        if sub == "crosswalk":
            crosswalks.append(Crosswalk(str(ar.id), poly))
        else:
            areas.append(Area(str(ar.id), poly, sub, attributes={"location": _attr(ar, "location")}))
    return crosswalks, areas


def build_boundaries(lmap) -> list[RoadBoundary]:
    """Physical road edges: curbs, road borders, walls, fences and guard rails."""
    out = []
    for ls in lmap.lineStringLayer:
        lt = _BOUNDARY_LINESTRINGS.get(_attr(ls, "type"))
        if lt is None or len(ls) < 2:
            continue
        pts = _xy(ls)
        if np.ptp(pts, axis=0).max() <= 1e-6:
            continue  # all points coincide: nothing to bound
        out.append(RoadBoundary(str(ls.id), pts, lt))
    return out


def make_lanes(records: list[dict], where) -> list[Lane]:
    from geovla_core.errors import MapError

    lanes = []
    for rec in records:
        try:
            lanes.append(Lane(**rec))
        except ValueError as exc:
            raise MapError(f"{where('lanelet ' + rec['id'])}: {exc}") from None
    return lanes
