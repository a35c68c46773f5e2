"""OpenScene / NAVSIM logs + sensor blobs + nuPlan maps -> geovla scenes, with NAVSIM's scene semantics.

Per window (see :func:`geovla_plugin_nuplan.openscene.scene_windows`), as NAVSIM's ``Scene`` /
``AgentInput`` build them:

* token = the current frame's token (frame ``num_history - 1``); ``ego_pose`` = its world rear-axle pose
  (``ego2global_translation``, yaw of ``ego2global_rotation``);
* history = the 4 history frames' poses in the current ego frame; ``ego_state`` = the current
  ``ego_dynamic_state`` (vx, vy, ax, ay, ego frame) as float32 values, as NAVSIM's ``EgoStatus`` and metric cache
  hold it; ``command`` = its ``driving_command`` one-hot (left, straight, right, unknown);
* expert = frames +1 .. +8 (0.5 s apart) in the current ego frame (``get_future_trajectory(8)``); both with
  NAVSIM's own arithmetic (:func:`.openscene.relative_poses`, :func:`.openscene.quaternion_yaw`);
* route = what NAVSIM's PDM-Closed makes of the current frame's ``roadblock_ids`` (:mod:`.pdm_map`): the
  corrected route's lanes and lane connectors (the metric cache's ``route_lane_ids``) and its centreline;
  ``meta["speed_limit_mps"]`` is PDM-Closed's speed limit (None: its 15 m/s fallback);
* agents = ``anns`` boxes (x, y, z, length, width, height, heading in the ego frame) and
  ``gt_velocity_3d`` moved into the world frame and matched across frames by ``track_tokens``, from the
  current frame to the last future frame (5 s), linearly interpolated to 51 frames at 0.1 s (heading
  unwrapped), valid from a track's first to its last box (gaps interpolated across; a track seen once
  keeps that box in every frame), static objects with zero velocity, as NAVSIM's
  ``_interpolate_gt_observation`` does (:func:`.raw_metric_cache.observation`: the tracks of NAVSIM's metric
  cache, with its arithmetic; an object type outside NAVSIM's is an error naming the frame);
* image = the current frame's real ``CAM_F0`` JPEG, kept byte for byte.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
from PIL import Image

from geovla_core.errors import DatasetError
from geovla_core.scenes.frames import rotate_vectors, wrap_angle
from geovla_core.scenes.labels import classify_expert
from geovla_core.scenes.scene import TRACK_FRAMES, TRACK_INTERVAL_S, AgentTracks, MapRef, Route, Scene, load_map_cached
from geovla_core.scenes.sources import RecordedScene
from geovla_core.types import Command, EgoState, Trajectory

from .nuplan_map import find_map_file
from .openscene import FRAME_INTERVAL_S, LogWindow, frame_pose, log_files, read_log, relative_poses, scene_windows

__all__ = ["CAMERA", "navsim_scene", "iter_navsim_scenes", "read_scene_filter"]

CAMERA = "CAM_F0"
MOVING_TYPES = ("vehicle", "pedestrian", "bicycle")  # NAVSIM's AGENT_TYPES: the rest get zero velocity


def _command(frame: dict[str, Any], where: str) -> Command:
    v = np.asarray(frame["driving_command"], dtype=np.float64).reshape(-1)
    if v.sum() <= 0:
        return Command.UNKNOWN
    i = int(np.argmax(v))
    if not np.isclose(v[i], 1.0) or np.count_nonzero(v) != 1:
        raise DatasetError(f"{where}: field 'driving_command' must be one-hot, got {v.tolist()}")
    return Command(i)


def _annotations(frames: Sequence[dict[str, Any]]):
    """Per track token, in first-seen order: ids, types, sizes and ``{frame index: (world pose, velocity)}``."""
    ids: list[str] = []
    index: dict[str, int] = {}
    per: list[dict[int, tuple[np.ndarray, np.ndarray]]] = []
    types: list[str] = []
    sizes: list[tuple[float, float]] = []
    for k, frame in enumerate(frames):
        ego = frame_pose(frame)
        anns = frame["anns"]
        tokens = [str(t) for t in anns["track_tokens"]]
        if not tokens:
            continue
        boxes = np.asarray(anns["gt_boxes"], dtype=np.float64).reshape(-1, 7)
        vel = np.asarray(anns["gt_velocity_3d"], dtype=np.float64).reshape(-1, 3)[:, :2]
        c, s = np.cos(ego[2]), np.sin(ego[2])
        xy = np.column_stack([c * boxes[:, 0] - s * boxes[:, 1] + ego[0], s * boxes[:, 0] + c * boxes[:, 1] + ego[1]])
        heading = wrap_angle(boxes[:, 6] + ego[2])
        v_world = rotate_vectors(vel, float(ego[2]))
        v_world = np.where(np.isfinite(v_world), v_world, 0.0)
        moving = np.isin(np.asarray(anns["gt_names"]).astype(str), MOVING_TYPES)
        v_world[~moving] = 0.0  # static objects (cones, barriers, ...) carry no velocity in NAVSIM
        for j, tok in enumerate(tokens):
            if tok not in index:
                index[tok] = len(ids)
                ids.append(tok)
                per.append({})
                types.append(str(anns["gt_names"][j]))
                sizes.append((float(boxes[j, 3]), float(boxes[j, 4])))
            per[index[tok]][k] = (np.array([xy[j, 0], xy[j, 1], heading[j]]), v_world[j])
    return ids, types, sizes, per


def _past_agents(window: LogWindow) -> AgentTracks:
    """The agents at the history frames, backwards from now (frame k = k * 0.5 s before the scene time)."""
    frames = window.frames[: window.num_history][::-1]
    ids, types, sizes, per = _annotations(frames)
    n, t = len(ids), len(frames)
    poses, velocity, valid = np.zeros((t, n, 3)), np.zeros((t, n, 2)), np.zeros((t, n), bool)
    for a in range(n):
        ks = np.array(sorted(per[a]))
        for k in range(t):  # unobserved frames hold the nearest observed state (arrays stay finite)
            near = int(ks[np.argmin(np.abs(ks - k))])
            poses[k, a], velocity[k, a] = per[a][near]
            valid[k, a] = near == k
    return AgentTracks(tuple(ids), tuple(types), np.array(sizes).reshape(n, 2), poses, velocity, valid,
                       FRAME_INTERVAL_S)


def _agents(window: LogWindow, where: str) -> AgentTracks:
    """The observation NAVSIM's metric cache holds (:func:`.raw_metric_cache.observation`, the same arithmetic bit
    for bit), as tracks: frames where a track is not observed hold its nearest observed state."""
    from .raw_metric_cache import observation

    tracks = observation(window.frames[window.num_history - 1:], where, window.num_history - 1)
    n = len(tracks)
    poses = np.zeros((TRACK_FRAMES, n, 3))
    velocity = np.zeros((TRACK_FRAMES, n, 2))
    valid = np.zeros((TRACK_FRAMES, n), bool)
    for a, track in enumerate(tracks):
        seen = np.isfinite(track.states).all(axis=1)
        if len(track.states) != TRACK_FRAMES or not seen.any():
            raise DatasetError(f"{where}: track {track.token!r} has no observed state in the 51-frame observation")
        ks = np.flatnonzero(seen)
        near = ks[np.abs(np.arange(TRACK_FRAMES)[:, None] - ks[None, :]).argmin(axis=1)]
        poses[:, a] = track.states[near, :3]
        velocity[:, a] = track.states[near, 3:5]
        valid[:, a] = seen
    return AgentTracks(tuple(t.token for t in tracks), tuple(t.type for t in tracks),
                       np.array([(t.length, t.width) for t in tracks], dtype=np.float64).reshape(n, 2),
                       poses, velocity, valid, TRACK_INTERVAL_S)


_MAP_APIS: dict[str, Any] = {}


def _pdm_route(map_path: Path, window: LogWindow, where: str) -> tuple[Route, float | None]:
    """NAVSIM's route: PDM-Closed's corrected route lanes and its centreline (:mod:`.pdm_map`)."""
    from .ego_pose import box_center, rear_axle
    from .map_api import MapAPI
    from .nuplan_map import read_nuplan_layers
    from .pdm_map import pdm_closed_map

    key = str(Path(map_path).resolve())
    if key not in _MAP_APIS:
        _MAP_APIS[key] = MapAPI(read_nuplan_layers(map_path))
    pose = frame_pose(window.current)
    pdm = pdm_closed_map(_MAP_APIS[key], rear_axle(pose), box_center(pose), [str(r) for r in window.current["roadblock_ids"]],
                         where=where)
    return Route(tuple(pdm.route_lane_ids), np.asarray(pdm.centerline)[:, :2]), pdm.speed_limit_mps


def _front_image(window: LogWindow, sensor_root: Path, where: str) -> tuple[np.ndarray, bytes, Path]:
    cams = window.current["cams"]
    if CAMERA not in cams or not isinstance(cams[CAMERA], dict) or "data_path" not in cams[CAMERA]:
        raise DatasetError(f"{where}: field 'cams' has no {CAMERA} data_path")
    path = sensor_root / str(cams[CAMERA]["data_path"])
    if not path.is_file():
        raise DatasetError(f"{where}: missing sensor blob {path} ({CAMERA} of the current frame)")
    data = path.read_bytes()
    try:
        with Image.open(io.BytesIO(data)) as im:
            img = np.asarray(im.convert("RGB"))
    except OSError as exc:
        raise DatasetError(f"{where}: cannot decode sensor blob {path} ({exc})") from None
    return img, data, path


def navsim_scene(window: LogWindow, maps_root: str | Path, sensor_root: str | Path, *, split: str = "train",
                 navsim_split: str = "") -> RecordedScene:
    """One geovla scene (with its real front image) from one NAVSIM window."""
    cur = window.current
    where = f"{window.log_path}: token {window.token}"
    map_path = find_map_file(maps_root, str(cur["map_location"]))
    rmap = load_map_cached(str(map_path))
    ego = frame_pose(cur)
    poses = np.stack([frame_pose(f) for f in window.frames])
    h = window.num_history
    history = relative_poses(ego, poses[:h])  # AgentInput's history and Scene's future trajectory, as NAVSIM
    future = relative_poses(ego, poses[h:h + 8])
    if len(future) < 8:
        raise DatasetError(f"{where}: needs 8 future frames, the window has {len(future)}")
    # NAVSIM's EgoStatus (what agents see) and its metric cache's ego state hold velocity and acceleration as float32
    dyn = np.asarray(cur["ego_dynamic_state"]).reshape(-1).astype(np.float32).astype(np.float64)
    img, data, img_path = _front_image(window, Path(sensor_root), where)
    route, speed_limit = _pdm_route(map_path, window, where)
    scene = Scene(
        token=window.token, kind="logged", map_ref=MapRef.for_file(map_path, rmap.name), ego_pose=ego,
        history=history, ego_state=EgoState((float(dyn[0]), float(dyn[1])), (float(dyn[2]), float(dyn[3]))),
        command=_command(cur, where), expert=Trajectory(future, 0.5), agents=_agents(window, where),
        route=route,
        scenario=classify_expert(future, float(np.hypot(dyn[0], dyn[1]))), image=img, split=split,
        meta={"source": "navsim", "log_name": str(cur["log_name"]), "navsim_split": navsim_split,
              "scene_token": str(cur.get("scene_token", "")), "map_location": str(cur["map_location"]),
              "roadblock_ids": [str(r) for r in cur["roadblock_ids"]], "time_us": int(cur["timestamp"]),
              "camera": CAMERA, "speed_limit_mps": speed_limit},
        past_agents=_past_agents(window),
    )
    return RecordedScene(scene, image_bytes=data, image_suffix=img_path.suffix.lower() or ".jpg")


def iter_navsim_scenes(data: str | Path, split: str, maps: str | Path | None = None, *,
                       tokens: Sequence[str] | None = None, logs: Sequence[str] | None = None,
                       frame_interval: int | None = None, has_route: bool = True, holdout: bool = False,
                       limit: int | None = None) -> Iterator[RecordedScene]:
    """Every NAVSIM scene of ``<data>/navsim_logs/<split>`` (logs in name order, windows in time order).

    ``maps`` is the nuPlan maps root (default ``<data>/maps``); ``tokens`` / ``logs`` keep only those scene
    tokens / log names (NAVSIM's scene filter lists, e.g. navtrain's). A token list picks windows by their
    current frame, so with ``tokens`` every frame may start a window (``frame_interval`` defaults to 1, as in
    NAVSIM's navtrain / navtest filters). ``holdout`` marks the scenes' geovla split ``holdout`` instead of
    ``train`` (Geo-QA is built from ``train`` scenes only).
    """
    data = Path(data)
    maps_root = Path(maps) if maps is not None else data / "maps"
    sensor_root = data / "sensor_blobs" / split
    keep_tokens = None if tokens is None else set(map(str, tokens))
    keep_logs = None if logs is None else set(map(str, logs))
    if keep_tokens is not None and frame_interval is None:
        frame_interval = 1
    n = 0
    for path in log_files(data, split):
        if keep_logs is not None and path.stem not in keep_logs:
            continue
        for window in scene_windows(read_log(path), path, frame_interval=frame_interval, has_route=has_route):
            if keep_tokens is not None and window.token not in keep_tokens:
                continue
            yield navsim_scene(window, maps_root, sensor_root, split="holdout" if holdout else "train",
                               navsim_split=split)
            n += 1
            if limit is not None and n >= limit:
                return


def read_scene_filter(path: str | Path) -> dict[str, Any]:
    """Options for :func:`iter_navsim_scenes` from a token list: a text file (one token a line) or NAVSIM's
    scene-filter YAML (``navsim/planning/script/config/common/train_test_split/scene_filter/*.yaml``:
    ``tokens``, ``log_names``, ``frame_interval``, ``has_route``, ``max_scenes``; its history / future frame
    counts must be NAVSIM's 4 and at least 8, what a geovla scene holds)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such scene filter / token list")
    if path.suffix.lower() not in (".yaml", ".yml"):
        return {"tokens": [t.strip() for t in path.read_text(encoding="utf-8").splitlines() if t.strip()]}
    from omegaconf import OmegaConf

    try:
        cfg = OmegaConf.to_container(OmegaConf.load(path))
    except Exception as exc:  # noqa: BLE001 - any YAML problem is the file's
        raise DatasetError(f"{path}: not a readable scene filter ({exc})") from None
    if not isinstance(cfg, dict):
        raise DatasetError(f"{path}: a scene filter is a mapping of SceneFilter fields")
    if int(cfg.get("num_history_frames", 4)) != 4 or int(cfg.get("num_future_frames", 10)) < 8:
        raise DatasetError(f"{path}: num_history_frames must be 4 and num_future_frames at least 8 "
                           f"(got {cfg.get('num_history_frames')}, {cfg.get('num_future_frames')})")
    out: dict[str, Any] = {}
    for key, opt in (("tokens", "tokens"), ("log_names", "logs")):
        if cfg.get(key) is not None:
            if not isinstance(cfg[key], list):
                raise DatasetError(f"{path}: field '{key}' must be a list")
            out[opt] = [str(t) for t in cfg[key]]
    if cfg.get("frame_interval") is not None:
        out["frame_interval"] = int(cfg["frame_interval"])
    if cfg.get("has_route") is not None:
        out["has_route"] = bool(cfg["has_route"])
    if cfg.get("max_scenes") is not None:
        out["limit"] = int(cfg["max_scenes"])
    return out
