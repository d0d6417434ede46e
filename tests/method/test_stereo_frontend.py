"""The stereo front end (DESIGN §10): known geometry in, the same 3D segments out; the fast
fit against a plain-Python oracle; real images against their ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.recognition import project_segments
from shared.method.stereo import (
    FrontEndParams,
    RigCalibration,
    SegmentDisparityParams,
    detect_segments,
    fit_segment_disparity,
    scene_lines,
    stereo_edges,
    stereo_model,
)
from shared.method.stereo.segments import _as_lines
from shared.method.topomap import StereoModel
from tests.method.stereo_pairs import endpoint_errors, motorcycle_grey, rectangle, render_pair

RIG = RigCalibration(focal_px=500.0, cx_px=320.0, cy_px=240.0, baseline_m=0.12)

# the Middlebury 2014 motorcycle pair as scikit-image ships it (quarter size), DESIGN §10
MOTORCYCLE = RigCalibration(focal_px=994.978, cx_px=311.193, cy_px=254.877,
                            baseline_m=0.193001, doffs_px=31.086, width_px=741, height_px=500)


def _scene():
    """Three upright boards, turned, 1.6-2.6 m away, before a far wall."""
    boards = [rectangle((-0.55, 0.05, 1.8), 0.5, 0.7, 0.35, 210.0),
              rectangle((0.15, -0.1, 2.6), 0.6, 0.9, -0.25, 170.0),
              rectangle((0.75, 0.2, 1.6), 0.3, 0.5, 0.1, 30.0)]
    wall = rectangle((0.0, 0.0, 7.0), 14.0, 10.0, 0.0, 110.0)
    return [wall, *boards]


def _point_line_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    u = (b - a) / np.linalg.norm(b - a)
    rel = points - a
    return np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)


def test_known_3d_segments_come_back_within_tolerance():
    """Every vertical side of every board (a known 3D segment, an occluding edge against the
    wall) is detected, lifted, and triangulated onto its true 3D line: endpoint disparities
    within 0.35 px of the board's plane, 3D endpoints within 2.5 cm of the line."""
    quads = _scene()
    pair = render_pair(quads, RIG, np.random.default_rng(3))
    edges = stereo_edges(pair.left, pair.right, RIG)
    lines = edges.lines_px
    mid = 0.5 * (lines[:, :2] + lines[:, 2:])
    direction = lines[:, 2:] - lines[:, :2]
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    checked = 0
    for q, quad in enumerate(quads[1:], start=1):
        c = quad.corners_cam_m
        for a, b in ((c[0], c[3]), (c[1], c[2])):  # the two vertical sides
            uv = np.stack([RIG.focal_px * p[:2] / p[2] + [RIG.cx_px, RIG.cy_px] for p in (a, b)])
            t = (uv[1] - uv[0]) / np.linalg.norm(uv[1] - uv[0])
            normal = np.array([-t[1], t[0]])
            off = np.abs((mid - uv[0]) @ normal)
            parallel = np.abs(direction @ t) > math.cos(math.radians(2.0))
            candidates = np.flatnonzero((off < 1.5) & parallel & edges.lifted)
            assert candidates.size, f"board {q}: a side at {uv.round(1).tolist()} not lifted"
            i = candidates[np.argmax(np.linalg.norm(lines[candidates, 2:] -
                                                    lines[candidates, :2], axis=1))]
            ends = lines[i].reshape(2, 2)
            truth = pair.disparity_at(ends, np.array([q, q]))
            assert np.all(np.abs(edges.disparity_px[i] - truth) < 0.35), (
                f"board {q}: disparity {edges.disparity_px[i]} against {truth}")
            assert np.all(_point_line_distance(edges.segments_cam_m[i], a, b) < 0.025)
            checked += 1
    assert checked == 6


def test_sides_along_the_rows_are_lifted_within_a_looser_tolerance():
    """The boards' top and bottom sides lie within 10 deg of the image rows (the epipolar
    lines), where a flat-shaded face gives the matcher no texture: they are handled apart and
    come back, but less precisely than the vertical sides (measured over three renders: up
    to 0.94 px off, against 0.35 px for the vertical ones)."""
    quads = _scene()
    pair = render_pair(quads, RIG, np.random.default_rng(3))
    edges = stereo_edges(pair.left, pair.right, RIG)
    lines = edges.lines_px
    mid = 0.5 * (lines[:, :2] + lines[:, 2:])
    direction = lines[:, 2:] - lines[:, :2]
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    errors = []
    for q, quad in enumerate(quads[1:], start=1):
        c = quad.corners_cam_m
        for a, b in ((c[0], c[1]), (c[3], c[2])):  # the two horizontal sides
            uv = np.stack([RIG.focal_px * p[:2] / p[2] + [RIG.cx_px, RIG.cy_px] for p in (a, b)])
            t = (uv[1] - uv[0]) / np.linalg.norm(uv[1] - uv[0])
            assert abs(t[1]) < math.sin(math.radians(10.0))  # along the rows indeed
            off = np.abs((mid - uv[0]) @ np.array([-t[1], t[0]]))
            parallel = np.abs(direction @ t) > math.cos(math.radians(3.0))
            for i in np.flatnonzero((off < 1.5) & parallel & edges.lifted):
                truth = pair.disparity_at(lines[i].reshape(2, 2), np.array([q, q]))
                errors.extend(np.abs(edges.disparity_px[i] - truth))
    assert len(errors) >= 8  # most of the 6 sides come back
    assert max(errors) < 1.0 and np.median(errors) < 0.4, errors


def test_model_is_what_the_recognition_consumes():
    """The model is a StereoModel of float32 (N, 2, 3) left-camera segments that reproject,
    with the nominal rig the recognition uses, onto the scene's own lines; the scene is the
    (K, 4) px lines of the left image alone."""
    pair = render_pair(_scene(), RIG, np.random.default_rng(4))
    model = stereo_model(pair.left, pair.right, RIG, pan_rad=0.5)
    scene = scene_lines(pair.left)
    assert isinstance(model, StereoModel) and model.pan_rad == 0.5
    assert model.segments_cam_m.dtype == np.float32 and model.segments_cam_m.shape[1:] == (2, 3)
    assert model.n_segments >= 6 and scene.ndim == 2 and scene.shape[1] == 4
    assert np.all(model.segments_cam_m[..., 2] > 1.0)  # everything lies in front, in metres
    reprojected, idx = project_segments(model.segments_cam_m, RIG.stereo_rig(), 0.0)
    lifted = stereo_edges(pair.left, pair.right, RIG).lifted
    assert len(idx) == model.n_segments
    np.testing.assert_allclose(reprojected, scene[lifted][idx], atol=1e-3)


def test_recognition_runs_on_the_front_ends_scene_and_model():
    """Nothing downstream changes shape: a model built from one pair and scenes seen from
    0.3 m nearer and farther go through the recognition job, which reads the scale the move
    makes (boards 2.5-6 m away: about 1.1 and 0.9; measured 1.102 and 0.915)."""
    from shared.method.recognition import build_model_database, run_job
    from tests.method.stereo_pairs import Quad

    rng = np.random.default_rng(11)
    quads = [rectangle((0.0, 0.0, 8.0), 20.0, 12.0, 0.0, 100.0)]
    for _ in range(40):
        z = rng.uniform(2.5, 6.0)
        quads.append(rectangle((rng.uniform(-0.6, 0.6) * z, rng.uniform(-0.4, 0.4) * z, z),
                               rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.9),
                               rng.uniform(-0.6, 0.6), float(rng.uniform(20, 240))))
    here = render_pair(quads, RIG, np.random.default_rng(1))
    model = stereo_model(here.left, here.right, RIG)
    database = build_model_database(model.segments_cam_m, 0.0, rig=RIG.stereo_rig())
    scales = {}
    for forward_m in (0.0, 0.3, -0.3):
        moved = [Quad(q.corners_cam_m - [0.0, 0.0, forward_m], q.albedo) for q in quads]
        view = render_pair(moved, RIG, np.random.default_rng(2))
        result = run_job(scene_lines(view.left), database)
        assert result.trusted, forward_m
        scales[forward_m] = result.scale
    assert scales[0.0] == pytest.approx(1.0, abs=0.01)
    assert 1.05 < scales[0.3] < 1.2 and 0.85 < scales[-0.3] < 0.95, scales


def _plain_fit(d: list[float], valid: list[bool], p: SegmentDisparityParams,
               along_rows: bool) -> tuple[float, float] | None:
    """The fit along one segment, written out plainly: the oracle of the vectorised one."""
    k = p.samples
    t = [(i + 0.5) / k for i in range(k)]
    half = k // 2

    def lower_median(xs: list[float]) -> float:
        xs = sorted(xs)
        return xs[(len(xs) - 1) // 2]

    first = [d[i] for i in range(half) if valid[i]]
    second = [d[i] for i in range(half, k) if valid[i]]
    if not first or not second:
        return None
    t1, t2 = sum(t[:half]) / half, sum(t[half:]) / (k - half)
    b = (lower_median(second) - lower_median(first)) / (t2 - t1)
    a = lower_median(first) - b * t1
    w = [0.0] * k
    sigma = math.inf
    for _ in range(p.iterations):
        res = [abs(d[i] - (a + b * t[i])) for i in range(k)]
        sigma = max(1.4826 * lower_median([res[i] for i in range(k) if valid[i]]),
                    p.min_sigma_px)
        w = [min(1.0, sigma / max(res[i], 1e-12 * sigma)) if valid[i] and res[i] < 3 * sigma
             else 0.0 for i in range(k)]
        s0, s1 = sum(w), sum(wi * ti for wi, ti in zip(w, t, strict=True))
        s2 = sum(wi * ti * ti for wi, ti in zip(w, t, strict=True))
        sd = sum(wi * di for wi, di in zip(w, d, strict=True))
        std = sum(wi * ti * di for wi, ti, di in zip(w, t, d, strict=True))
        det = s0 * s2 - s1 * s1
        if det <= 1e-9:
            return None
        b = (s0 * std - s1 * sd) / det
        a = (sd - b * s1) / s0
    inliers = [wi > 0 for wi in w]
    need = p.epipolar_min_inlier_frac if along_rows else p.min_inlier_frac
    bound = p.epipolar_max_sigma_px if along_rows else p.max_sigma_px
    if not (any(inliers[:half]) and any(inliers[half:])) or sum(inliers) < need * k \
            or sigma > bound:
        return None
    return a, a + b


def test_vectorised_fit_matches_the_plain_oracle():
    """Random segments over an affine disparity with gross mismatches and holes: the
    vectorised fit lifts the same segments, at the same endpoint disparities."""
    rng = np.random.default_rng(7)
    h, w = 120, 160
    vv, uu = np.mgrid[0:h, 0:w]
    disparity = (20.0 + 0.03 * uu - 0.02 * vv + rng.normal(0, 0.1, (h, w))).astype(np.float32)
    gross = rng.random((h, w)) < 0.15
    disparity[gross] += rng.uniform(-8, 8, gross.sum()).astype(np.float32)
    disparity[rng.random((h, w)) < 0.2] = np.nan
    disparity[:, 100:110] = np.nan  # a band without any match
    start = rng.uniform([0, 0], [w, h], (300, 2))
    end = start + rng.normal(0, 25, (300, 2))
    lines = np.concatenate([start, np.clip(end, 0, [w - 1, h - 1])], axis=1)
    p = SegmentDisparityParams()
    fit = fit_segment_disparity(lines, disparity, p)
    col = lambda x: int(min(max(round(x), 0), w - 1))  # noqa: E731
    row = lambda y: int(min(max(round(y), 0), h - 1))  # noqa: E731
    lifted = 0
    for i, (x1, y1, x2, y2) in enumerate(lines):
        ts = [(k + 0.5) / p.samples for k in range(p.samples)]
        d = [float(disparity[row(y1 + s * (y2 - y1)), col(x1 + s * (x2 - x1))]) for s in ts]
        along = abs(y2 - y1) < math.hypot(x2 - x1, y2 - y1) * math.sin(
            math.radians(p.epipolar_angle_deg))
        want = _plain_fit([0.0 if math.isnan(x) else x for x in d],
                          [not math.isnan(x) for x in d], p, along)
        assert fit.lifted[i] == (want is not None), f"segment {i}"
        if want is not None:
            lifted += 1
            np.testing.assert_allclose(fit.disparity_px[i], want, atol=1e-6)
    assert 100 < lifted < 300  # both outcomes are exercised


def test_fit_rejects_a_segment_across_a_depth_jump_and_keeps_an_affine_one():
    disparity = np.full((50, 100), 10.0, np.float32)
    disparity[:, 50:] = 30.0  # a depth jump half-way along the row
    slanted = np.tile((5.0 + 0.1 * np.arange(100)).astype(np.float32), (50, 1))
    across = np.array([[20.0, 10.0, 80.0, 40.0]])
    fit = fit_segment_disparity(across, disparity)
    assert not fit.lifted[0] and np.all(np.isnan(fit.disparity_px[0]))
    fit = fit_segment_disparity(across, slanted)
    assert fit.lifted[0]
    np.testing.assert_allclose(fit.disparity_px[0], [7.0, 13.0], atol=0.1)


def test_rig_triangulates_with_doffs():
    z = np.array([1.0, 2.5, 10.0])
    d = MOTORCYCLE.disparity_px(z)
    np.testing.assert_allclose(d, MOTORCYCLE.focal_px * MOTORCYCLE.baseline_m / z - 31.086)
    np.testing.assert_allclose(MOTORCYCLE.depth_m(d), z)
    points = MOTORCYCLE.triangulate(np.array([[MOTORCYCLE.cx_px + 100.0, MOTORCYCLE.cy_px]] * 3),
                                    d)
    np.testing.assert_allclose(points[:, 2], z)
    np.testing.assert_allclose(points[:, 0], 100.0 * z / MOTORCYCLE.focal_px)
    assert np.all(np.isnan(MOTORCYCLE.triangulate(np.zeros((1, 2)), np.array([-40.0]))))


def test_both_opencv_segment_shapes_are_read():
    four = np.array([[1, 2, 3, 4], [5, 6, 7, 8]], np.float32)
    np.testing.assert_array_equal(_as_lines(four.reshape(-1, 1, 4)), four)  # OpenCV 4.x
    np.testing.assert_array_equal(_as_lines(four), four)  # OpenCV 5
    assert _as_lines(None).shape == (0, 4)


@pytest.mark.parametrize("detector", ["lsd", "hough"])
def test_detectors_find_the_boards_sides(detector):
    from shared.method.stereo import SegmentParams

    pair = render_pair(_scene(), RIG, np.random.default_rng(5))
    lines = detect_segments(pair.left, SegmentParams(detector=detector))
    length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
    assert len(lines) >= 12 and length.min() >= 10.0


@pytest.mark.parametrize(("left", "right", "message"), [
    (np.zeros((480, 640), np.float32), np.zeros((480, 640), np.uint8), "8-bit grey"),
    (np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640, 3), np.uint8), "one (H, W) grey"),
    (np.zeros((480, 640), np.uint8), np.zeros((480, 600), np.uint8), "differ in size"),
    (np.zeros((240, 320), np.uint8), np.zeros((240, 320), np.uint8), "calibration is for 640"),
])
def test_bad_frames_get_a_clear_error(left, right, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        stereo_edges(left, right, RIG)


def test_bad_settings_get_a_clear_error():
    from shared.method.stereo import DisparityParams, SegmentParams

    with pytest.raises(ValueError, match="multiple of 16"):
        DisparityParams(num_disparities=50)
    with pytest.raises(ValueError, match="pyramid_levels must be 0, 1 or 2"):
        DisparityParams(pyramid_levels=3)
    with pytest.raises(ValueError, match="unknown segment detector"):
        SegmentParams(detector="sobel")
    with pytest.raises(ValueError, match="lsd_scale must be in"):
        SegmentParams(lsd_scale=0.0)
    with pytest.raises(ValueError, match="baseline_m > 0"):
        RigCalibration(focal_px=500.0, cx_px=320.0, cy_px=240.0, baseline_m=0.0)


@pytest.mark.parametrize(("lsd_scale", "pyramid_levels"), [(0.8, 0), (0.8, 1), (0.5, 1)])
def test_motorcycle_pair_against_its_ground_truth(lsd_scale, pyramid_levels):
    """Real images nobody here made (DESIGN §10's goal): at least 80 % of the segments longer
    than 20 px lifted, median endpoint disparity error at most 0.5 px (measured: 86 % and
    0.22 px by default, 86 % and 0.41 px with SGBM at half size, 84 % and 0.43 px with LSD at
    scale 0.5 too)."""
    from shared.method.stereo import DisparityParams, SegmentParams

    left, right, truth = motorcycle_grey()
    params = FrontEndParams(segments=SegmentParams(lsd_scale=lsd_scale),
                            disparity=DisparityParams(pyramid_levels=pyramid_levels))
    edges = stereo_edges(left, right, MOTORCYCLE, params)
    long, err = endpoint_errors(edges.lines_px, edges.disparity_px, truth)
    lifted = np.count_nonzero(long & edges.lifted)
    assert long.sum() > 300
    assert lifted >= 0.8 * long.sum(), f"{lifted} of {long.sum()} lifted"
    assert np.median(err) <= 0.5, f"median endpoint disparity error {np.median(err):.3f} px"
    z = edges.segments_cam_m[edges.lifted][..., 2]
    assert np.all((z > 0.5) & (z < 24.0))  # the scene is about 2-6 m from the rig
