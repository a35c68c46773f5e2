"""CommonRoad dynamic obstacles -> :class:`geovla_core.maps.LoggedTrack`.

2020a writes ``<dynamicObstacle>``; 2018b writes ``<obstacle>`` with ``<role>dynamic</role>``. States
hold ``<time>`` (an integer step, times ``timeStepSize`` gives seconds), ``<position>`` (a point, or an
uncertain set: rectangle/circle/polygon/shapeGroup, read as its centre), ``<orientation>`` and
``<velocity>`` (exact values or intervals, read as the interval midpoint; the track then has
``attributes["uncertain"] = True``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from lxml import etree

from geovla_core.maps import LoggedTrack, MapError

from .xmlutil import child_float, ctx, parse, parse_float, points, value

__all__ = ["read_tracks"]


def _shape_size(shape: etree._Element | None, where: str) -> tuple[float, float, str]:
    """``(length, width, kind)`` of an obstacle shape (bounding box for polygons and groups)."""
    if shape is None:
        raise MapError(f"{where}: missing <shape>")
    rect = shape.find("rectangle")
    if rect is not None:
        return child_float(rect, "length", where), child_float(rect, "width", where), "rectangle"
    circ = shape.find("circle")
    if circ is not None:
        d = 2.0 * child_float(circ, "radius", where)
        return d, d, "circle"
    poly = shape.find("polygon")
    if poly is None:
        group = shape.find("shapeGroup")
        poly = group.find("polygon") if group is not None else None
        if group is not None and poly is None:
            return _shape_size(group, where)
    if poly is not None:
        pts = points(poly, f"{where} <polygon>")
        if len(pts) < 3:
            raise MapError(f"{where}: obstacle polygon needs at least 3 points")
        ext = pts.max(axis=0) - pts.min(axis=0)
        return float(ext[0]), float(ext[1]), "polygon"
    raise MapError(f"{where}: <shape> has no rectangle, circle or polygon")


def _centre(pos: etree._Element | None, where: str) -> tuple[np.ndarray, bool]:
    """Centre of a state's ``<position>`` and whether it was a set (uncertain) rather than a point."""
    if pos is None:
        raise MapError(f"{where}: missing <position>")
    pt = pos.find("point")
    if pt is not None:
        return np.array([child_float(pt, "x", where), child_float(pt, "y", where)]), False
    centres = []
    for shape in pos:
        if not isinstance(shape.tag, str):
            continue
        if shape.tag in ("rectangle", "circle"):
            c = shape.find("center")
            if c is None:
                raise MapError(f"{where}: position <{shape.tag}> without <center>")
            centres.append([child_float(c, "x", where), child_float(c, "y", where)])
        elif shape.tag == "polygon":
            pts = points(shape, f"{where} position polygon")
            if len(pts) == 0:
                raise MapError(f"{where}: empty position polygon")
            centres.append(pts.mean(axis=0))
        elif shape.tag == "shapeGroup":
            centres.append(_centre(shape, where)[0])
    if not centres:
        raise MapError(f"{where}: <position> has no point or shape (lanelet positions are not trajectories)")
    return np.mean(np.asarray(centres, dtype=np.float64), axis=0), True


def _track(obs: etree._Element, path: Path, dt: float) -> LoggedTrack | None:
    where = ctx(path, obs)
    oid = obs.get("id")
    if oid is None:
        raise MapError(f"{where}: obstacle without id")
    length, width, kind = _shape_size(obs.find("shape"), where)
    init = obs.find("initialState")
    if init is None:
        raise MapError(f"{where}: missing <initialState>")
    states = [init] + list(obs.iterfind("trajectory/state"))
    steps, xy, heading, speed, vy = [], [], [], [], []
    uncertain = False
    for k, st in enumerate(states):
        w = f"{where}, state {k}"
        t = value(st.find("time"), w, "time")
        if t is None:
            raise MapError(f"{w}: missing <time>")
        c, unc = _centre(st.find("position"), w)
        o = value(st.find("orientation"), w, "orientation")
        v = value(st.find("velocity"), w, "velocity")
        lat = value(st.find("velocityY"), w, "velocityY")
        uncertain |= unc or t[1] or bool(o and o[1]) or bool(v and v[1])
        steps.append(t[0])
        xy.append(c)
        heading.append(np.nan if o is None else o[0])
        speed.append(np.nan if v is None else v[0])
        vy.append(np.nan if lat is None else lat[0])
    steps_a, xy_a = np.asarray(steps), np.asarray(xy)
    order = np.argsort(steps_a, kind="stable")
    if np.any(np.diff(steps_a[order]) <= 0):
        raise MapError(f"{where}: duplicate time steps in the trajectory")
    steps_a, xy_a = steps_a[order], xy_a[order]
    heading_a, speed_a, vy_a = (np.asarray(a)[order] for a in (heading, speed, vy))
    times = steps_a * dt
    velocity = None
    if np.isnan(heading_a).all() and not np.isnan(vy_a).any() and not np.isnan(speed_a).any():
        # point-mass states: velocity / velocityY are the global x / y components
        velocity = np.column_stack([speed_a, vy_a])
        speed_a = np.hypot(speed_a, vy_a)
        heading_a = np.arctan2(vy_a, velocity[:, 0])
    else:
        heading_a = _fill_heading(heading_a, xy_a)
        speed_a = _fill_speed(speed_a, xy_a, times)
        if not np.isnan(vy_a).any():  # lateral velocity in the body frame
            c, s = np.cos(heading_a), np.sin(heading_a)
            velocity = np.column_stack([c * speed_a - s * vy_a, s * speed_a + c * vy_a])
    ob_type = (obs.findtext("type") or "unknown").strip() or "unknown"
    try:
        return LoggedTrack(oid, ob_type, length, width, dt, times, xy_a, heading_a, speed_a, velocity,
                           {"shape": kind, "uncertain": uncertain, "time_steps": steps_a.astype(int).tolist()})
    except ValueError as exc:
        raise MapError(f"{where}: {exc}") from None


def _fill_heading(h: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Missing orientations: direction of motion (or the previous heading, or 0)."""
    if not np.isnan(h).any():
        return h
    d = np.gradient(xy, axis=0) if len(xy) > 1 else np.zeros_like(xy)
    motion = np.arctan2(d[:, 1], d[:, 0])
    return np.where(np.isnan(h), motion, h)


def _fill_speed(v: np.ndarray, xy: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Missing velocities: finite differences of the positions."""
    if not np.isnan(v).any():
        return v
    if len(t) < 2:
        return np.where(np.isnan(v), 0.0, v)
    est = np.linalg.norm(np.gradient(xy, t, axis=0), axis=1)
    return np.where(np.isnan(v), est, v)


def read_tracks(path: str | Path) -> list[LoggedTrack]:
    """All dynamic obstacles of a CommonRoad file (2020a or 2018b) as logged tracks."""
    path = Path(path)
    root = parse(path)
    dt_raw = root.get("timeStepSize")
    if dt_raw is None:
        raise MapError(f"{path}: <commonRoad> has no timeStepSize attribute")
    dt = parse_float(dt_raw, f"{path}, <commonRoad>", "timeStepSize")
    if dt <= 0:
        raise MapError(f"{path}, <commonRoad>: timeStepSize must be positive, got {dt}")
    obstacles = list(root.iterfind("dynamicObstacle"))
    obstacles += [o for o in root.iterfind("obstacle") if (o.findtext("role") or "").strip() == "dynamic"]
    tracks = [_track(o, path, dt) for o in obstacles]
    seen: set[str] = set()
    for tr in tracks:
        if tr.id in seen:
            raise MapError(f"{path}, obstacle {tr.id}: duplicate obstacle id")
        seen.add(tr.id)
    return tracks

