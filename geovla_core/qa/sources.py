"""Where QA scenes come from: planning scenes (:mod:`geovla_core.scenes`) and scene datasets on disk.

Geo-QA sits above scenes in the data flow, so it reads them but they know nothing of it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np

from ..errors import DatasetError
from .scene import AgentState, QAScene

__all__ = ["qa_scene_from_scene", "scenes_from_dataset"]


def qa_scene_from_scene(scene: Any, image: Path | np.ndarray | Callable[[], np.ndarray] | None = None,
                        road_map: Any = None) -> QAScene:
    """A :class:`QAScene` from a :class:`geovla_core.scenes.Scene`: ego pose, ego state, the agents
    observed at frame 0 (the scene time), the route's lanes and the front image. ``road_map`` is the
    scene's map when the caller already has it (else it is loaded)."""
    agents = []
    tracks = scene.agents
    if tracks.num_agents:
        valid = np.asarray(tracks.valid[0], dtype=bool)
        for i in np.flatnonzero(valid):
            x, y, h = (float(v) for v in tracks.poses[0, i])
            agents.append(AgentState(
                id=tracks.ids[i], agent_type=tracks.types[i], xy=(x, y), heading=h,
                velocity=(float(tracks.velocity[0, i, 0]), float(tracks.velocity[0, i, 1])),
                length=float(tracks.sizes[i, 0]), width=float(tracks.sizes[i, 1]),
            ))
    img = image if image is not None else scene.image
    return QAScene(
        token=scene.token, road_map=scene.load_map() if road_map is None else road_map, pose=tuple(float(v) for v in scene.ego_pose),
        velocity=tuple(scene.ego_state.velocity), acceleration=tuple(scene.ego_state.acceleration),
        agents=agents, route=list(scene.route.lane_ids) if scene.route is not None else None, image=img,
        attributes={"scene_kind": scene.kind, "scenario": scene.scenario, "map": scene.map_ref.name},
    )


def scenes_from_dataset(path: str | Path, *, split: str | None = "train", limit: int | None = None,
                        progress: Callable[[Iterable], Iterable] | None = None) -> list[QAScene]:
    """QA scenes for the scenes of a planning-scene dataset directory (``geovla scenes build`` output).

    ``split`` keeps one split (default ``"train"``: Geo-QA is training supervision, so held-out maps stay
    unseen); None keeps all. Images are not loaded here: each QA scene reads its front image only when
    the builder copies it into ``map_qa_images/``.
    """
    from ..scenes.dataset import SceneDataset

    ds = SceneDataset(path, split=split, load_images=False)
    if len(ds) == 0:
        raise DatasetError(f"{path}: no scenes" + (f" in split {split!r}" if split else ""))
    n = len(ds) if limit is None else min(limit, len(ds))
    it: Iterable[int] = range(n) if progress is None else progress(range(n))
    out: list[QAScene] = []
    for i in it:
        scene, recorded, loader = ds.scene_and_image(i)
        # a recorded JPEG (e.g. NAVSIM's CAM_F0) goes into Geo-QA as is; anything else is read when written
        jpeg = recorded is not None and recorded.suffix.lower() in (".jpg", ".jpeg")
        out.append(qa_scene_from_scene(scene, recorded if jpeg else loader))
    return out


def iter_scenes(scenes: Iterable[Any]) -> Iterator[QAScene]:
    """Planning scenes (with images) as QA scenes."""
    for s in scenes:
        yield qa_scene_from_scene(s)
