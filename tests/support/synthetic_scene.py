"""A small synthetic indoor view for recognition tests: boxes, desks and wall items 3-5 m ahead.

The node sits at the world origin looking along +x (world frame: x east, y north, z up). No
occlusion: every segment in front of the camera is projected (`recognition.project_segments`).
"""

from __future__ import annotations

import numpy as np

from shared.method.camera import CameraPose, StereoRig, camera_pose, triangulate
from shared.method.geometry import Pose2D
from shared.method.recognition import clip_to_view, project_segments
from shared.sim.perturbation import PerturbationProfile, perturb_disparity, perturb_lines


def _box(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 12 edges (12, 2, 3) of an axis-aligned box."""
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
             (0, 4), (1, 5), (2, 6), (3, 7)]
    return np.array([[c[i], c[j]] for i, j in edges])


def _rect_x(x: float, y0: float, y1: float, z0: float, z1: float) -> np.ndarray:
    """A rectangle (4, 2, 3) on the wall plane x = const."""
    p = np.array([[x, y0, z0], [x, y1, z0], [x, y1, z1], [x, y0, z1]])
    return np.array([[p[k], p[(k + 1) % 4]] for k in range(4)])


def synthetic_world(seed: int = 0) -> np.ndarray:
    """About 200 world segments (N, 2, 3) m: a back wall at 5 m with posters and a door frame,
    boxes and desks at 3-4.5 m, a few slanted items. Deterministic for a seed."""
    rng = np.random.default_rng(seed)
    segs: list[np.ndarray] = []
    # the back wall: its outline and floor/ceiling lines
    segs.append(_rect_x(5.2, -3.0, 3.0, 0.0, 2.5))
    for _ in range(9):  # posters, boards, windows
        w, h = rng.uniform(0.3, 1.0), rng.uniform(0.3, 0.8)
        y0, z0 = rng.uniform(-2.8, 2.8 - w), rng.uniform(0.6, 2.3 - h)
        segs.append(_rect_x(5.2 - rng.uniform(0.0, 0.02), y0, y0 + w, z0, z0 + h))
    segs.append(_rect_x(5.19, 1.2, 2.1, 0.0, 2.05))  # door frame
    for _ in range(9):  # boxes, cabinets, desks
        size = rng.uniform([0.3, 0.3, 0.3], [0.9, 1.2, 1.1])
        x0, y0 = rng.uniform(3.0, 4.6 - size[0]), rng.uniform(-2.2, 2.2 - size[1])
        segs.append(_box(np.array([x0, y0, 0.0]), np.array([x0, y0, 0.0]) + size))
    for _ in range(24):  # slanted clutter: cables, lamp arms, leaning boards
        p = rng.uniform([3.0, -2.5, 0.1], [5.1, 2.5, 2.2])
        d = rng.normal(size=3)
        segs.append(np.array([[p, p + rng.uniform(0.15, 0.7) * d / np.linalg.norm(d)]]))
    return np.concatenate(segs, axis=0)


def camera_of(robot: Pose2D, rig: StereoRig | None = None) -> CameraPose:
    return camera_pose(robot, rig or StereoRig())


def view_lines(world_segments: np.ndarray, robot: Pose2D, rig: StereoRig | None = None) -> np.ndarray:
    """The noise-free 2D view (K, 4) px of the world from a robot pose (no occlusion)."""
    rig = rig or StereoRig()
    cam = camera_pose(robot, rig)
    lines, _ = project_segments(cam.to_camera(world_segments), rig)
    return lines


def model_segments(world_segments: np.ndarray, node: Pose2D, rig: StereoRig | None = None) -> np.ndarray:
    """The noise-free 3D model (N, 2, 3) in the node's camera frame: the visible parts of the
    segments (clipped to the view frustum, at least the rig's minimum length in the image)."""
    rig = rig or StereoRig()
    clipped, _ = clip_to_view(camera_pose(node, rig).to_camera(world_segments), rig)
    _, keep = project_segments(clipped, rig)
    return clipped[keep]


def noisy_view(world_segments: np.ndarray, robot: Pose2D, profile: PerturbationProfile,
               rng: np.random.Generator, rig: StereoRig | None = None) -> np.ndarray:
    """A sampled scene: the view perturbed by sources 1-5, short pieces dropped."""
    rig = rig or StereoRig()
    lines = perturb_lines(view_lines(world_segments, robot, rig), profile, rng).lines_px
    return lines[np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1]) >= rig.min_length_px]


def noisy_model(world_segments: np.ndarray, node: Pose2D, profile: PerturbationProfile,
                rng: np.random.Generator, rig: StereoRig | None = None) -> np.ndarray:
    """A 3D stereo edge model as `shared.sim.stereo_head.capture_model` makes one (sources 1-7 on the
    nominal rig): perturbed left lines, their true 3D points, perturbed disparities,
    triangulation."""
    rig = rig or StereoRig()
    clipped, _ = clip_to_view(camera_pose(node, rig).to_camera(world_segments), rig)
    lines, keep = project_segments(clipped, rig)
    src3d = clipped[keep]
    pert = perturb_lines(lines, profile, rng)
    seg3 = src3d[pert.source_index]
    za, zb = seg3[:, 0, 2:3], seg3[:, 1, 2:3]
    t = np.clip(pert.source_t, 0.0, 1.0)[..., None]
    s = t * za[:, None] / (t * za[:, None] + (1.0 - t) * zb[:, None])
    points = seg3[:, :1] + s * (seg3[:, 1:2] - seg3[:, :1])
    disparity = perturb_disparity(
        rig.fx_px * rig.baseline_m / points[..., 2], profile, rng, min_disparity_px=1.0)
    ok = np.all(disparity.valid, axis=1)
    return triangulate(pert.lines_px.reshape(-1, 2, 2)[ok], disparity.disparity_px[ok], rig)
