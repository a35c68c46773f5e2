"""All map answers at one ego pose in one object (what Geo-QA and the scorer ask)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from geovla_core.maps.geometry import Pose
from geovla_core.maps.junctions import (
    JunctionInfo,
    LaneEvent,
    Manoeuvres,
    allowed_manoeuvres,
    merges_and_splits_ahead,
    next_intersection,
)
from geovla_core.maps.model import LineType
from geovla_core.maps.queries import (
    BoundaryDistances,
    LaneMatch,
    LanePosition,
    boundary_distances,
    ego_lane,
    lane_position,
)
from geovla_core.maps.shape import RoadShape, road_shape_ahead

if TYPE_CHECKING:
    from geovla_core.maps.roadmap import RoadMap

__all__ = ["EgoContext", "ego_context"]


@dataclass(frozen=True)
class EgoContext:
    """Road facts at a pose; ``None`` for :attr:`match` means the ego is on no lane in its direction
    (then every other field is None or empty)."""

    pose: Pose
    match: LaneMatch | None
    position: LanePosition | None
    left_line: LineType | None
    right_line: LineType | None
    distances: BoundaryDistances | None
    shape: RoadShape | None
    junction: JunctionInfo | None
    events: tuple[LaneEvent, ...]
    manoeuvres: Manoeuvres | None
    speed_limit: float | None

    @property
    def lane_id(self) -> str | None:
        return None if self.match is None else self.match.lane_id


def ego_context(rmap: RoadMap, pose: Pose, *, shape_distance: float = 50.0, junction_distance: float = 200.0,
                event_distance: float = 200.0, prefer: Sequence[str] | None = None) -> EgoContext:
    """Run every query at ``pose``; ``prefer`` (a planned route's lane ids) picks the branch at splits."""
    pose = (float(pose[0]), float(pose[1]), float(pose[2]))
    match = ego_lane(rmap, pose)
    if match is None:
        return EgoContext(pose, None, None, None, None, None, None, None, (), None, None)
    lane = rmap.lanes[match.lane_id]
    return EgoContext(
        pose=pose,
        match=match,
        position=lane_position(rmap, lane.id),
        left_line=lane.left.line_type,
        right_line=lane.right.line_type,
        distances=boundary_distances(rmap, pose, match),
        shape=road_shape_ahead(rmap, lane.id, match.s, shape_distance, prefer=prefer),
        junction=next_intersection(rmap, lane.id, match.s, junction_distance, prefer=prefer),
        events=tuple(merges_and_splits_ahead(rmap, lane.id, match.s, event_distance, prefer=prefer)),
        manoeuvres=allowed_manoeuvres(rmap, lane.id, match.s, junction_distance),
        speed_limit=lane.speed_limit,
    )
