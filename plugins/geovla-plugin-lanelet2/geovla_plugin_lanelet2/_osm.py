"""A structural check of a Lanelet2 OSM file with lxml, before the C++ reader sees it.

``lanelet2.io.loadRobust`` reports broken files as one ``RuntimeError`` without an element id (and
silently drops some broken primitives); this pass names the file, the element id and the line for
malformed XML, bad coordinates and references to missing nodes, ways or relations, so a broken map
is a :class:`MapError` that says where, never a half-read map.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from geovla_core.errors import MapError
from geovla_core.maps import MapWarning

__all__ = ["OsmSummary", "check_osm"]

_KNOWN_TOP = {"node", "way", "relation", "bounds", "bound", "meta", "note", "changeset"}


@dataclass(frozen=True)
class OsmSummary:
    """What the check learned: the first node's lat/lon (the default projection origin) and counts."""

    first_lat: float
    first_lon: float
    nodes: int
    ways: int
    relations: int


def _id(el: etree._Element, path: Path) -> int:
    raw = el.get("id")
    try:
        return int(raw)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise MapError(f"{path}: <{el.tag}> (line {el.sourceline}): bad or missing id {raw!r}") from None


def check_osm(path: Path) -> OsmSummary:
    """Validate ``path`` structurally; raise :class:`MapError` naming the element on any defect."""
    try:
        root = etree.parse(str(path), etree.XMLParser(resolve_entities=False, no_network=True)).getroot()
    except etree.XMLSyntaxError as exc:
        raise MapError(f"{path}: malformed XML (line {exc.lineno}): {exc.msg}") from None
    except OSError as exc:
        raise MapError(f"{path}: cannot read: {exc}") from None
    if root.tag != "osm":
        raise MapError(f"{path}: root element is <{root.tag}>, expected <osm>")
    nodes: dict[int, tuple[float, float]] = {}
    ways: dict[int, etree._Element] = {}
    relations: dict[int, etree._Element] = {}
    first: tuple[float, float] | None = None
    for el in root:
        if not isinstance(el.tag, str):
            continue
        if el.get("action") == "delete":
            continue  # JOSM keeps deleted primitives in the file, marked; they are not part of the map
        if el.tag not in _KNOWN_TOP:
            warnings.warn(f"{path}: unknown element <{el.tag}> (line {el.sourceline}) ignored", MapWarning, stacklevel=3)
            continue
        if el.tag == "node":
            nid = _id(el, path)
            try:
                lat, lon = float(el.get("lat")), float(el.get("lon"))  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise MapError(f"{path}: node {nid} (line {el.sourceline}): bad or missing lat/lon") from None
            if not (math.isfinite(lat) and math.isfinite(lon) and -85.0 <= lat <= 85.0 and -180.0 <= lon <= 180.0):
                raise MapError(f"{path}: node {nid} (line {el.sourceline}): lat/lon ({lat}, {lon}) out of range")
            if nid in nodes:
                raise MapError(f"{path}: node {nid} (line {el.sourceline}): duplicate node id")
            nodes[nid] = (lat, lon)
            if first is None:
                first = (lat, lon)
        elif el.tag == "way":
            wid = _id(el, path)
            if wid in ways:
                raise MapError(f"{path}: way {wid} (line {el.sourceline}): duplicate way id")
            ways[wid] = el
        elif el.tag == "relation":
            rid = _id(el, path)
            if rid in relations:
                raise MapError(f"{path}: relation {rid} (line {el.sourceline}): duplicate relation id")
            relations[rid] = el
    if first is None:
        raise MapError(f"{path}: no <node> elements")
    for wid, way in ways.items():
        refs = way.findall("nd")  # an empty way is harmless unless a lanelet or area uses it (checked below)
        for nd in refs:
            try:
                ref = int(nd.get("ref"))  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise MapError(f"{path}: way {wid} (line {nd.sourceline}): bad node ref {nd.get('ref')!r}") from None
            if ref not in nodes:
                raise MapError(f"{path}: way {wid} (line {nd.sourceline}): node {ref} does not exist")
    pools = {"node": nodes, "way": ways, "relation": relations}
    for rid, rel in relations.items():
        tags = {t.get("k"): t.get("v") for t in rel.findall("tag")}
        roles: dict[str, int] = {}
        for mem in rel.findall("member"):
            mtype = mem.get("type")
            if mtype not in pools:
                raise MapError(f"{path}: relation {rid} (line {mem.sourceline}): unknown member type {mtype!r}")
            try:
                ref = int(mem.get("ref"))  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise MapError(f"{path}: relation {rid} (line {mem.sourceline}): bad member ref {mem.get('ref')!r}") from None
            if ref not in pools[mtype]:
                raise MapError(f"{path}: relation {rid} (line {mem.sourceline}): member {mtype} {ref} does not exist")
            role = mem.get("role", "")
            if mtype == "way":  # bounds and outlines are ways; nodes/relations fill other roles
                roles[role] = roles.get(role, 0) + 1
            if tags.get("type") == "lanelet" and role in ("left", "right") and mtype == "way":
                if len(ways[ref].findall("nd")) < 2:
                    raise MapError(f"{path}: lanelet {rid}: {role} bound way {ref} has fewer than 2 nodes")
            if tags.get("type") == "multipolygon" and role in ("outer", "inner") and mtype == "way":
                if not ways[ref].findall("nd"):
                    raise MapError(f"{path}: area {rid}: {role} way {ref} has no nodes")
        if tags.get("type") == "lanelet":
            for role in ("left", "right"):
                if roles.get(role, 0) != 1:
                    raise MapError(f"{path}: lanelet {rid} (line {rel.sourceline}): needs exactly one {role!r} bound way, has {roles.get(role, 0)}")
        if tags.get("type") == "multipolygon" and not roles.get("outer"):
            raise MapError(f"{path}: area {rid} (line {rel.sourceline}): multipolygon without an 'outer' member")
    return OsmSummary(first[0], first[1], len(nodes), len(ways), len(relations))
