"""The front camera: projection geometry, map markings where the map has them, occlusion."""

import numpy as np
import pytest

from geovla_core.maps import LineType
from geovla_core.scenes.camera import Camera, CameraConfig
from geovla_core.scenes.frames import world_to_ego_points
from geovla_core.scenes.layers import DASH_GAP_M, DASH_LENGTH_M
from geovla_core.scenes.render import Boxes, Label, render_front

CAM = Camera(CameraConfig())
S = CAM.config.supersample


def test_ground_rays_project_back_to_their_pixels():
    g = CAM.ground_grid
    idx = np.flatnonzero(g.hits_ground)[::97]
    uv, depth, vis = CAM.project(g.ground_xy[idx], scale=S)
    h, w = g.shape
    assert vis.all()
    np.testing.assert_array_equal(np.floor(uv[:, 1]).astype(int) * w + np.floor(uv[:, 0]).astype(int), idx)
    np.testing.assert_allclose(depth, g.ground_t[idx], rtol=1e-9)


def test_camera_height_and_horizon():
    # a far point straight ahead at camera height lies on the horizon row, pitched down by 5 deg
    uv, _, vis = CAM.project(np.array([[1e5, 0.0, CAM.config.mount_z]]))
    fx, _, _, cy = CAM.intrinsics()
    assert vis[0]
    assert uv[0, 1] == pytest.approx(cy - fx * np.tan(np.radians(CAM.config.pitch_deg)), abs=0.05)
    assert uv[0, 0] == pytest.approx(CAM.config.width / 2)


def _lane_pose(rmap, lane_id, s):
    lane = rmap.lanes[lane_id]
    return np.array([*lane.point_at(s), lane.heading_at(s)])


def _labels_at(labels, uv):
    return labels[np.floor(uv[:, 1] / S).astype(int), np.floor(uv[:, 0] / S).astype(int)]


def _visible(points_world, pose, x_range=(6.0, 30.0)):
    local = world_to_ego_points(points_world, pose)
    uv, _, vis = CAM.project(local, scale=S)
    keep = vis & (local[:, 0] > x_range[0]) & (local[:, 0] < x_range[1]) & (np.abs(local[:, 1]) < 10)
    return uv[keep]


@pytest.mark.parametrize("rel", ["commonroad/USA_US101-4_1_T-1.xml", "opendrive/curve_road_mixed.xodr",
                                 "opendrive/simple_4way_intersection.xodr"])
def test_solid_lines_of_the_map_are_painted_where_they_project(load, rel):
    rmap = load(rel)
    solid = [b.points for ln in rmap.lanes.values() for b in (ln.left, ln.right) if b.line_type == LineType.SOLID]
    assert solid, "the test map must have solid lines"
    pts = np.concatenate([_densify(p, 0.5) for p in solid])
    # the first pose along a drivable lane that sees at least 10 solid-line points 6-30 m ahead
    pose, uv = None, np.zeros((0, 2))
    for lane in (ln for ln in rmap.lanes.values() if ln.drivable and not ln.in_intersection):
        for s in np.arange(2.0, lane.length, 10.0):
            pose = _lane_pose(rmap, lane.id, s)
            uv = _visible(pts, pose)
            if len(uv) >= 10:
                break
        if len(uv) >= 10:
            break
    assert len(uv) >= 10
    _, labels = render_front(rmap, pose, camera=CAM, return_labels=True)
    hit = np.isin(_labels_at(labels, uv), Label.MARKINGS)
    assert hit.mean() > 0.97, f"only {hit.mean():.0%} of projected solid-line points land on marking pixels"
    # lane centres are 1.5+ m from any line: no marking there
    centres = np.concatenate([_densify(ln.centerline, 1.0) for ln in rmap.lanes.values()
                              if ln.drivable and ln.width > 2.8])
    uvc = _visible(centres, pose, (6.0, 25.0))
    assert len(uvc) >= 10
    assert not np.isin(_labels_at(labels, uvc), Label.MARKINGS).any()
    assert (_labels_at(labels, uvc) == Label.ROAD).mean() > 0.95


def test_dashed_lines_have_paint_on_dashes_and_none_in_gaps(load):
    rmap = load("commonroad/USA_US101-4_1_T-1.xml")
    lane_id = next(i for i, ln in rmap.lanes.items() if ln.left.line_type == LineType.DASHED)
    pose = _lane_pose(rmap, lane_id, 5.0)
    _, labels = render_front(rmap, pose, camera=CAM, return_labels=True)
    period = DASH_LENGTH_M + DASH_GAP_M
    on, off = [], []
    for ln in rmap.lanes.values():
        for b in (ln.left, ln.right):
            if b.line_type != LineType.DASHED:
                continue
            cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(b.points, axis=0), axis=1))])
            k = np.arange(int(cum[-1] // period))
            for s_arr, out in ((k * period + DASH_LENGTH_M / 2, on), (k * period + DASH_LENGTH_M + DASH_GAP_M / 2, off)):
                out.append(np.column_stack([np.interp(s_arr, cum, b.points[:, 0]), np.interp(s_arr, cum, b.points[:, 1])]))
    uv_on = _visible(np.concatenate(on), pose, (6.0, 20.0))
    uv_off = _visible(np.concatenate(off), pose, (6.0, 20.0))
    assert len(uv_on) >= 3 and len(uv_off) >= 3
    assert (_labels_at(labels, uv_on) == Label.DASHED).all()
    assert not np.isin(_labels_at(labels, uv_off), Label.MARKINGS).any()


def test_curves_look_like_curves(load):
    """On a curved road the painted line bends in the image, where the curved map line projects."""
    rmap = load("opendrive/simple_4way_intersection.xodr")  # its junction lanes turn on a 15 m radius
    best = None
    for lane in (ln for ln in rmap.lanes.values() if ln.drivable):
        for s in np.arange(0.0, max(lane.length - 15.0, 0.0), 2.0):
            h = lane.heading_at(np.array([s, s + 15.0]))
            turn = abs(float(np.angle(np.exp(1j * (h[1] - h[0])))))
            if best is None or turn > best[0]:
                best = (turn, lane, s)
    turn, lane, s = best
    assert turn > 0.5, "the junction should have a turning lane"
    pose = _lane_pose(rmap, lane.id, s)
    img, labels = render_front(rmap, pose, camera=CAM, return_labels=True)
    assert np.array_equal(img, render_front(rmap, pose, camera=CAM))  # deterministic
    side = lane.right if lane.right.line_type == LineType.SOLID else lane.left
    uv = _visible(_densify(side.points, 0.25), pose, (3.0, 30.0))
    assert len(uv) >= 10
    assert np.isin(_labels_at(labels, uv), Label.MARKINGS + (Label.CURB, Label.BORDER)).mean() > 0.95
    # the projected line is not straight in the image: residual of the best straight fit > 1 pixel
    A = np.column_stack([uv[:, 1], np.ones(len(uv))])
    resid = uv[:, 0] - A @ np.linalg.lstsq(A, uv[:, 0], rcond=None)[0]
    assert np.abs(resid).max() / S > 1.0


def test_boxes_occlude_the_road_and_each_other(load):
    rmap = load("commonroad/ZAM_Tutorial-1_1_T-1.xml")
    lane_id = next(iter(rmap.lanes))
    pose = _lane_pose(rmap, lane_id, 10.0)
    near = Boxes(np.array([[12.0, 0.0]]), np.array([0.0]), np.array([[4.5, 1.9, 1.6]]), np.array([[200, 0, 0]], np.uint8))
    both = Boxes(np.array([[12.0, 0.0], [25.0, 0.0]]), np.array([0.0, 0.3]), np.array([[4.5, 1.9, 1.6], [12, 2.5, 3.4]]),
                 np.array([[200, 0, 0], [0, 0, 200]], np.uint8))
    img0, lab0 = render_front(rmap, pose, None, CAM, return_labels=True)
    img1, lab1 = render_front(rmap, pose, near, CAM, return_labels=True)
    img2, lab2 = render_front(rmap, pose, both, CAM, return_labels=True)
    # the near box's rear face, projected, is agent-coloured and covers road that was there before
    uv, _, vis = CAM.project(np.array([[12.0 - 2.25, 0.0, 0.8]]))
    u, v = int(uv[0, 0]), int(uv[0, 1])
    assert vis[0] and lab1[v, u] == Label.AGENT and lab0[v, u] != Label.AGENT
    assert img1[v, u, 0] > 120 and img1[v, u, 2] < 60
    # behind the near car the far truck (taller) is visible above it, but not through it
    assert img2[v, u, 0] > 120 and img2[v, u, 2] < 60
    top_far = CAM.project(np.array([[25.0 - 6.0, 0.0, 3.0]]))[0][0]
    assert lab2[int(top_far[1]), int(top_far[0])] == Label.AGENT
    assert img2[int(top_far[1]), int(top_far[0]), 2] > 100
    assert (lab2 == Label.AGENT).sum() > (lab1 == Label.AGENT).sum()


def _densify(points, step):
    cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    s = np.arange(0, cum[-1], step)
    return np.column_stack([np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])])
