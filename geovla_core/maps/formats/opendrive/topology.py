"""The lane graph of an OpenDRIVE file: which lane ends touch which, oriented by driving direction.

OpenDRIVE links lanes in reference-line terms (a lane's ``successor`` touches the *end* of its
section in ``s``), and across roads through the road link's ``contactPoint`` or a junction
``<connection>``'s ``laneLink``. We first collect undirected *contacts* between lane ends
``(road, section, lane, "start"|"end")`` from all three sources (duplicates merge), then orient each
contact by traffic: the lane that drives *into* its touching end precedes the lane that drives
*away* from its end. Lanes right of the reference line (negative ids) drive along ``s`` under
right-hand traffic (``rule="RHT"``, the default) and against it under ``LHT``; left lanes the other way.
A contact whose two lanes both drive in (or both out) is contradictory and dropped with a warning.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from geovla_core.errors import MapError
from geovla_core.maps.formats.opendrive._xml import Ctx
from geovla_core.maps.formats.opendrive.roads import RoadRec

__all__ = ["Connection", "End", "check_references", "collect_contacts", "forward", "lateral_neighbours", "orient"]

End = tuple[str, int, int, str]  # (road id, section index, lane id, "start" | "end")


@dataclass(frozen=True)
class Connection:
    """One junction ``<connection>``: incoming road, connecting (or linked) road, its contact point."""

    junction: str
    id: str
    incoming: str
    connecting: str
    contact_point: str
    lane_links: tuple[tuple[int, int], ...]
    line: int | None = None


def forward(road: RoadRec, lane_id: int) -> bool:
    """Whether traffic in ``lane_id`` drives along increasing ``s``."""
    return (lane_id < 0) == (road.rule == "RHT")


def _section_at(road: RoadRec, contact: str) -> int:
    return 0 if contact == "start" else len(road.sections) - 1


@dataclass
class Contacts:
    pairs: set[frozenset[End]] = field(default_factory=set)
    problems: list[str] = field(default_factory=list)


def collect_contacts(
    roads: dict[str, RoadRec],
    connections: list[Connection],
    exists: set[tuple[str, int, int]],
    ctx: Ctx,
) -> Contacts:
    """All lane-end contacts. ``exists`` holds the ``(road, section, lane)`` lanes kept in the map;
    links from or to lanes that exist in the file but not in the map (type ``none``, ``border``)
    are dropped; links to lane ids the file does not have are reported in ``problems``."""
    out = Contacts()

    def add(a: End, b: End, owner: str) -> None:
        for road_id, sec, lane, _ in (a, b):
            if lane not in roads[road_id].sections[sec].lanes:
                out.problems.append(f"{owner}: link to lane {lane} of road {road_id}, laneSection {sec}, which does not exist")
                return
        if (a[:3] in exists) and (b[:3] in exists) and a[:3] != b[:3]:
            out.pairs.add(frozenset((a, b)))

    for road in roads.values():
        last = len(road.sections) - 1
        for sec in road.sections:
            for lane in sec.lanes.values():
                if lane.lane_id == 0:
                    continue
                owner = f"road {road.id}, laneSection {sec.index}, lane {lane.lane_id}"
                me_end: End = (road.id, sec.index, lane.lane_id, "end")
                me_start: End = (road.id, sec.index, lane.lane_id, "start")
                for target, mine, link, step in ((lane.successors, me_end, road.successor, 1), (lane.predecessors, me_start, road.predecessor, -1)):
                    for other in target:
                        nxt = sec.index + step
                        if 0 <= nxt <= last:
                            add(mine, (road.id, nxt, other, "start" if step == 1 else "end"), owner)
                        elif link is not None and link.element_type == "road":
                            r2 = roads[link.element_id]
                            add(mine, (r2.id, _section_at(r2, link.contact_point), other, link.contact_point), owner)
                        # lane links into a junction are carried by the junction's <connection>s

    for conn in connections:
        inc, con = roads[conn.incoming], roads[conn.connecting]
        owner = f"junction {conn.junction}, connection {conn.id} (line {conn.line})"
        inc_end = _incoming_end(inc, con, conn)
        if inc_end is None:
            out.problems.append(f"{owner}: incoming road {inc.id} is not linked to junction {conn.junction} or road {con.id}")
            continue
        for frm, to in conn.lane_links:
            add((inc.id, _section_at(inc, inc_end), frm, inc_end), (con.id, _section_at(con, conn.contact_point), to, conn.contact_point), owner)
    return out


def _incoming_end(inc: RoadRec, con: RoadRec, conn: Connection) -> str | None:
    """Which end of the incoming road touches the junction (or the connecting road)."""
    for link, end in ((inc.successor, "end"), (inc.predecessor, "start")):
        if link is not None and link.element_type == "junction" and link.element_id == conn.junction:
            return end
    for link, end in ((inc.successor, "end"), (inc.predecessor, "start")):
        if link is not None and link.element_type == "road" and link.element_id == con.id:
            return end
    for link in (con.predecessor, con.successor):  # the connecting road says which end it touches
        if link is not None and link.element_type == "road" and link.element_id == inc.id:
            return link.contact_point
    return None


def orient(roads: dict[str, RoadRec], contacts: Contacts) -> tuple[list[tuple[End, End]], list[str]]:
    """Directed ``(from, to)`` pairs in traffic direction, plus problems for contradictory contacts."""
    edges: list[tuple[End, End]] = []
    problems: list[str] = []

    def drives_in(e: End) -> bool:
        fwd = forward(roads[e[0]], e[2])
        return fwd == (e[3] == "end")

    for pair in sorted(contacts.pairs, key=lambda p: sorted(p)):
        a, b = sorted(pair)
        ai, bi = drives_in(a), drives_in(b)
        if ai and not bi:
            edges.append((a, b))
        elif bi and not ai:
            edges.append((b, a))
        else:
            problems.append(
                f"road {a[0]} lane {a[2]} and road {b[0]} lane {b[2]}: linked lanes have opposite driving "
                f"directions at their contact ({a[3]}/{b[3]}); link dropped"
            )
    return edges, problems


def lateral_neighbours(road: RoadRec, sec_index: int, lane_id: int, drivable: set[int]) -> dict[str, tuple[int, bool] | None]:
    """Left and right neighbours (lane id, same direction) of ``lane_id`` seen by its driver, among
    the ``drivable`` lane ids of the section; lanes 1 and -1 are adjacent across the centre lane."""
    up = lane_id + 1 if lane_id != -1 else 1  # towards larger t
    down = lane_id - 1 if lane_id != 1 else -1  # towards smaller t
    fwd = forward(road, lane_id)
    left, right = (up, down) if fwd else (down, up)
    out: dict[str, tuple[int, bool] | None] = {}
    for side, other in (("left", left), ("right", right)):
        out[side] = (other, forward(road, other) == fwd) if other in drivable else None
    return out


def check_references(roads: dict[str, RoadRec], junction_ids: set[str], connections: list[Connection], ctx: Ctx) -> None:
    """Every road link and junction connection must name an existing road / junction."""
    for road in roads.values():
        for kind, link in (("predecessor", road.predecessor), ("successor", road.successor)):
            if link is None:
                continue
            pool = roads if link.element_type == "road" else junction_ids
            if link.element_id not in pool:
                raise MapError(f"{ctx.path}: road {road.id}: {kind} {link.element_type} {link.element_id} does not exist")
        if road.in_junction and road.junction not in junction_ids:
            raise MapError(f"{ctx.path}: road {road.id}: belongs to junction {road.junction}, which does not exist")
    for conn in connections:
        for what, rid in (("incomingRoad", conn.incoming), ("connectingRoad", conn.connecting)):
            if rid not in roads:
                raise MapError(
                    f"{ctx.path}: junction {conn.junction}, connection {conn.id} (line {conn.line}): {what} {rid} does not exist"
                )
