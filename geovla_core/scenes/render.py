"""Front-view rendering: one ray per (sub)pixel, flat ground, agents as 3-D boxes, z-buffered.

Every ray that meets the ground is classified against the map's render layers (road surface,
walkways, crosswalk bars, curbs, borders, solid and dashed markings); every ray is intersected with
every agent box (slab method, vectorised over rays x boxes) and the nearest hit wins over the ground,
which gives exact occlusion between boxes and of the road by boxes. Markings are at least about one
output pixel wide at any distance (a pixel counts as marking when the line passes within half the
pixel's ground footprint), so distant lines do not vanish. Everything is numpy/shapely, no randomness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geovla_core.errors import ValidationError
from geovla_core.maps import RoadMap

from .camera import Camera, CameraConfig
from .frames import ego_to_world_points
from .layers import LABEL_BORDER, LABEL_CURB, LABEL_DASHED, LABEL_SOLID, map_layers

__all__ = ["Label", "Boxes", "render_front", "PALETTE", "TYPE_COLORS", "TYPE_HEIGHTS"]


class Label:
    """Per-pixel class codes of :func:`render_front`'s label image, ordered by drawing priority."""

    SKY, OFFROAD, WALKWAY, ROAD, CROSSWALK = range(5)
    BORDER, CURB, DASHED, SOLID = LABEL_BORDER, LABEL_CURB, LABEL_DASHED, LABEL_SOLID  # 5, 6, 7, 8
    AGENT = 9
    MARKINGS = (DASHED, SOLID)


PALETTE = {
    Label.OFFROAD: (92, 108, 78),
    Label.WALKWAY: (150, 146, 138),
    Label.ROAD: (70, 70, 76),
    Label.CROSSWALK: (222, 222, 216),
    Label.BORDER: (128, 120, 106),
    Label.CURB: (188, 188, 180),
    Label.DASHED: (236, 236, 230),
    Label.SOLID: (236, 236, 230),
}
SKY_TOP = np.array([108.0, 148.0, 200.0])
SKY_HORIZON = np.array([192.0, 206.0, 222.0])

TYPE_COLORS = {
    "vehicle": (52, 86, 168), "car": (52, 86, 168), "truck": (176, 122, 52), "bus": (186, 150, 40),
    "pedestrian": (200, 62, 62), "bicycle": (62, 160, 92), "motorcycle": (62, 160, 92),
}
TYPE_HEIGHTS = {"vehicle": 1.6, "car": 1.6, "truck": 3.4, "bus": 3.2, "pedestrian": 1.75, "bicycle": 1.7,
                "motorcycle": 1.5}
_DEFAULT_COLOR = (150, 150, 64)
_FACE_SHADE = np.array([0.80, 0.92, 1.15])  # hit on an x face (front/back), y face (side), z face (top)


@dataclass(frozen=True)
class Boxes:
    """Agent boxes in the ego frame: centres (M, 2), headings (M,), sizes (M, 3) = length, width,
    height, colours (M, 3) uint8."""

    centers: np.ndarray
    headings: np.ndarray
    sizes: np.ndarray
    colors: np.ndarray

    @classmethod
    def empty(cls) -> "Boxes":
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3), np.uint8))

    @classmethod
    def from_agents(cls, centers, headings, lengths, widths, types) -> "Boxes":
        """Boxes of agents of the given types (height and colour from the type)."""
        types = [str(t).lower() for t in types]
        heights = np.array([TYPE_HEIGHTS.get(t, 1.6) for t in types], dtype=np.float64)
        sizes = np.column_stack([np.asarray(lengths, float), np.asarray(widths, float), heights]).reshape(-1, 3)
        colors = np.array([TYPE_COLORS.get(t, _DEFAULT_COLOR) for t in types], dtype=np.uint8).reshape(-1, 3)
        return cls(np.asarray(centers, float).reshape(-1, 2), np.asarray(headings, float).reshape(-1), sizes, colors)


def _ray_boxes(cam: Camera, boxes: Boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest box hit per ray of the camera's grid: ``(t, box index, face axis)`` (z-buffer).

    Each box is tested only against the rays inside its projected bounding rectangle; the slab test
    (ray parameter of the entry point into the box, inf where missed, and the axis of the face hit) runs
    over all (ray, box) pairs at once, and a ray keeps the nearest box (the lowest index among equals)."""
    grid = cam.ground_grid
    h, w = grid.shape
    P = len(grid.rays)
    t_best, k_best, face_best = np.full(P, np.inf), np.full(P, -1), np.zeros(P, int)
    origin = cam.position
    sx, sy = np.array([-0.5, 0.5, 0.5, -0.5]), np.array([-0.5, -0.5, 0.5, 0.5])
    M = len(boxes.headings)
    cx, cy = boxes.centers[:, 0], boxes.centers[:, 1]
    L, W, H = boxes.sizes[:, 0], boxes.sizes[:, 1], boxes.sizes[:, 2]
    c, s = np.cos(boxes.headings), np.sin(boxes.headings)
    fx, fy = sx[None, :] * L[:, None], sy[None, :] * W[:, None]  # (M, 4) footprint corners, box frame
    corners = np.stack([np.tile(cx[:, None] + c[:, None] * fx - s[:, None] * fy, 2),
                        np.tile(cy[:, None] + s[:, None] * fx + c[:, None] * fy, 2),
                        np.repeat(np.column_stack([np.zeros(M), H]), 4, axis=1)], axis=-1)  # (M, 8, 3)
    uv, depth, _ = cam.project(corners.reshape(-1, 3), scale=cam.config.supersample)
    uv, depth = uv.reshape(M, 8, 2), depth.reshape(M, 8)
    relx, rely = origin[0] - cx, origin[1] - cy
    rot = np.column_stack([c, s])  # cos, sin of each box's heading
    o = np.column_stack([c * relx + s * rely, -s * relx + c * rely, np.full(M, origin[2])])  # camera, box frame
    lo = np.column_stack([-L / 2, -W / 2, np.zeros(M)])
    hi = np.column_stack([L / 2, W / 2, H])
    skip = (depth <= 0.05).all(axis=1) | (depth.min(axis=1) > cam.config.max_range)
    in_front = (depth > 0.05).all(axis=1)
    wh = np.array([w, h])
    r0 = np.floor(np.clip(uv.min(axis=1), 0, wh)).astype(int)  # (M, 2) u0, v0 of the bounding rectangle
    r1 = np.ceil(np.clip(uv.max(axis=1), 0, wh)).astype(int)
    rays_of, box_of = [], []
    for m in np.flatnonzero(~skip):
        if in_front[m]:
            (u0, v0), (u1, v1) = r0[m], r1[m]
            if u1 <= u0 or v1 <= v0:
                continue
            idx = ((np.arange(v0, v1) * w)[:, None] + np.arange(u0, u1)[None, :]).ravel()
        else:  # straddles the image plane: the rays whose heading points into the box's footprint
            idx = _rays_toward(cam, corners[m, :4, :2], bool(np.all(np.abs(o[m, :2]) <= hi[m, :2] + 0.01)))
        rays_of.append(idx)
        box_of.append(np.full(len(idx), m))
    if not rays_of:
        return t_best, k_best, face_best
    idx, bm = np.concatenate(rays_of), np.concatenate(box_of)
    r = grid.rays[idx]
    c, s = rot[bm, 0], rot[bm, 1]
    d = np.column_stack([r[:, 0] * c + r[:, 1] * s, -r[:, 0] * s + r[:, 1] * c, r[:, 2]])
    ob = o[bm]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo[bm] - ob) / d
        t2 = (hi[bm] - ob) / d
    t1 = np.where(np.isnan(t1), -np.inf, t1)
    t2 = np.where(np.isnan(t2), np.inf, t2)
    tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
    # per pair over the 3 axes, column by column (a reduction along numpy's short last axis is much slower)
    t_near = np.maximum(np.maximum(tmin[:, 0], tmin[:, 1]), tmin[:, 2])
    t_far = np.minimum(np.minimum(tmax[:, 0], tmax[:, 1]), tmax[:, 2])
    hit = (t_near <= t_far) & (t_near > 1e-6)
    hits = np.flatnonzero(hit)
    if not len(hits):
        return t_best, k_best, face_best
    tx, ty, tz = tmin[hits, 0], tmin[hits, 1], tmin[hits, 2]
    face = np.where((tx >= ty) & (tx >= tz), 0, np.where(ty >= tz, 1, 2))  # argmax: the first axis of the maximum
    t, idx, bm = t_near[hits], idx[hits], bm[hits]
    order = np.lexsort((bm, t, idx))  # per ray: nearest first, then the lowest box index
    idx_o = idx[order]
    first = order[np.flatnonzero(np.r_[True, idx_o[1:] != idx_o[:-1]])]
    sel = idx[first]
    t_best[sel], k_best[sel], face_best[sel] = t[first], bm[first], face[first]
    return t_best, k_best, face_best


def _rays_toward(cam: Camera, footprint: np.ndarray, camera_inside: bool) -> np.ndarray:
    """Indices of the rays whose horizontal heading lies within the angle the footprint rectangle
    ``(4, 2)`` (ego frame) subtends from the camera, widened by 1e-6 rad: a ray outside it cannot meet
    the box (its ground track misses the footprint), so the slab test needs only these (all of them
    when the camera stands inside the footprint)."""
    tab = _tables(cam)
    if camera_inside:
        return np.arange(len(tab.azimuth))
    a = np.arctan2(footprint[:, 1] - cam.position[1], footprint[:, 0] - cam.position[0])
    rel = (a - a[0] + np.pi) % (2 * np.pi) - np.pi  # the rectangle subtends less than pi from outside
    lo, hi = rel.min() - 1e-6, rel.max() + 1e-6
    d = (tab.azimuth - a[0] + np.pi) % (2 * np.pi) - np.pi
    return np.flatnonzero(((d >= lo) & (d <= hi)) | tab.near_vertical)


@dataclass(frozen=True)
class _CameraTables:
    """What every render with one camera shares: the ground rays, the sky colours, and each class's
    fogged ground colour per ground ray."""

    ground: np.ndarray  # indices of the rays that meet the ground
    colors: np.ndarray  # (P + classes * G, 3) float: each ray's sky colour, then each class's PALETTE colour
    #                     fogged by each ground ray's depth (class-major): row P + class * G + i of ground ray i
    azimuth: np.ndarray  # (P,) horizontal heading of each ray (ego frame)
    near_vertical: np.ndarray  # (P,) rays too steep for a heading (always tested)


_TABLES: dict[CameraConfig, _CameraTables] = {}


def _tables(cam: Camera) -> _CameraTables:
    tab = _TABLES.get(cam.config)
    if tab is None:
        grid = cam.ground_grid
        elev = grid.rays[:, 2] / np.linalg.norm(grid.rays, axis=1)  # sky gradient by ray elevation
        w_sky = np.clip(elev / 0.35, 0.0, 1.0)[:, None]
        sky = SKY_HORIZON * (1 - w_sky) + SKY_TOP * w_sky
        g = np.flatnonzero(grid.hits_ground)
        fog = (np.clip(grid.ground_t[g] / cam.config.max_range, 0.0, 1.0) ** 2 * 0.65)[:, None]
        palette = np.array([PALETTE.get(int(k), (0, 0, 0)) for k in range(10)], dtype=np.float64)
        ground_rgb = (palette[:, None, :] * (1 - fog)[None] + SKY_HORIZON * fog[None]).reshape(-1, 3)
        azimuth = np.arctan2(grid.rays[:, 1], grid.rays[:, 0])
        near_vertical = np.hypot(grid.rays[:, 0], grid.rays[:, 1]) < 1e-6 * np.abs(grid.rays[:, 2])
        tab = _TABLES[cam.config] = _CameraTables(g, np.concatenate([sky, ground_rgb]), azimuth, near_vertical)
    return tab


def render_front(
    rmap: RoadMap | None,
    ego_pose: np.ndarray,
    boxes: Boxes | None = None,
    camera: Camera | CameraConfig | None = None,
    *,
    return_labels: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Render the front view of an ego at world rear-axle ``ego_pose`` = (x, y, heading).

    Returns the ``(H, W, 3)`` uint8 RGB image, and with ``return_labels`` also the ``(H, W)`` uint8
    :class:`Label` image (per output pixel, the highest-priority class among its sub-pixels).
    """
    cam = camera if isinstance(camera, Camera) else Camera(camera)
    cfg = cam.config
    pose = np.asarray(ego_pose, dtype=np.float64).reshape(-1)
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise ValidationError(f"ego_pose must be 3 finite numbers (x, y, heading), got {ego_pose!r}")
    grid = cam.ground_grid
    tab = _tables(cam)
    P = len(grid.rays)

    g = tab.ground
    lab_g = np.full(len(g), Label.OFFROAD, dtype=np.uint8)
    if rmap is not None and len(g):
        layers = map_layers(rmap)
        xy = ego_to_world_points(grid.ground_xy[g], pose)
        foot = grid.footprint[g]
        cells = layers.grid.cells(xy)
        lab_g[layers.walkway.contains(xy, cells)] = Label.WALKWAY
        road = layers.drivable.contains(xy, cells)
        lab_g[road] = Label.ROAD
        for cw in layers.crosswalks:
            inside = cw.polygon.contains(xy)
            if inside.any():
                along = (xy[inside] - cw.origin) @ cw.axis
                bars = np.floor(along / 0.5).astype(int) % 2 == 0
                idx = np.flatnonzero(inside)
                lab_g[idx[bars]] = Label.CROSSWALK
                lab_g[idx[~bars]] = Label.ROAD
        on_line, code = layers.lines.classify(xy, 0.5 * foot, cells)
        lab_g[on_line] = code[on_line]
    row = np.arange(P)  # each ray's row of tab.colors: its sky colour, or its ground class's
    row[g] = P + lab_g.astype(np.intp) * len(g) + np.arange(len(g))
    rgb = np.take(tab.colors, row, axis=0)  # one gather (np.take: faster than fancy indexing)

    front = None
    if boxes is not None and len(boxes.headings):
        t_box, k, face = _ray_boxes(cam, boxes)
        front = t_box < grid.ground_t  # ground_t is inf for sky rays
        if front.any():
            col = boxes.colors[k[front]].astype(np.float64) * _FACE_SHADE[face[front]][:, None]
            fog_b = (np.clip(t_box[front] / cfg.max_range, 0.0, 1.0) ** 2 * 0.65)[:, None]
            rgb[front] = np.clip(col, 0, 255) * (1 - fog_b) + SKY_HORIZON * fog_b

    s = cfg.supersample
    H, W = cfg.height, cfg.width
    sub = rgb.reshape(H, s, W, s, 3)
    if s == 2:  # the sum in numpy's order for mean(axis=(1, 3)) (checked bitwise), faster
        img = (((sub[:, 0, :, 0] + sub[:, 0, :, 1]) + sub[:, 1, :, 0]) + sub[:, 1, :, 1]) / 4
    else:
        img = sub.mean(axis=(1, 3))
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if not return_labels:
        return img
    labels = np.full(P, Label.SKY, dtype=np.uint8)
    labels[g] = lab_g
    if front is not None:
        labels[front] = Label.AGENT
    return img, labels.reshape(H, s, W, s).max(axis=(1, 3))
