"""Recognition of one job: labelling against the scaled model database, position, scale."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method import pgh
from shared.method import recognition as R
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.method.recognition.lines import (
    clip_lines,
    longest_lines,
    reference_point,
    scale_lines,
    signed_distances,
)
from shared.method.recognition.model_database import measure_scale_ratio
from shared.method.recognition.position_hough import PositionVotes, hough_position, position_votes
from shared.method.recognition.projection import rotate_model
from shared.sim.perturbation import DetectorNoise, profile
from tests.support.result_compare import assert_same_result
from tests.support.synthetic_scene import model_segments, noisy_view, synthetic_world, view_lines

RIG = StereoRig()
NODE = Pose2D(0.0, 0.0, 0.0)
CENTRE = np.array([320.0, 240.0])


@pytest.fixture(scope="module")
def scene(synthetic_world0: np.ndarray) -> np.ndarray:
    return view_lines(synthetic_world0, NODE)


@pytest.fixture(scope="module")
def db(scene: np.ndarray) -> R.ScaledModelDatabase:
    return R.build_database(scene)


def scaled_scene(lines: np.ndarray, s: float) -> np.ndarray:
    out, _ = clip_lines(scale_lines(lines, CENTRE, s), (640, 480), 10.0)
    return out


# -- geometry helpers -------------------------------------------------------------------------


def test_project_segments_clips_exactly_at_the_border_and_the_near_plane() -> None:
    seg = np.array([
        [[0.0, 0.0, 4.0], [10.0, 0.0, 4.0]],  # leaves through the right border
        [[0.0, 0.5, -1.0], [0.0, 0.5, 4.0]],  # starts behind the camera
        [[0.0, 0.0, 4.0], [0.01, 0.0, 4.0]],  # 1.25 px: too short
        [[-5.0, 0.0, -1.0], [-5.0, 1.0, -2.0]],  # entirely behind
    ])
    lines, idx = R.project_segments(seg, RIG)
    assert idx.tolist() == [0, 1]
    np.testing.assert_allclose(lines[0], [320.0, 240.0, 640.0, 240.0], atol=1e-9)
    # the second one is cut where it leaves the image bottom (v = 480 at z = 500 * 0.5 / 240)
    np.testing.assert_allclose(lines[1, 2:], [320.0, 240.0 + 500 * 0.5 / 4.0], atol=1e-9)
    np.testing.assert_allclose(lines[1, 1], 480.0, atol=1e-9)


def test_rotate_model_keeps_the_centroid_and_lengths_and_turns_counter_clockwise() -> None:
    rng = np.random.default_rng(0)
    seg = rng.uniform([-1, -1, 3], [1, 1, 5], (30, 2, 3))
    rot = rotate_model(seg, math.radians(10))
    np.testing.assert_allclose(rot.reshape(-1, 3).mean(0), seg.reshape(-1, 3).mean(0), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rot[:, 1] - rot[:, 0], axis=1),
                               np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1))
    np.testing.assert_allclose(rot[..., 1], seg[..., 1])  # about the vertical: y untouched
    # a point in front of the centroid (nearer the camera) moves towards +x (camera right):
    # the model's far side turns towards camera left, i.e. counter-clockwise from above
    c = seg.reshape(-1, 3).mean(0)
    probe = np.array([[c - [0, 0, 1.0], c - [0, 0, 1.0]]])
    both = rotate_model(np.concatenate([seg, probe]), math.radians(10))[-1, 0]
    assert both[0] > c[0] + 0.1


def test_reference_point_of_a_square_is_its_centre_and_moves_with_the_lines() -> None:
    sq = np.array([[100, 100, 300, 100], [300, 100, 300, 300], [300, 300, 100, 300],
                   [100, 300, 100, 100]], dtype=float)
    np.testing.assert_allclose(reference_point(sq), [200.0, 200.0])
    d = signed_distances(sq, np.array([200.0, 200.0]))
    np.testing.assert_allclose(np.abs(d), 100.0)
    # the sign follows the stored direction: reversing a line flips its d
    np.testing.assert_allclose(signed_distances(sq[:, [2, 3, 0, 1]], [200, 200]), -d)


def test_reference_point_is_equivariant(scene: np.ndarray) -> None:
    """Translation- and scale-equivariant (with a window large enough to keep every
    intersection on the same side of its border)."""
    big = (100000, 100000)
    ref = reference_point(scene, big)
    shift = np.array([7.5, -4.25])
    np.testing.assert_allclose(reference_point(scene + np.tile(shift, 2), big), ref + shift,
                               atol=1e-6)
    np.testing.assert_allclose(reference_point(scale_lines(scene, CENTRE, 1.3), big),
                               CENTRE + 1.3 * (ref - CENTRE), atol=1e-6)


# -- the scaled model database ----------------------------------------------------------------


def test_database_entries_are_geometric_and_include_scale_one(db: R.ScaledModelDatabase) -> None:
    s = db.scales
    assert np.any(np.isclose(s, 1.0))
    np.testing.assert_allclose(s[1:] / s[:-1], 1.10)
    assert s[0] >= 0.5 - 1e-9 and s[-1] <= 2.0 + 1e-9
    assert db.sqrt_pgh.shape == (len(db.entry_of), 16 * 32)
    assert db.sqrt_pgh.dtype == np.float32
    assert set(np.unique(db.entry_of)) == set(range(db.n_entries))
    # the unscaled entry is the model itself: every row matches itself with score 1
    e1 = int(np.flatnonzero(np.isclose(s, 1.0))[0])
    np.testing.assert_array_equal(db.line_of[db.entry_of == e1], np.arange(len(db.base_lines)))


def test_floor_is_well_below_a_self_match(db: R.ScaledModelDatabase) -> None:
    assert 0.6 < db.floor < 0.9


def test_measured_scale_ratio_meets_the_border(scene: np.ndarray) -> None:
    p = R.PGHParams()
    ref = reference_point(scene)
    r = measure_scale_ratio(scene, ref, 0.9, p, (640, 480))
    assert 1.01 < r < 1.5

    def mutual(x: float) -> float:
        scaled, _ = clip_lines(scale_lines(scene, ref, x), (640, 480), 10.0)
        return float(pgh.bhattacharyya_from_sqrt(p.sqrt_pgh(scaled), p.sqrt_pgh(scene))
                     .max(axis=0).mean())

    assert mutual(r / 1.02) > 0.9 > mutual(r * 1.02)


def test_database_round_trips_through_a_dict(db: R.ScaledModelDatabase, scene: np.ndarray) -> None:
    back = R.ScaledModelDatabase.from_dict(db.as_dict())
    a, b = R.run_job(scene, db), R.run_job(scene, back)
    assert a.score == b.score and a.scale == b.scale


# -- labelling, position and scale -------------------------------------------------------------


def test_identical_scene_labels_every_line_with_itself(db: R.ScaledModelDatabase,
                                                      scene: np.ndarray) -> None:
    r = R.run_job(scene, db)
    assert np.isclose(r.initial_scale, 1.0)
    assert r.score > 0.999
    kept = longest_lines(scene, 300)
    same = kept[r.model_lines] == r.scene_lines
    assert same.mean() > 0.95


def test_identical_scene_scale_and_position(db: R.ScaledModelDatabase, scene: np.ndarray) -> None:
    r = R.run_job(scene, db)
    assert abs(r.scale - 1.0) < 0.005
    assert np.hypot(*(r.position_px - db.reference_px)) < 1.0
    assert r.trusted and r.confidence > 0.9


@pytest.mark.parametrize("shift", [(3.3, -1.7), (-25.0, 12.5)])
def test_hough_position_peak_of_a_shifted_noise_free_scene(
    db: R.ScaledModelDatabase, scene: np.ndarray, shift: tuple[float, float]
) -> None:
    moved = scene + np.tile(np.array(shift), 2)
    r = R.run_job(moved, db)
    assert np.hypot(*(r.position_px - (db.reference_px + shift))) < 1.0
    assert abs(r.scale - 1.0) < 0.005
    np.testing.assert_allclose(r.dx_px, -shift[0], atol=1.0)


@pytest.mark.parametrize("s, tol", [(1.1, 0.01), (1.05, 0.01), (0.93, 0.01)])
def test_scaled_scene_gives_its_scale(db: R.ScaledModelDatabase, scene: np.ndarray,
                                      s: float, tol: float) -> None:
    r = R.run_job(scaled_scene(scene, s), db)
    assert abs(r.scale / s - 1.0) < tol
    truth = CENTRE + s * (db.reference_px - CENTRE)
    assert np.hypot(*(r.position_px - truth)) < 1.0


def test_scale_from_a_render_behind_the_node(synthetic_world0: np.ndarray,
                                             db: R.ScaledModelDatabase) -> None:
    """0.3 m behind: everything looks smaller; the scale is within the depths' range."""
    r = R.run_job(view_lines(synthetic_world0, Pose2D(-0.3, 0.0, 0.0)), db)
    depths = model_segments(synthetic_world0, NODE)[..., 2]
    lo, hi = (np.percentile(depths, 10) / (np.percentile(depths, 10) + 0.3),
              np.percentile(depths, 90) / (np.percentile(depths, 90) + 0.3))
    assert lo < r.scale < hi < 1.0


def test_prepared_scene_gives_the_same_result(db: R.ScaledModelDatabase, scene: np.ndarray) -> None:
    prepared = R.prepare_scene(scene, db.pgh)
    a, b = R.run_job(scene, db), R.run_job(prepared, db)
    assert_same_result(a, b)
    with pytest.raises(ValueError):
        R.run_job(R.prepare_scene(scene, R.PGHParams(d_max_px=100.0)), db)


def test_a_located_angle_made_unlocated_is_what_run_jobs_gives(
    synthetic_world0: np.ndarray,
) -> None:
    """A pool locates one angle; when another scores best, the located one is turned into
    run_jobs' unlocated result (as_unlocated), field for field; scores_only locates none."""
    lines = view_lines(synthetic_world0, Pose2D(-0.3, 0.05, 0.02))
    dbs = [R.build_database(rotate_model_view(synthetic_world0, a), angle_deg=a)
           for a in (-3.0, 0.0, 3.0)]
    every = R.run_jobs(lines, dbs, locate_all=True)
    usual = R.run_jobs(lines, dbs)
    scored = R.run_jobs(lines, dbs, scores_only=True)
    best = R.best_scoring(every)
    assert [r.located for r in usual] == [k == best for k in range(3)]
    assert not any(r.located for r in scored)
    for k in range(3):
        want = usual[k] if k != best else R.as_unlocated(usual[k])
        for got in (R.as_unlocated(every[k]), scored[k]):
            assert_same_result(want, got)
    assert R.best_scoring([R.run_job(np.zeros((0, 4)), dbs[0]), every[1]]) == 1


def rotate_model_view(world: np.ndarray, angle_deg: float) -> np.ndarray:
    """The node's view as a camera turned by `angle_deg` sees it (a different model view)."""
    return view_lines(world, Pose2D(0.0, 0.0, math.radians(angle_deg)))


def test_result_round_trips_through_a_dict(db: R.ScaledModelDatabase, scene: np.ndarray) -> None:
    r = R.run_job(scene, db)
    back = R.RecognitionResult.from_dict(r.as_dict())
    assert back.scale == r.scale and back.trusted == r.trusted
    np.testing.assert_array_equal(back.scene_lines, r.scene_lines)


def test_unrelated_scene_is_not_trusted(db: R.ScaledModelDatabase) -> None:
    """Other worlds of the same kind (the same back-wall outline, boxes alike): low margin
    over the floor and few position votes agreeing."""
    for seed in (1, 2, 3, 4, 5, 6):
        r = R.run_job(view_lines(synthetic_world(seed), NODE), db)
        assert not r.trusted
        assert r.confidence < 0.35
        assert r.margin < 0.25 and r.position_support < 0.4


def test_noisy_scene_is_trusted_and_its_scale_close(synthetic_world0: np.ndarray,
                                                    db: R.ScaledModelDatabase) -> None:
    rng = np.random.default_rng(4)
    scales = [R.run_job(noisy_view(synthetic_world0, NODE, profile("paper"), rng), db)
              for _ in range(4)]
    assert all(r.trusted for r in scales)
    assert all(abs(r.scale - 1.0) < 0.01 for r in scales)


def test_empty_scene_gives_an_untrusted_result(db: R.ScaledModelDatabase) -> None:
    r = R.run_job(np.zeros((0, 4)), db)
    assert not r.trusted and r.confidence == 0.0


def test_noise_matched_database_matches_its_scene(scene: np.ndarray) -> None:
    rng = np.random.default_rng(1)
    params = R.DatabaseParams(noise_renders=2, scale_min=0.8, scale_max=1.25)
    ndb = R.build_database(scene, params, rng=rng, line_noise=DetectorNoise(profile("paper")))
    r = R.run_job(noisy_view(synthetic_world(0), NODE, profile("paper"), rng), ndb)
    assert r.trusted and abs(r.scale - 1.0) < 0.01


# -- the error ellipses of the position votes (Fig. 5) ----------------------------------------


def test_vote_covariance_matches_monte_carlo() -> None:
    """The propagated ellipse of one pair agrees with perturbing its endpoints."""
    lines = np.array([[100.0, 100.0, 220.0, 130.0], [400.0, 80.0, 380.0, 260.0]])
    off = np.array([40.0, -25.0])
    p = R.RecognitionParams(endpoint_sigma_px=1.0, min_vote_sigma_px=0.0)
    v = position_votes(lines, off, p, np.random.default_rng(0))
    assert len(v.means) == 1
    rng = np.random.default_rng(1)
    pts = []
    for _ in range(4000):
        noisy = lines + rng.normal(0.0, 1.0, lines.shape)
        pts.append(position_votes(noisy, off, p, rng).means[0])
    emp = np.cov(np.array(pts).T)
    np.testing.assert_allclose(np.array(pts).mean(0), v.means[0], atol=0.5)
    np.testing.assert_allclose(emp, v.covs[0], rtol=0.12, atol=0.05)


def test_hough_peak_ignores_outlier_votes() -> None:
    rng = np.random.default_rng(0)
    truth = np.array([251.3, 187.9])
    good = truth + rng.normal(0.0, 1.0, (200, 2))
    bad = rng.uniform([0, 0], [640, 480], (600, 2))
    means = np.concatenate([good, bad])
    covs = np.tile(np.eye(2), (len(means), 1, 1))
    pos, support = hough_position(PositionVotes(means, covs), (640, 480),
                                    R.RecognitionParams())
    assert np.hypot(*(pos - truth)) < 0.3
    assert 0.2 < support < 0.3
