"""The view renderer: projection, clipping, occlusion, stereo."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from services.cli.bench.render import benchmark_view_ms, random_free_poses
from shared.method.camera import CameraPose, StereoRig, camera_pose, project_points, triangulate
from shared.method.geometry import Pose2D, rotation_xyz
from shared.sim.render import RenderParams, render_stereo, render_view
from shared.sim.world import World

RIG = StereoRig()
#: camera at the origin looking along +z: camera frame = world frame
EYE = CameraPose(np.eye(3), np.zeros(3))
TOWARDS_CAMERA = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def poses(world0) -> list[Pose2D]:
    return random_free_poses(world0, 6, np.random.default_rng(3), clearance_m=0.5)


def u_of(x: float, z: float) -> float:
    return RIG.fx_px * x / z + RIG.cx_px


def quad_z(x0: float, x1: float, y0: float, y1: float, z: float) -> np.ndarray:
    """A quad in the plane z = const (facing the camera at the origin)."""
    return np.array([[[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]])


def seg(p: tuple[float, float, float], q: tuple[float, float, float]) -> np.ndarray:
    return np.array([[p, q]], dtype=np.float64)


def render(segments: np.ndarray, faces: np.ndarray | None = None, cam: CameraPose = EYE):
    normals = None if faces is None else np.repeat(TOWARDS_CAMERA[None], len(faces), axis=0)
    return render_view(World.from_arrays(segments, faces, normals), RIG, cam)


# ---------------------------------------------------------------------------- projection


def test_projection_agrees_with_cv2_project_points():
    rng = np.random.default_rng(0)
    rig = RIG.with_(rotation_error=rotation_xyz(0.002, -0.001, 0.003))
    cam = camera_pose(Pose2D(3.0, -2.0, 0.7), rig, pan_rad=0.4)
    # random segments whose endpoints image inside the picture, 1-10 m deep
    uv = rng.uniform([20, 20], [620, 460], size=(300, 2, 2))
    z = rng.uniform(1.0, 10.0, size=(300, 2, 1))
    pc = np.concatenate([(uv - [RIG.cx_px, RIG.cy_px]) / RIG.fx_px * z, z], axis=-1)
    long_enough = np.linalg.norm(uv[:, 1] - uv[:, 0], axis=1) > 15
    segments = cam.to_world(pc[long_enough])
    view = render_view(World.from_arrays(segments), rig, cam)
    assert len(view) == len(segments)
    rvec, _ = cv2.Rodrigues(cam.R_wc)
    tvec = -cam.R_wc @ cam.centre_m
    want, _ = cv2.projectPoints(segments.reshape(-1, 3), rvec, tvec, rig.K, np.zeros(5))
    want = want.reshape(-1, 4)[view.source_index]
    np.testing.assert_allclose(view.lines_px, want, atol=1e-6)


def test_endpoints_lie_on_their_source_segment_and_project_to_the_lines(world0, poses):
    for pose in poses:
        cam = camera_pose(pose, RIG)
        view = render_view(world0, RIG, cam)
        assert len(view) > 0
        np.testing.assert_allclose(project_points(view.endpoints_cam, RIG).reshape(-1, 4),
                                   view.lines_px, atol=1e-6)
        pw = cam.to_world(view.endpoints_cam)  # (K, 2, 3)
        src = world0.segments[view.source_index]
        d = src[:, 1] - src[:, 0]
        t = np.einsum("kej,kj->ke", pw - src[:, :1], d) / np.einsum("kj,kj->k", d, d)[:, None]
        assert np.all((t > -1e-9) & (t < 1 + 1e-9))
        off = pw - (src[:, :1] + t[..., None] * d[:, None])
        assert np.abs(off).max() < 1e-9
        # inside the picture, no shorter than the minimum, within near and far
        assert view.lines_px.min() >= -1e-9
        assert view.lines_px[:, [0, 2]].max() <= RIG.width_px - 1 + 1e-9
        assert view.lines_px[:, [1, 3]].max() <= RIG.height_px - 1 + 1e-9
        lengths = np.hypot(*(view.lines_px[:, 2:] - view.lines_px[:, :2]).T)
        assert lengths.min() >= RIG.min_length_px - 1e-9
        z = view.endpoints_cam[..., 2]
        assert z.min() >= RIG.near_m - 1e-9 and z.max() <= RIG.far_m + 1e-9


def test_noise_free_triangulation_recovers_the_3d_points(world0, poses):
    for pose in poses[:3]:
        cam = camera_pose(pose, RIG, pan_rad=1.0)
        left, right = render_stereo(world0, RIG, cam)
        lp, rp = left.lines_px.reshape(-1, 2, 2), right.reshape(-1, 2, 2)
        np.testing.assert_allclose(lp[..., 1], rp[..., 1], atol=1e-9)  # rectified: same rows
        disparity = lp[..., 0] - rp[..., 0]
        assert disparity.min() > 0
        np.testing.assert_allclose(triangulate(lp, disparity, RIG), left.endpoints_cam, atol=1e-6)
        # the right lines are what the right camera sees of the same 3D points
        rc = cam.right(RIG.baseline_m)
        rvec, _ = cv2.Rodrigues(rc.R_wc)
        pts = cam.to_world(left.endpoints_cam).reshape(-1, 3)
        want, _ = cv2.projectPoints(pts, rvec, -rc.R_wc @ rc.centre_m, RIG.K, np.zeros(5))
        np.testing.assert_allclose(right, want.reshape(-1, 4), atol=1e-6)


# ---------------------------------------------------------------------------- clipping


def test_near_and_far_planes_clip_segments():
    view = render(np.concatenate([seg((0.05, 0.1, 0.1), (0.05, 0.1, 3.0)),
                                  seg((-0.5, 0.2, 5.0), (-0.5, 0.2, 20.0))]))
    assert sorted(view.source_index.tolist()) == [0, 1]
    near = view.endpoints_cam[view.source_index == 0][0]
    far = view.endpoints_cam[view.source_index == 1][0]
    near = near[np.argsort(near[:, 2])]
    far = far[np.argsort(far[:, 2])]
    np.testing.assert_allclose(near, [[0.05, 0.1, RIG.near_m], [0.05, 0.1, 3.0]], atol=1e-9)
    np.testing.assert_allclose(far, [[-0.5, 0.2, 5.0], [-0.5, 0.2, RIG.far_m]], atol=1e-9)
    # entirely behind the camera or beyond the far plane: nothing
    assert len(render(seg((0.0, 0.0, -1.0), (1.0, 0.0, 0.2)))) == 0
    assert len(render(seg((0.0, 0.0, 12.5), (1.0, 0.0, 15.0)))) == 0


def test_the_image_rectangle_clips_segments():
    view = render(seg((-10.0, 0.5, 5.0), (10.0, 0.5, 5.0)))
    assert len(view) == 1
    x = np.sort(view.lines_px[0, [0, 2]])
    np.testing.assert_allclose(x, [0.0, RIG.width_px - 1.0], atol=1e-9)
    assert view.lines_px[0, 1] == pytest.approx(RIG.cy_px + 50.0)
    np.testing.assert_allclose(np.sort(view.endpoints_cam[0, :, 0]),
                               [-RIG.cx_px * 5 / RIG.fx_px, (RIG.width_px - 1 - RIG.cx_px) * 5 / RIG.fx_px])


def test_pieces_shorter_than_the_minimum_are_dropped():
    # 8 px and 12 px long at 5 m
    assert len(render(seg((0.0, 0.0, 5.0), (0.08, 0.0, 5.0)))) == 0
    assert len(render(seg((0.0, 0.0, 5.0), (0.12, 0.0, 5.0)))) == 1
    # a long segment of which only 8 px (12 px) show beside a wall's edge at u = 320
    wall = quad_z(-10.0, 0.0, -3.0, 3.0, 3.0)
    assert len(render(seg((-2.0, 0.1, 5.0), (0.08, 0.1, 5.0)), wall)) == 0
    assert len(render(seg((-2.0, 0.1, 5.0), (0.12, 0.1, 5.0)), wall)) == 1


# ---------------------------------------------------------------------------- occlusion


def test_a_wall_hides_what_is_behind_it():
    wall = quad_z(-10.0, 10.0, -3.0, 3.0, 3.0)
    assert len(render(seg((-1.0, 0.2, 5.0), (1.0, 0.2, 5.0)), wall)) == 0
    assert len(render(seg((-1.0, 0.2, 2.0), (1.0, 0.2, 2.0)), wall)) == 1  # in front of it
    # one-sided: the same quad seen from its back occludes nothing
    back = World.from_arrays(seg((-1.0, 0.2, 5.0), (1.0, 0.2, 5.0)), wall, -TOWARDS_CAMERA[None])
    assert len(render_view(back, RIG, EYE)) == 1


@pytest.mark.parametrize("z_wall", [1.5, 3.0, 6.0])
def test_a_segment_half_behind_a_wall_keeps_its_visible_half(z_wall):
    wall = quad_z(-10.0, 0.0, -3.0, 3.0, z_wall)  # its edge images at u = 320
    view = render(seg((-2.0, 0.3, z_wall + 2.0), (2.0, 0.3, z_wall + 2.0)), wall)
    assert len(view) == 1
    u = np.sort(view.lines_px[0, [0, 2]])
    assert u[0] == pytest.approx(RIG.cx_px, abs=0.5)  # within half a pixel of the true edge
    assert u[1] == pytest.approx(u_of(2.0, z_wall + 2.0), abs=1e-9)
    hidden_end = view.endpoints_cam[0, np.argmin(view.lines_px[0, [0, 2]])]
    np.testing.assert_allclose(hidden_end, [0.0, 0.3, z_wall + 2.0], atol=0.5 * (z_wall + 2) / 500)


def test_a_post_splits_a_segment_into_two_pieces():
    post = quad_z(-0.2, 0.2, -3.0, 3.0, 2.0)  # images over u in [270, 370]
    view = render(seg((-3.0, 0.1, 6.0), (3.0, 0.1, 6.0)), post)
    assert len(view) == 2
    inner = np.sort(np.concatenate([view.lines_px[:, 0], view.lines_px[:, 2]]))[1:3]
    np.testing.assert_allclose(inner, [u_of(-0.2, 2.0), u_of(0.2, 2.0)], atol=0.5)
    assert np.all(view.source_index == 0)


def test_segments_on_a_face_stay_visible():
    # a poster on a wall 3 m away and one on a wall 11 m away, seen square on
    for z in (3.0, 11.0):
        wall = quad_z(-10.0, 10.0, -3.0, 3.0, z)
        a, b, c, d = (-0.5, -0.3, z), (0.5, -0.3, z), (0.5, 0.4, z), (-0.5, 0.4, z)
        poster = np.concatenate([seg(a, b), seg(b, c), seg(c, d), seg(d, a)])
        view = render(poster, wall)
        assert sorted(view.source_index.tolist()) == [0, 1, 2, 3]
        full = project_points(poster, RIG).reshape(-1, 4)
        np.testing.assert_allclose(view.lines_px, full[view.source_index], atol=1e-9)


def test_edges_on_a_grazing_wall_stay_visible_and_its_far_side_stays_hidden():
    # a wall along the line of sight, 1 m to the right, facing the camera (normal -x)
    wall = np.array([[[1.0, -1.0, 0.5], [1.0, -1.0, 12.0], [1.0, 1.2, 12.0], [1.0, 1.2, 0.5]]])
    normals = np.array([[-1.0, 0.0, 0.0]])
    lines = np.concatenate([
        seg((1.0, 0.2, 2.0), (1.0, 0.2, 10.0)),  # on the wall
        seg((0.95, -0.3, 2.0), (0.95, -0.3, 10.0)),  # 5 cm in front of it (a frame, a rail)
        seg((1.1, 0.5, 2.0), (1.1, 0.5, 10.0)),  # its far face, 0.1 m behind
    ])
    view = render_view(World.from_arrays(lines, wall, normals), RIG, EYE)
    assert sorted(view.source_index.tolist()) == [0, 1]
    full = project_points(lines, RIG).reshape(-1, 4)
    np.testing.assert_allclose(view.lines_px, full[view.source_index], atol=1e-9)


def test_either_guard_alone_keeps_a_line_on_a_grazing_wall_visible():
    """Two guards keep a face from hiding its own edges at pixel resolution: the face's
    depth change over the half pixel between pixel centre and sample, and the list of
    faces each segment lies on. Either suffices; without both the line breaks up."""
    wall = np.array([[[1.0, -1.0, 0.5], [1.0, -1.0, 12.0], [1.0, 1.2, 12.0], [1.0, 1.2, 0.5]]])
    on_wall = seg((1.0, 0.2, 2.0), (1.0, 0.2, 11.0))
    world = World.from_arrays(on_wall, wall, np.array([[-1.0, 0.0, 0.0]]))
    no_list = dataclasses.replace(world, segment_faces=np.full((1, 1), -1, np.int32))
    no_slack = RenderParams(pixel_slack_px=0.0)
    full = project_points(on_wall, RIG).reshape(-1, 4)
    for w, params in ((world, RenderParams()), (no_list, RenderParams()), (world, no_slack)):
        view = render_view(w, RIG, EYE, params)
        np.testing.assert_allclose(view.lines_px, full, atol=1e-9)
    broken = render_view(no_list, RIG, EYE, no_slack)
    shown = np.hypot(*(broken.lines_px[:, 2:] - broken.lines_px[:, :2]).T).sum()
    assert shown < np.hypot(*(full[0, 2:] - full[0, :2])) - 5.0


def test_the_far_face_of_a_thin_wall_is_hidden_up_to_the_far_plane():
    for z in (2.0, 6.0, 11.8):
        wall = quad_z(-20.0, 20.0, -3.0, 3.0, z)
        behind = seg((-0.5 * z / 3, 0.1, z + 0.1), (0.5 * z / 3, 0.1, z + 0.1))
        assert len(render(behind, wall)) == 0


def test_the_world_view_agrees_with_ray_casting(world0, poses):
    """Points on the visible pieces are hidden by no face 10 cm or more in front of them
    (exact ray-quad intersection), save a few exactly behind a silhouette."""
    rng = np.random.default_rng(11)
    bad = total = 0
    for pose in poses:
        cam = camera_pose(pose, RIG)
        view = render_view(world0, RIG, cam)
        frac = rng.uniform(0.1, 0.9, len(view))
        a, b = view.endpoints_cam[:, 0], view.endpoints_cam[:, 1]
        s = frac * a[:, 2] / (frac * a[:, 2] + (1 - frac) * b[:, 2])  # image fraction -> 3D
        pts = cam.to_world(a + s[:, None] * (b - a))
        bad += int(_hidden_by_a_face(world0, cam, pts, margin_m=0.1).sum())
        total += len(pts)
    assert total > 500
    assert bad / total < 0.005


def _hidden_by_a_face(world0: World, cam: CameraPose, pts: np.ndarray, margin_m: float):
    """(P,) True where some face crosses the ray from the camera to each point more than
    `margin_m` before the point (exact ray-quad intersection)."""
    f, n = world0.faces, world0.face_normals
    edges = np.roll(f, -1, axis=1) - f
    inside_ref = np.cross(edges, f.mean(1)[:, None] - f)
    ray = pts - cam.centre_m
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("mj,mj->m", n, f[:, 0] - cam.centre_m)[None] / (ray @ n.T)
    dist = np.linalg.norm(ray, axis=1)[:, None]
    p_i, m_i = np.nonzero((t > 0) & (t * dist < dist - margin_m))
    hit = cam.centre_m + t[p_i, m_i, None] * ray[p_i]
    inside = np.all(np.einsum("kej,kej->ke", np.cross(edges[m_i], hit[:, None] - f[m_i]),
                              inside_ref[m_i]) > 0, axis=1)
    hidden = np.zeros(len(pts), bool)
    hidden[p_i[inside]] = True
    return hidden


def test_what_the_view_leaves_out_is_hidden_by_ray_casting(world0, poses):
    """Points of segments well inside the frustum that no visible piece covers are hidden
    by some face, save a few on stretches too short to keep."""
    rng = np.random.default_rng(12)
    missed = total = 0
    for pose in poses:
        cam = camera_pose(pose, RIG)
        view = render_view(world0, RIG, cam)
        src = world0.segments[view.source_index]
        d = src[:, 1] - src[:, 0]
        pw = cam.to_world(view.endpoints_cam)
        tp = np.sort(np.einsum("kej,kj->ke", pw - src[:, :1], d) / np.einsum("kj,kj->k", d, d)[:, None])
        si = rng.integers(len(world0.segments), size=5000)
        t = rng.uniform(0.0, 1.0, 5000)
        seg_w = world0.segments[si]
        pts = seg_w[:, 0] + t[:, None] * (seg_w[:, 1] - seg_w[:, 0])
        pc = cam.to_camera(pts)
        uv = project_points(pc, RIG)
        ends = project_points(cam.to_camera(seg_w), RIG)
        long_px = np.hypot(*(ends[:, 1] - ends[:, 0]).T) > 40
        ok = (pc[:, 2] > RIG.near_m + 0.1) & (pc[:, 2] < RIG.far_m - 0.2) & long_px
        ok &= np.all((uv > 2) & (uv < [RIG.width_px - 3, RIG.height_px - 3]), axis=1)
        ok &= np.all(cam.to_camera(seg_w)[..., 2] > RIG.near_m, axis=1)
        covered = np.array([np.any((view.source_index == s_) & (tp[:, 0] <= t_) & (t_ <= tp[:, 1]))
                            for s_, t_ in zip(si[ok], t[ok], strict=True)])
        shown = ~_hidden_by_a_face(world0, cam, pts[ok], margin_m=0.0)
        missed += int(np.sum(shown & ~covered))
        total += int(ok.sum())
    assert total > 800
    assert missed / total < 0.01, (missed, total)


def test_an_empty_view_has_the_documented_shapes():
    view = render(seg((0.0, 0.0, -2.0), (1.0, 0.0, -2.0)))
    assert view.lines_px.shape == (0, 4)
    assert view.source_index.shape == (0,)
    assert view.endpoints_cam.shape == (0, 2, 3)
    assert view.cam is EYE


def test_benchmark_reports_times_and_line_counts(world0):
    report = benchmark_view_ms(world0, n=3, seed=1)
    assert report["views"] == 3 and report["world_segments"] == len(world0.segments)
    assert report["median_ms"] > 0 and report["max_lines"] >= report["median_lines"] > 0
