"""Shared fixtures: NAVSIM v1.1 reference outputs and a hand-built straight road."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from geovla_core.scoring.scene import EgoInit, MapPolygon, ScoringScene, Track

DATA = Path(__file__).resolve().parent.parent / "data" / "navsim-fixtures"


def _read(name: str) -> list[dict]:
    with gzip.open(DATA / name, "rt", encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def write_fixture_scenes(folder: Path, n: int) -> tuple[Path, list[dict]]:
    """The first ``n`` NAVSIM fixture records as ``folder/scenes.jsonl`` (what ``geovla evaluate --scenes``
    reads), and the records."""
    with gzip.open(DATA / "scenes.jsonl.gz", "rt", encoding="utf-8") as f:
        lines = [next(f) for _ in range(n)]
    path = folder / "scenes.jsonl"
    path.write_text("".join(lines), encoding="utf-8")
    return path, [json.loads(line) for line in lines]


@pytest.fixture(scope="session")
def navsim_scenes() -> list[dict]:
    return _read("scenes.jsonl.gz")


@pytest.fixture(scope="session")
def repeated_navsim(navsim_scenes):
    """``make(n)``: n scoring scenes cycling through the NAVSIM fixtures under new tokens, and each
    scene's human trajectory as its prediction."""
    import dataclasses

    from geovla_core.scoring import scene_from_dict

    base = [scene_from_dict(r["scene"]) for r in navsim_scenes]

    def make(n: int):
        scenes = [dataclasses.replace(base[i % len(base)], token=f"{base[i % len(base)].token}#{i}") for i in range(n)]
        preds = {s.token: {"poses": s.agent_trajectory.tolist(), "interval_length": 0.5} for s in scenes}
        return scenes, preds

    return make


@pytest.fixture(scope="session")
def navsim_comfort() -> list[dict]:
    return _read("comfort.jsonl.gz")


def rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def straight_road(lane_width: float = 3.5, length: float = 400.0) -> tuple[MapPolygon, ...]:
    """Two lanes along +x from x = -50: lane_0 is y in [-w/2, w/2] (the ego lane), lane_1 to its left."""
    w = lane_width
    return (
        MapPolygon("rb", "ROADBLOCK", rect(-50, -w / 2, length, 1.5 * w)),
        MapPolygon("lane_0", "LANE", rect(-50, -w / 2, length, w / 2)),
        MapPolygon("lane_1", "LANE", rect(-50, w / 2, length, 1.5 * w)),
    )


def track(token: str, kind: str, x0: float, y0: float, vx: float, vy: float = 0.0, heading: float | None = None,
          length: float = 4.5, width: float = 2.0, frames: range | None = None) -> Track:
    """A box moving at constant world velocity; present in ``frames`` (default all 51)."""
    t = np.arange(51) * 0.1
    h = np.arctan2(vy, vx) if heading is None else heading
    states = np.column_stack([x0 + vx * t, y0 + vy * t, np.full(51, h), np.full(51, vx), np.full(51, vy)])
    if frames is not None:
        mask = np.ones(51, dtype=bool)
        mask[list(frames)] = False
        states[mask] = np.nan
    return Track(token, kind, length, width, 1.5, states)


def road_scene(token: str = "hand", speed: float = 10.0, tracks: tuple[Track, ...] = (),
               reference_speed: float | None = None, polygons: tuple[MapPolygon, ...] | None = None) -> ScoringScene:
    """Ego at the origin heading +x at ``speed``; the reference drives straight at ``reference_speed``."""
    vref = speed if reference_speed is None else reference_speed
    t = np.arange(41) * 0.1
    reference = np.column_stack([vref * t, np.zeros(41), np.zeros(41)])
    xs = np.linspace(-50, 400, 451)
    return ScoringScene(
        token=token,
        polygons=straight_road() if polygons is None else polygons,
        route_lane_ids=("lane_0",),
        centerline=np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]),
        ego=EgoInit(0.0, 0.0, 0.0, vx=speed, time_us=1_000_000),
        tracks=tracks,
        reference_trajectory=reference,
    )


def constant_velocity(speed: float, lateral: float = 0.0, n: int = 8, dt: float = 0.5) -> np.ndarray:
    """``n`` ego-frame poses at constant speed along x, ending ``lateral`` m to the left (linear drift)."""
    t = np.arange(1, n + 1) * dt
    return np.column_stack([speed * t, lateral * t / t[-1], np.zeros(n)])
