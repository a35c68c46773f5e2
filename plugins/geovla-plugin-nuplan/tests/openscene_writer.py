"""Writes OpenScene/NAVSIM-format data for tests: ``navsim_logs/<split>/<log>.pkl`` (a pickled list of
frame dicts, as OpenScene stores them), ``sensor_blobs/<split>/<log>/CAM_F0/<token>.jpg``, on the nuPlan
test map of :mod:`nuplan_writer` (maps root ``<root>/maps``).

The ego drives east in lane 11 (centre y -1.75) at ``speed`` m/s from local x ``x0``; a lead car in the
same lane 20 m ahead drives 6 m/s; a pedestrian walks east on the walkway (y 4.5) at 1.2 m/s; a car in
lane 12 appears from frame 6 on. Writing uses plain ``pickle`` (it is our own data); reading never does.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
from PIL import Image

import nuplan_writer

CAMERAS = ("CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0")


def _quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def make_frames(log: str, n_frames: int = 28, speed: float = 8.0, x0: float = 5.0, prefix: str = "a",
                location: str = "us-ma-boston") -> list[dict]:
    ox, oy = nuplan_writer.ORIGIN
    frames = []
    for k in range(n_frames):
        t = 0.5 * k
        ego = np.array([ox + x0 + speed * t, oy - 1.75, 0.0])
        objs = [("lead", "vehicle", (x0 + 20 + 6.0 * t, -1.75), 0.0, (6.0, 0.0), (4.6, 1.9, 1.7)),
                ("ped", "pedestrian", (x0 + 10 + 1.2 * t, 4.5), 0.0, (1.2, 0.0), (0.6, 0.6, 1.7))]
        if k >= 6:
            objs.append(("late", "vehicle", (x0 - 10 + 9.0 * t, -5.25), 0.0, (9.0, 0.0), (4.5, 1.9, 1.6)))
        boxes, names, vel, toks = [], [], [], []
        for tok, name, (x, y), h, (vx, vy), (ln, wd, ht) in objs:
            rel = np.array([ox + x, oy + y]) - ego[:2]  # ego heading 0: world axes = ego axes
            boxes.append([rel[0], rel[1], 0.8, ln, wd, ht, h - ego[2]])
            names.append(name)
            vel.append([vx, vy, 0.0])
            toks.append(tok)
        token = f"{prefix}{k:015x}"
        cams = {c: {"data_path": f"{log}/{c}/{token}.jpg", "sensor2lidar_rotation": np.eye(3),
                    "sensor2lidar_translation": np.zeros(3), "cam_intrinsic": np.eye(3), "distortion": np.zeros(5)}
                for c in CAMERAS}
        frames.append({
            "token": token, "timestamp": 1_609_459_200_000_000 + int(t * 1e6), "log_name": log,
            "scene_token": f"s{prefix}{k // 14:014x}", "map_location": location,
            "roadblock_ids": ["1", "1001", "3"], "traffic_lights": [], "vehicle_name": "veh-00",
            "lidar_path": f"{log}/MergedPointCloud/{token}.pcd",
            "ego2global_translation": np.array([ego[0], ego[1], 0.0]), "ego2global_rotation": _quat(ego[2]),
            "ego_dynamic_state": [speed, 0.0, 0.0, 0.0], "driving_command": np.array([0, 1, 0, 0]),
            "anns": {"gt_boxes": np.array(boxes), "gt_names": np.array(names), "gt_velocity_3d": np.array(vel),
                     "instance_tokens": np.array([f"{s}_{k}" for s in toks]), "track_tokens": np.array(toks)},
            "cams": cams,
        })
    return frames


def write_log(root: str | Path, log: str, frames: list[dict], split: str = "mini", cameras=("CAM_F0",),
              size: tuple[int, int] = (32, 64)) -> Path:
    """The log pickle and one JPEG per frame and camera (a gradient whose shade encodes the frame)."""
    root = Path(root)
    path = root / "navsim_logs" / split / f"{log}.pkl"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        pickle.dump(frames, fh, protocol=4)
    h, w = size
    for k, f in enumerate(frames):
        for cam in cameras:
            out = root / "sensor_blobs" / split / f["cams"][cam]["data_path"]
            out.parent.mkdir(parents=True, exist_ok=True)
            img = np.zeros((h, w, 3), np.uint8)
            img[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
            img[..., 1] = (7 * k) % 256
            img[h // 2:, :, 2] = 90
            Image.fromarray(img).save(out, quality=85)
    return path


def write_dataset(root: str | Path, n_logs: int = 2, split: str = "mini", n_frames: int = 28, **map_kw) -> Path:
    """A NAVSIM data root: ``maps/`` (the nuPlan test map), logs and CAM_F0 blobs."""
    root = Path(root)
    nuplan_writer.write_maps_root(root / "maps", **map_kw)
    for i in range(n_logs):
        log = f"2021.01.01.00.00.00_veh-00_{i:05d}_{i + 1:05d}"
        write_log(root, log, make_frames(log, n_frames=n_frames, speed=6.0 + 2 * i, x0=2.0 + 3 * i,
                                         prefix=chr(ord("a") + i)), split)
    return root
