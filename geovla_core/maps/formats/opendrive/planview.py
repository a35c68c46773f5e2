"""The road reference line (OpenDRIVE ``<planView>``), evaluated exactly at any ``s``.

Every geometry kind of the standard is supported: ``line``, ``arc``, ``spiral`` (clothoid, curvature
linear in ``s``), ``poly3`` (v as a cubic of the local u) and ``paramPoly3`` (u and v as cubics of
p, ``pRange`` normalized or arcLength). Lines and arcs are closed-form. Spirals, poly3 and
paramPoly3 are integrated / inverted numerically on a fine grid (step <= 2 cm), which keeps them
within millimetres of the closed form for any curvature, including the degenerate cases
(curvature 0, equal start and end curvature) that closed-form clothoid code divides by.

Why not pyxodr's geometry: it samples each geometry at a fixed resolution and derives headings from
finite differences, divides by zero on straight arcs and constant-curvature spirals, and writes a
PDF into the working directory when a direction check fails; we need exact headings at arbitrary
``s`` (for lane offsets and curvature) and a :class:`MapError` for every bad input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from lxml import etree

from geovla_core.errors import MapError
from geovla_core.maps.formats.opendrive._xml import Ctx

__all__ = ["ReferenceLine", "Segment", "read_plan_view"]

_FINE_STEP = 0.02  # m, integration / inversion grid for the numeric geometry kinds
_MAX_FINE = 200_000  # at most this many grid points per geometry (coarser steps beyond 4 km)
MAX_LENGTH = 100_000.0  # m: a longer geometry record is not a road but a broken number


def _grid_size(length: float) -> int:
    return min(max(int(np.ceil(length / _FINE_STEP)), 8), _MAX_FINE) + 1


@dataclass(frozen=True)
class Segment:
    """One ``<geometry>`` record: start ``s``, pose ``(x, y, hdg)``, ``length``, ``kind`` and params."""

    s: float
    x: float
    y: float
    hdg: float
    length: float
    kind: str
    params: tuple[float, ...]
    line: int | None = None

    def local(self, ds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local ``(u, v, heading offset)`` at distances ``ds`` in ``[0, length]`` from the start."""
        ds = np.clip(ds, 0.0, self.length)
        if self.kind == "line" or (self.kind == "arc" and abs(self.params[0]) < 1e-12):
            return ds, np.zeros_like(ds), np.zeros_like(ds)
        if self.kind == "arc":
            k = self.params[0]
            th = k * ds
            return np.sin(th) / k, (1.0 - np.cos(th)) / k, th
        if self.kind == "spiral":
            k0, k1 = self.params
            c = (k1 - k0) / self.length

            def theta(t: np.ndarray) -> np.ndarray:
                return k0 * t + 0.5 * c * t * t

            return _integrate_heading(theta, ds, self.length)
        if self.kind == "poly3":
            return _poly3_local(self.params, ds, self.length)
        if self.kind == "paramPoly3":
            return _param_poly3_local(self.params, ds, self.length)
        raise AssertionError(self.kind)  # read_plan_view only builds known kinds


def _integrate_heading(theta, ds: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position along a curve with heading ``theta(t)`` (arc-length parametrised), by cumulative
    midpoint-rule integration on a fine grid, interpolated at ``ds``."""
    n = _grid_size(length)
    t = np.linspace(0.0, length, n)
    # midpoint headings make the trapezoid second-order exact in position
    tm = 0.5 * (t[1:] + t[:-1])
    thm = theta(tm)
    dt = np.diff(t)
    u = np.concatenate([[0.0], np.cumsum(np.cos(thm) * dt)])
    v = np.concatenate([[0.0], np.cumsum(np.sin(thm) * dt)])
    return np.interp(ds, t, u), np.interp(ds, t, v), theta(ds)


def _poly3_local(params: tuple[float, ...], ds: np.ndarray, length: float):
    a, b, c, d = params
    # arc length of (u, v(u)) is >= u, so u in [0, length] covers the whole segment
    n = _grid_size(length)
    u = np.linspace(0.0, length, n)
    dv = b + 2 * c * u + 3 * d * u * u
    speed = np.sqrt(1.0 + dv * dv)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
    uu = np.interp(ds, s, u)  # ds beyond the curve's reach clamps to u = length
    vv = a + b * uu + c * uu**2 + d * uu**3
    return uu, vv, np.arctan(b + 2 * c * uu + 3 * d * uu * uu)


def _param_poly3_local(params: tuple[float, ...], ds: np.ndarray, length: float):
    au, bu, cu, du, av, bv, cv, dv, p_max = params
    n = _grid_size(length)
    p = np.linspace(0.0, p_max, n)
    dup = bu + 2 * cu * p + 3 * du * p * p
    dvp = bv + 2 * cv * p + 3 * dv * p * p
    speed = np.hypot(dup, dvp)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(p))])
    total = s[-1]
    if not total > 0.0:
        raise ValueError("paramPoly3 has zero arc length")
    # the file's @length and the integrated length agree up to rounding; map proportionally
    pp = np.interp(ds * (total / length), s, p)
    uu = au + bu * pp + cu * pp**2 + du * pp**3
    vv = av + bv * pp + cv * pp**2 + dv * pp**3
    hd = np.arctan2(bv + 2 * cv * pp + 3 * dv * pp * pp, bu + 2 * cu * pp + 3 * du * pp * pp)
    return uu, vv, hd


class ReferenceLine:
    """The reference line of one road: ``evaluate(s) -> (x, y, hdg)`` for any ``s`` in ``[0, length]``."""

    def __init__(self, segments: list[Segment], length: float) -> None:
        if not segments:
            raise ValueError("no geometry")
        self.segments = sorted(segments, key=lambda g: g.s)
        self._starts = np.array([g.s for g in self.segments])
        self.length = float(length)

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.asarray(s, dtype=np.float64)
        idx = np.clip(np.searchsorted(self._starts, s, side="right") - 1, 0, len(self.segments) - 1)
        x = np.empty_like(s)
        y = np.empty_like(s)
        h = np.empty_like(s)
        for i in np.unique(idx):
            g = self.segments[i]
            m = idx == i
            u, v, dh = g.local(s[m] - g.s)
            c, sn = np.cos(g.hdg), np.sin(g.hdg)
            x[m] = g.x + c * u - sn * v
            y[m] = g.y + sn * u + c * v
            h[m] = g.hdg + dh
        return x, y, h

    def curvature(self, s: np.ndarray) -> np.ndarray:
        """Signed curvature (1/m) from the heading's derivative (central differences, 1 cm)."""
        s = np.asarray(s, dtype=np.float64)
        e = 0.005
        lo = np.clip(s - e, 0.0, self.length)
        hi = np.clip(s + e, 0.0, self.length)
        _, _, h0 = self.evaluate(lo)
        _, _, h1 = self.evaluate(hi)
        dh = (h1 - h0 + np.pi) % (2 * np.pi) - np.pi
        return dh / np.maximum(hi - lo, 1e-12)


def read_plan_view(road: etree._Element, owner: str, road_length: float, ctx: Ctx) -> ReferenceLine:
    """Read every ``<planView>/<geometry>`` of ``road``; unknown or broken kinds are a MapError."""
    segments: list[Segment] = []
    for geo in road.iterfind("planView/geometry"):
        s = ctx.num(geo, "s", owner)
        x, y, hdg = ctx.num(geo, "x", owner), ctx.num(geo, "y", owner), ctx.num(geo, "hdg", owner)
        length = ctx.num(geo, "length", owner)
        if length < 0 or length > MAX_LENGTH:
            raise ctx.error(geo, owner, f"geometry length {length} outside [0, {MAX_LENGTH:.0f}] m")
        if length == 0.0:
            continue  # a zero-length record contributes nothing to the line
        kinds = [c for c in geo if isinstance(c.tag, str)]
        if len(kinds) != 1:
            raise ctx.error(geo, owner, f"expected one geometry kind, found {[c.tag for c in kinds]}")
        k = kinds[0]
        if k.tag == "line":
            params: tuple[float, ...] = ()
        elif k.tag == "arc":
            params = (ctx.num(k, "curvature", owner),)
        elif k.tag == "spiral":
            params = (ctx.num(k, "curvStart", owner), ctx.num(k, "curvEnd", owner))
        elif k.tag == "poly3":
            params = ctx.poly(k, owner)
        elif k.tag == "paramPoly3":
            prange = ctx.text(k, "pRange", owner, "normalized")
            if prange not in ("normalized", "arcLength"):
                raise ctx.error(k, owner, f"unknown pRange {prange!r}")
            params = ctx.poly(k, owner, ("aU", "bU", "cU", "dU", "aV", "bV", "cV", "dV"))
            params = params + ((1.0 if prange == "normalized" else length),)
        else:
            raise ctx.error(k, owner, f"unknown geometry kind <{k.tag}>")
        if k.tag in ("arc", "spiral") and max(abs(p) for p in params) * length > 50 * np.pi:
            raise ctx.error(k, owner, "curvature x length winds more than 25 turns; not a road")
        segments.append(Segment(s, x, y, hdg, length, k.tag, params, geo.sourceline))
    if not segments:
        raise MapError(f"{ctx.path}: {owner}: <planView> has no geometry of positive length")
    end = max(g.s + g.length for g in segments)
    if road_length <= 0.0:
        road_length = end
    try:
        ref = ReferenceLine(segments, min(road_length, end) if end > 0 else road_length)
        if ref.segments[0].s > 1e-6:
            raise ctx.error(road, owner, f"planView starts at s={ref.segments[0].s}, expected 0")
        # a probe evaluation catches degenerate numeric geometry early, naming the road
        probe = np.linspace(0.0, ref.length, 5)
        x, y, h = ref.evaluate(probe)
        if not (np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(h).all()):
            raise ValueError("non-finite coordinates")
    except (ValueError, FloatingPointError, ZeroDivisionError) as exc:
        raise MapError(f"{ctx.path}: {owner}: bad reference line: {exc}") from None
    return ref
