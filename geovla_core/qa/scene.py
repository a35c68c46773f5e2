"""What a Geo-QA generator looks at: the map at the ego pose, the ego's motion, the other agents now.

:class:`QAScene` is deliberately small so tests (and users with their own data) can build one by hand
from a map and a pose; :func:`geovla_core.qa.sources.scenes_from_dataset` builds them from a planning
scene dataset on disk.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import ValidationError
from ..maps import RoadMap

__all__ = ["AgentState", "QAScene", "front_image"]


@dataclass(frozen=True)
class AgentState:
    """Another traffic participant at the current time, in map coordinates (box centre)."""

    id: str
    agent_type: str  # car, truck, bus, pedestrian, bicycle, motorcycle, unknown
    xy: tuple[float, float]
    heading: float
    velocity: tuple[float, float]
    length: float = 4.5
    width: float = 1.9

    @property
    def speed(self) -> float:
        return float(np.hypot(*self.velocity))


@dataclass
class QAScene:
    """One planning frame seen by the QA generators.

    Arguments:
        token: unique scene id; the image is written as ``map_qa_images/<token>.jpg``.
        road_map: the full map (queries crop what they need).
        pose: ego rear-axle pose ``(x, y, heading)`` in map coordinates.
        velocity / acceleration: ego velocity and acceleration in the ego frame (x forward), m/s, m/s^2.
        agents: other participants at the current time.
        route: lane ids the ego will follow, when known (topology answers then follow the route).
        image: the front image: a path, an (H, W, 3) uint8 array, or a callable returning one.
    """

    token: str
    road_map: RoadMap
    pose: tuple[float, float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    acceleration: tuple[float, float] = (0.0, 0.0)
    agents: list[AgentState] = field(default_factory=list)
    route: list[str] | None = None
    image: Path | np.ndarray | Callable[[], np.ndarray] | None = None
    attributes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.token, str) or not self.token or "/" in self.token or "\\" in self.token or ".." in self.token:
            raise ValidationError(f"scene token must be a non-empty file-name-safe string, got {self.token!r}")
        pose = tuple(float(v) for v in self.pose)
        if len(pose) != 3 or not np.isfinite(pose).all():
            raise ValidationError(f"scene {self.token}: pose must be three finite numbers (x, y, heading), got {self.pose!r}")
        self.pose = pose  # type: ignore[assignment]

    @property
    def speed(self) -> float:
        return float(np.hypot(*self.velocity))

    @cached_property
    def cache(self) -> dict[str, Any]:
        """Per-scene memo for generators (map queries at this pose are shared by all categories)."""
        return {}

    def memo(self, key: str, fn: Callable[[], Any]) -> Any:
        if key not in self.cache:
            self.cache[key] = fn()
        return self.cache[key]

    def load_image(self) -> np.ndarray | None:
        """The front image as (H, W, 3) uint8, or None when the scene has none."""
        return front_image(self.token, self.image)


def front_image(token: str, img: Path | np.ndarray | Callable[[], np.ndarray] | None) -> np.ndarray | None:
    """A scene's front image (a path, an array or a callable returning one) as (H, W, 3) uint8, or None."""
    if img is None:
        return None
    if callable(img):
        img = img()
    if isinstance(img, (str, Path)):
        from .dataset import load_image

        img = load_image(Path(img))
    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValidationError(f"scene {token}: front image must be (H, W, 3) uint8, got {arr.shape} {arr.dtype}")
    return arr
