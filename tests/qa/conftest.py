"""Hand-built maps and poses whose answers are known from their construction (geovla_core.maps.synthetic)."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_core.maps import synthetic
from geovla_core.qa.scene import AgentState, QAScene


def pose_on(rmap, lane_id: str, s: float) -> tuple[float, float, float]:
    lane = rmap.lanes[lane_id]
    p = lane.point_at(s)
    return (float(p[0]), float(p[1]), float(lane.heading_at(s)))


def image(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (16, 24, 3), dtype=np.uint8)


@pytest.fixture(scope="session")
def maps():
    return {
        "straight": synthetic.straight_road(3, 200.0, 3.5, opposite_lanes=1),
        "arc": synthetic.arc_road(100.0, np.pi / 2),
        "four_way": synthetic.junction(),
        "t_junction": synthetic.junction((0.0, np.pi / 2, np.pi)),
        "split": synthetic.split_road(),
        "merge": synthetic.merge_road(),
    }


@pytest.fixture()
def scenes(maps):
    """One scene per hand-built map; the straight road carries traffic."""
    straight = maps["straight"]
    ego = pose_on(straight, "L1", 50.0)  # x = 50, y = 5.25, heading 0, 10 m/s
    agents = [
        AgentState("lead", "car", (80.0, 5.25), 0.0, (8.0, 0.0)),           # 30 m ahead in the ego lane
        AgentState("side", "truck", (45.0, 1.75), 0.0, (13.0, 0.0)),        # right lane, 5 m behind, faster
        AgentState("walker", "pedestrian", (60.0, -3.0), np.pi / 2, (0.0, 0.0)),
        AgentState("far", "car", (180.0, 8.75), 0.0, (10.0, 0.0)),          # beyond 50 m
    ]
    out = {"straight": QAScene("straight", straight, ego, velocity=(10.0, 0.0), acceleration=(-0.8, 0.0),
                               agents=agents, image=image(0))}
    out["arc"] = QAScene("arc", maps["arc"], pose_on(maps["arc"], "A", 0.5), image=image(1))
    out["four_way"] = QAScene("four_way", maps["four_way"], pose_on(maps["four_way"], "in0", 20.0), image=image(2))
    out["t_junction"] = QAScene("t_junction", maps["t_junction"], pose_on(maps["t_junction"], "in0", 20.0),
                                image=image(3))
    out["split"] = QAScene("split", maps["split"], pose_on(maps["split"], "A", 50.0), image=image(4))
    out["merge"] = QAScene("merge", maps["merge"], pose_on(maps["merge"], "A", 50.0), image=image(5))
    return out
