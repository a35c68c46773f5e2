"""OpenScene / NAVSIM logs + sensor blobs + nuPlan maps -> geovla scenes, with NAVSIM's scene semantics.

Per window (see :func:`geovla_plugin_nuplan.openscene.scene_windows`), as NAVSIM's ``Scene`` /
``AgentInput`` build them:

* token = the current frame's token (frame ``num_history - 1``); ``ego_pose`` = its world rear-axle pose
  (``ego2global_translation``, yaw of ``ego2global_rotation``);
* history = the 4 history frames' poses in the current ego frame; ``ego_state`` = the current
  ``ego_dynamic_state`` (vx, vy, ax, ay, ego frame); ``command`` = its ``driving_command`` one-hot
  (left, straight, right, unknown);
* expert = frames +1 .. +8 (0.5 s apart) in the current ego frame (``get_future_trajectory(8)``);
* route = the current frame's ``roadblock_ids``: ``lane_ids`` are every lane and lane connector of those
  roadblocks / roadblock connectors (NAVSIM's ``route_lane_ids``); the centerline follows the lane graph
  through them from the route lane the ego is on, extended past the last roadblock;
* agents = ``anns`` boxes (x, y, z, length, width, height, heading in the ego frame) and
  ``gt_velocity_3d`` moved into the world frame and matched across frames by ``track_tokens``, from the
  current frame to the last future frame (5 s), linearly interpolated to 51 frames at 0.1 s (heading
  unwrapped), valid between two frames that both observe the track;
* image = the current frame's real ``CAM_F0`` JPEG, kept byte for byte.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
from PIL import Image

from geovla_core.errors import DatasetError, MapError
from geovla_core.maps import RoadMap
from geovla_core.scenes.frames import rotate_vectors, world_to_ego_poses, wrap_angle
from geovla_core.scenes.labels import classify_expert
from geovla_core.scenes.scene import TRACK_FRAMES, TRACK_INTERVAL_S, AgentTracks, MapRef, Route, Scene, load_map_cached
from geovla_core.scenes.sources import RecordedScene
from geovla_core.types import Command, EgoState, Trajectory

from .nuplan_map import find_map_file
from .openscene import FRAME_INTERVAL_S, LogWindow, frame_pose, log_files, read_log, scene_windows

__all__ = ["CAMERA", "navsim_scene", "iter_navsim_scenes", "route_of"]

CAMERA = "CAM_F0"
ROUTE_EXTENSION_M = 60.0  # past the last route roadblock, so the scorer's look-ahead always finds a line


def _command(frame: dict[str, Any], where: str) -> Command:
    v = np.asarray(frame["driving_command"], dtype=np.float64).reshape(-1)
    if v.sum() <= 0:
        return Command.UNKNOWN
    i = int(np.argmax(v))
    if not np.isclose(v[i], 1.0) or np.count_nonzero(v) != 1:
        raise DatasetError(f"{where}: field 'driving_command' must be one-hot, got {v.tolist()}")
    return Command(i)


def _agents(window: LogWindow, where: str) -> AgentTracks:
    frames = window.frames[window.num_history - 1:]
    t_frames = np.arange(len(frames)) * FRAME_INTERVAL_S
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
        for j, tok in enumerate(tokens):
            if tok not in index:
                index[tok] = len(ids)
                ids.append(tok)
                per.append({})
                types.append(str(anns["gt_names"][j]))
                sizes.append((float(boxes[j, 3]), float(boxes[j, 4])))
            per[index[tok]][k] = (np.array([xy[j, 0], xy[j, 1], heading[j]]), v_world[j])
    n = len(ids)
    times = np.arange(TRACK_FRAMES) * TRACK_INTERVAL_S
    poses = np.zeros((TRACK_FRAMES, n, 3))
    velocity = np.zeros((TRACK_FRAMES, n, 2))
    valid = np.zeros((TRACK_FRAMES, n), bool)
    for a in range(n):
        ks = np.array(sorted(per[a]))
        st = np.stack([per[a][k][0] for k in ks])
        vv = np.stack([per[a][k][1] for k in ks])
        st[:, 2] = np.unwrap(st[:, 2])
        tk = t_frames[ks]
        for d in range(3):
            poses[:, a, d] = np.interp(times, tk, st[:, d])
        for d in range(2):
            velocity[:, a, d] = np.interp(times, tk, vv[:, d])
        poses[:, a, 2] = wrap_angle(poses[:, a, 2])
        seen = np.zeros(len(frames), bool)
        seen[ks] = True
        pos = times / FRAME_INTERVAL_S
        lo = np.clip(np.floor(pos + 1e-9).astype(int), 0, len(frames) - 1)
        hi = np.clip(np.ceil(pos - 1e-9).astype(int), 0, len(frames) - 1)
        valid[:, a] = seen[lo] & seen[hi]
    return AgentTracks(tuple(ids), tuple(types), np.array(sizes).reshape(n, 2), poses, velocity, valid)


def route_of(rmap: RoadMap, roadblock_ids: Sequence[str], pose: np.ndarray, where: str) -> Route:
    """The scene route of ``roadblock_ids`` on ``rmap`` (see the module docstring)."""
    blocks = [str(r) for r in roadblock_ids]
    lanes_by_block: dict[str, list[str]] = {}
    for lane in rmap.lanes.values():
        if lane.road_id is not None:
            lanes_by_block.setdefault(lane.road_id, []).append(lane.id)
    for b in blocks:
        if b not in lanes_by_block:
            raise DatasetError(f"{where}: route roadblock {b!r} has no lanes in map {rmap.source_path}")
    lane_ids = [i for b in blocks for i in sorted(lanes_by_block[b], key=lambda x: (len(x), x))]
    # the route lane the ego is on: nearest centerline, penalising heading disagreement
    best, start = None, None
    for lid in lane_ids:
        lane = rmap.lanes[lid]
        s, lat, h = lane.locate(pose[:2])
        s = float(np.clip(s, 0.0, lane.length))
        foot = lane.point_at(s)
        cost = float(np.hypot(*(pose[:2] - foot))) + 5.0 * abs(float(wrap_angle(h - pose[2])))
        if best is None or cost < best:
            best, start = cost, lid
    order = {b: k for k, b in enumerate(blocks)}
    path = [start]
    length = 0.0
    current = start
    while True:
        lane = rmap.lanes[current]
        k = order.get(lane.road_id, -1)
        succ = lane.successors
        if not succ:
            break
        in_next = [s for s in succ if order.get(rmap.lanes[s].road_id, -2) == k + 1]
        on_route = [s for s in succ if rmap.lanes[s].road_id in order]
        if in_next or on_route:
            nxt = (in_next or on_route)[0]
        elif length < ROUTE_EXTENSION_M:  # past the route: keep going straight a little
            h_end = lane.heading_at(lane.length)
            nxt = min(succ, key=lambda s: abs(float(wrap_angle(rmap.lanes[s].heading_at(rmap.lanes[s].length) - h_end))))
            length += rmap.lanes[nxt].length
        else:
            break
        if nxt in path:
            break
        path.append(nxt)
        current = nxt
    pts = [rmap.lanes[path[0]].centerline]
    for lid in path[1:]:
        c = rmap.lanes[lid].centerline
        pts.append(c[1:] if np.allclose(c[0], pts[-1][-1]) else c)
    centerline = np.concatenate(pts)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(centerline, axis=0), axis=1) > 1e-6])
    return Route(tuple(lane_ids), centerline[keep])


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
    history = world_to_ego_poses(poses[:h], ego)
    future = world_to_ego_poses(poses[h:h + 8], ego)
    if len(future) < 8:
        raise DatasetError(f"{where}: needs 8 future frames, the window has {len(future)}")
    dyn = np.asarray(cur["ego_dynamic_state"], dtype=np.float64).reshape(-1)
    img, data, img_path = _front_image(window, Path(sensor_root), where)
    scene = Scene(
        token=window.token, kind="logged", map_ref=MapRef.for_file(map_path, rmap.name), ego_pose=ego,
        history=history, ego_state=EgoState((float(dyn[0]), float(dyn[1])), (float(dyn[2]), float(dyn[3]))),
        command=_command(cur, where), expert=Trajectory(future, 0.5), agents=_agents(window, where),
        route=route_of(rmap, cur["roadblock_ids"], ego, where),
        scenario=classify_expert(future, float(np.hypot(dyn[0], dyn[1]))), image=img, split=split,
        meta={"source": "navsim", "log_name": str(cur["log_name"]), "navsim_split": navsim_split,
              "scene_token": str(cur.get("scene_token", "")), "map_location": str(cur["map_location"]),
              "roadblock_ids": [str(r) for r in cur["roadblock_ids"]], "time_us": int(cur["timestamp"]),
              "camera": CAMERA},
    )
    return RecordedScene(scene, image_bytes=data, image_suffix=img_path.suffix.lower() or ".jpg")


def iter_navsim_scenes(data: str | Path, split: str, maps: str | Path | None = None, *,
                       tokens: Sequence[str] | None = None, logs: Sequence[str] | None = None,
                       frame_interval: int | None = None, has_route: bool = True, holdout: bool = False,
                       limit: int | None = None) -> Iterator[RecordedScene]:
    """Every NAVSIM scene of ``<data>/navsim_logs/<split>`` (logs in name order, windows in time order).

    ``maps`` is the nuPlan maps root (default ``<data>/maps``); ``tokens`` / ``logs`` keep only those scene
    tokens / log names (NAVSIM's scene filter lists, e.g. navtrain's); ``holdout`` marks the scenes'
    geovla split ``holdout`` instead of ``train`` (Geo-QA is built from ``train`` scenes only).
    """
    data = Path(data)
    maps_root = Path(maps) if maps is not None else data / "maps"
    sensor_root = data / "sensor_blobs" / split
    keep_tokens = None if tokens is None else set(map(str, tokens))
    keep_logs = None if logs is None else set(map(str, logs))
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
