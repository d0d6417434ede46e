"""Pairwise Geometric Histograms: the fast build against the plain-Python oracle, invariances,
known answers, and Bhattacharyya matching against OpenCV's compareHist."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.cli.bench.pgh import indoor_like_lines
from shared.method.pgh import (
    bhattacharyya_from_sqrt,
    bhattacharyya_matrix,
    label_model_lines,
    pairwise_histograms,
    sqrt_histograms,
)
from tests.support.pgh_reference import bhattacharyya_reference, pairwise_histograms_reference
from tests.support.pgh_study import Setting, run_study


def random_lines(rng: np.random.Generator, n: int, extent: float = 800.0) -> np.ndarray:
    """Lines anywhere in a square larger than 2 d_max, so many pairs clip or fall outside."""
    return rng.uniform(-0.25 * extent, extent, (n, 4))


def near_parallel_lines(rng: np.random.Generator, n: int) -> np.ndarray:
    """Bundles of lines parallel to within 1e-9 .. 1e-3 rad, some exactly axis-aligned."""
    out = []
    for k in range(n):
        base = rng.choice([0.0, math.pi / 2, rng.uniform(0, math.pi)])
        a = base + rng.choice([-1, 1]) * 10.0 ** rng.uniform(-9, -3) * (k % 4 != 0)
        p = rng.uniform(0, 400, 2)
        length = rng.uniform(5, 200)
        out.append([p[0], p[1], p[0] + length * math.cos(a), p[1] + length * math.sin(a)])
    out.append([10.0, 100.0, 200.0, 100.0])  # exactly horizontal, integer coordinates
    out.append([30.0, 120.0, 90.0, 120.0])
    out.append([50.0, 20.0, 50.0, 400.0])  # exactly vertical, crossing both
    return np.asarray(out)


def canonical_angle(lines: np.ndarray) -> np.ndarray:
    """Angle of each line's canonical direction, in [-pi/4, 3pi/4)."""
    a = np.arctan2(lines[:, 3] - lines[:, 1], lines[:, 2] - lines[:, 0])
    return (a + math.pi / 4) % math.pi - math.pi / 4


def rotate(lines: np.ndarray, angle_rad: float, centre=(320.0, 240.0)) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    p = lines.reshape(-1, 2) - centre
    return (p @ np.array([[c, s], [-s, c]]) + centre).reshape(-1, 4)


# ---------------------------------------------------------------- against the oracle


@pytest.mark.parametrize(
    ("n", "kind", "kwargs"),
    [
        (2, "random", {}),
        (9, "random", {}),
        (40, "random", {}),
        (25, "random", {"angle_bins": 12, "dist_bins": 33, "d_max_px": 90.0}),
        (30, "parallel", {}),
        (30, "parallel", {"dist_bins": 33}),
        (35, "indoor", {}),
        (20, "random", {"blur": (1.0, 0.8)}),
        (20, "indoor", {"blur": (0.0, 1.5), "angle_bins": 8}),
        (15, "random", {"blur": (9.0, 0.0)}),  # angle blur wider than the circle
    ],
)
def test_fast_build_agrees_with_reference(n, kind, kwargs):
    rng = np.random.default_rng(n + len(kwargs))
    lines = {
        "random": lambda: random_lines(rng, n),
        "parallel": lambda: near_parallel_lines(rng, n),
        "indoor": lambda: indoor_like_lines(n, rng),
    }[kind]()
    fast = pairwise_histograms(lines, **kwargs)
    ref = np.asarray(pairwise_histograms_reference(lines, **kwargs))
    assert fast.shape == ref.shape == (len(lines), kwargs.get("angle_bins", 16),
                                       kwargs.get("dist_bins", 32))  # fmt: skip
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-6)
    assert fast.dtype == np.float64
    assert np.all(fast >= 0)
    np.testing.assert_allclose(fast.sum(axis=(1, 2)), 1.0, atol=1e-12)


def test_reference_rows_subset_matches_full_reference():
    lines = random_lines(np.random.default_rng(5), 12)
    full = pairwise_histograms_reference(lines)
    assert pairwise_histograms_reference(lines, rows=[3, 7]) == [full[3], full[7]]


# ---------------------------------------------------------------- known answers


def test_parallel_line_goes_whole_into_one_bin():
    # Reference along +x; normal (0, 1), so a line 20 px below (image y down) is at d = +20.
    lines = np.array([[0.0, 0.0, 100.0, 0.0], [0.0, 20.0, 50.0, 20.0]])
    h = pairwise_histograms(lines)
    w = 300.0 / 32
    expected = np.zeros((16, 32))
    expected[0, int((20.0 + 150.0) // w)] = 1.0
    np.testing.assert_array_equal(h[0], expected)


def test_perpendicular_line_spreads_its_length_over_the_bins_it_spans():
    # A vertical line from d = -30 to d = +45 px across a horizontal reference (75 px long).
    lines = np.array([[0.0, 0.0, 100.0, 0.0], [40.0, -30.0, 40.0, 45.0]])
    h = pairwise_histograms(lines)[0]
    w = 300.0 / 32
    lo, hi = (-30.0 + 150.0) / w, (45.0 + 150.0) / w
    expected = np.zeros(32)
    for k in range(32):
        expected[k] = max(0.0, min(hi, k + 1) - max(lo, k)) * w / 75.0
    np.testing.assert_allclose(h[8], expected, atol=1e-12)  # 90° is bin 8 of 16
    assert h.sum() == pytest.approx(1.0)
    assert h[8, 12] == pytest.approx((13 - lo) * w / 75.0)  # exact fractional first bin


def test_length_beyond_d_max_is_clipped_out():
    # The vertical line runs from d = -100 to d = +400: only its 250 px within ±150 count, and the
    # third line, entirely beyond d_max, adds nothing.
    lines = np.array([[0.0, 0.0, 100.0, 0.0], [40.0, -100.0, 40.0, 400.0], [0, 300.0, 80, 300.0]])
    h = pairwise_histograms(lines)[0]
    w = 300.0 / 32
    assert h[8, : int(50 // w)].sum() == 0.0  # nothing below d = -100
    np.testing.assert_allclose(h[8, -5:], w / 250.0, atol=1e-12)  # full bins up to +150
    assert h[0].sum() == 0.0  # the parallel line at d = 300 is beyond d_max


@pytest.mark.parametrize(
    ("angle_deg", "expected_bin"),
    [(0.0, 0), (5.6, 0), (5.7, 1), (-5.6, 0), (-5.7, 15), (90.0, 8), (174.3, 15), (95.0, 8)],
)
def test_angle_bins_are_centred_on_0_and_90_degrees(angle_deg, expected_bin):
    a = math.radians(angle_deg)
    lines = np.array(
        [[0.0, 0.0, 100.0, 0.0], [10.0, 10.0, 10 + 30 * math.cos(a), 10 + 30 * math.sin(a)]]
    )
    h = pairwise_histograms(lines)[0]
    assert h.sum(axis=1)[expected_bin] == pytest.approx(1.0)


def test_direction_of_a_segment_does_not_matter():
    lines = random_lines(np.random.default_rng(8), 30)
    flipped = lines.copy()
    flipped[::2] = lines[::2][:, [2, 3, 0, 1]]
    np.testing.assert_allclose(pairwise_histograms(flipped), pairwise_histograms(lines), atol=1e-12)


def test_isolated_lines_get_the_uniform_histogram():
    uniform = np.full((16, 32), 1.0 / 512)
    np.testing.assert_array_equal(pairwise_histograms(np.array([[0.0, 0, 50, 0]]))[0], uniform)
    # Two parallel lines 400 px apart: each beyond the other's d_max.
    far = np.array([[0.0, 0.0, 100.0, 0.0], [0.0, 400.0, 100.0, 400.0]])
    h = pairwise_histograms(far)
    np.testing.assert_array_equal(h, np.stack([uniform, uniform]))
    b = bhattacharyya_matrix(h, h)
    np.testing.assert_allclose(b, 1.0, atol=1e-6)  # isolated lines match each other fully
    # Against a concentrated histogram the uniform one scores only 1/sqrt(A*D).
    spike = pairwise_histograms(np.array([[0.0, 0.0, 100.0, 0.0], [0.0, 20.0, 50.0, 20.0]]))[:1]
    assert bhattacharyya_matrix(h[:1], spike)[0, 0] == pytest.approx(1 / math.sqrt(512), rel=1e-5)


def test_zero_length_lines_contribute_nothing():
    lines = random_lines(np.random.default_rng(9), 10)
    dot = np.array([[100.0, 100.0, 100.0, 100.0]])
    with_dot = pairwise_histograms(np.vstack([lines, dot]))
    np.testing.assert_allclose(with_dot[:-1], pairwise_histograms(lines), atol=1e-12)
    assert np.isfinite(with_dot).all()


def test_empty_set_and_bad_shapes():
    assert pairwise_histograms(np.zeros((0, 4))).shape == (0, 16, 32)
    with pytest.raises(ValueError):
        pairwise_histograms(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        pairwise_histograms(np.zeros((3, 4)), blur=(-1.0, 0.0))
    with pytest.raises(ValueError):
        pairwise_histograms(np.array([[0.0, 0.0, np.nan, 1.0]]))


# ---------------------------------------------------------------- invariances


def test_translation_invariance():
    lines = indoor_like_lines(80, np.random.default_rng(10))
    moved = lines + np.array([37.25, -12.5, 37.25, -12.5])
    np.testing.assert_allclose(pairwise_histograms(moved), pairwise_histograms(lines), atol=1e-9)


def test_rotation_by_90_degrees_is_exact_up_to_the_canonical_wrap():
    lines = random_lines(np.random.default_rng(11), 50)
    rotated = np.stack([-lines[:, 1], lines[:, 0], -lines[:, 3], lines[:, 2]], axis=1)  # exact
    h, hr = pairwise_histograms(lines), pairwise_histograms(rotated)
    # Lines within 45° of horizontal keep their canonical direction when turned by 90°; the
    # others wrap past the diagonal and flip it, which mirrors the distance axis.
    keep = canonical_angle(lines) < math.pi / 4
    assert 10 < keep.sum() < 40
    np.testing.assert_allclose(hr[keep], h[keep], rtol=0, atol=1e-15)  # identical up to rounding
    np.testing.assert_allclose(hr[~keep], h[~keep][:, :, ::-1], rtol=0, atol=1e-15)


@pytest.mark.parametrize("angle_deg", [0.7, -2.0, 13.0])
def test_rotation_preserves_histograms_except_lines_crossing_the_wrap(angle_deg):
    lines = random_lines(np.random.default_rng(12), 60)
    a = math.radians(angle_deg)
    rotated = rotate(lines, a)
    h, hr = pairwise_histograms(lines), pairwise_histograms(rotated)
    before = canonical_angle(lines)
    wrapped = np.abs(canonical_angle(rotated) - (before + a)) > 1.0
    np.testing.assert_allclose(hr[~wrapped], h[~wrapped], atol=1e-9)
    np.testing.assert_allclose(hr[wrapped], h[wrapped][:, :, ::-1], atol=1e-9)


def test_small_rotation_of_an_indoor_view_scores_high():
    lines = indoor_like_lines(150, np.random.default_rng(13))
    h = pairwise_histograms(lines)
    b = bhattacharyya_matrix(pairwise_histograms(rotate(lines, math.radians(3.0))), h)
    assert np.diag(b).mean() > 0.99
    other = pairwise_histograms(indoor_like_lines(150, np.random.default_rng(14)))
    assert bhattacharyya_matrix(other, h).max(axis=0).mean() < 0.9


def test_fragmenting_a_line_leaves_the_other_histograms_unchanged():
    rng = np.random.default_rng(15)
    lines = np.vstack([[[100.0, 50.0, 300.0, 150.0]], random_lines(rng, 30, extent=400)])
    exact = np.vstack([[[100.0, 50.0, 200.0, 100.0], [200.0, 100.0, 300.0, 150.0]], lines[1:]])
    np.testing.assert_allclose(pairwise_histograms(exact)[2:], pairwise_histograms(lines)[1:],
                               atol=1e-12)  # fmt: skip
    for t in (0.13, 0.5, 0.77):  # split points that are not exactly representable
        x1, y1, x2, y2 = lines[5]
        xm, ym = x1 + t * (x2 - x1), y1 + t * (y2 - y1)
        split = np.vstack([lines[:5], lines[6:], [[x1, y1, xm, ym], [xm, ym, x2, y2]]])
        others = np.r_[0:5, 6 : len(lines)]
        np.testing.assert_allclose(pairwise_histograms(split)[:-2],
                                   pairwise_histograms(lines)[others], atol=1e-9)  # fmt: skip


# ---------------------------------------------------------------- Bhattacharyya matching


def test_identical_sets_score_one_on_the_diagonal():
    h = pairwise_histograms(indoor_like_lines(60, np.random.default_rng(16)))
    b = bhattacharyya_matrix(h, h)
    np.testing.assert_allclose(np.diag(b), 1.0, atol=1e-5)
    assert b.max() <= 1.0 + 1e-5
    assert (b.argmax(axis=0) == np.arange(60)).mean() > 0.9  # PGHs tell the lines apart


def test_bhattacharyya_matches_opencv_compare_hist():
    # OpenCV's HISTCMP_BHATTACHARYYA is the Hellinger distance
    # d = sqrt(1 - sum(sqrt(a b)) / sqrt(mean(a) mean(b) M^2)); with sum 1 the root is 1, so
    # sum(sqrt(a b)) = 1 - d^2.
    rng = np.random.default_rng(17)
    h1 = pairwise_histograms(indoor_like_lines(12, rng))
    h2 = pairwise_histograms(random_lines(rng, 9), blur=(1.0, 1.0))
    b = bhattacharyya_matrix(h1, h2)
    a32 = h1.reshape(12, -1).astype(np.float32)
    b32 = h2.reshape(9, -1).astype(np.float32)
    for i in range(12):
        for j in range(9):
            d = cv2.compareHist(a32[i], b32[j], cv2.HISTCMP_BHATTACHARYYA)
            assert b[i, j] == pytest.approx(1.0 - d * d, abs=2e-5)


def test_bhattacharyya_matches_reference():
    rng = np.random.default_rng(18)
    h1, h2 = rng.dirichlet(np.ones(40), 5), rng.dirichlet(np.full(40, 0.3), 7)
    np.testing.assert_allclose(bhattacharyya_matrix(h1, h2), bhattacharyya_reference(h1, h2),
                               atol=1e-6)  # fmt: skip


def test_bhattacharyya_shapes_and_layouts():
    rng = np.random.default_rng(19)
    h1 = pairwise_histograms(random_lines(rng, 7))
    h2 = pairwise_histograms(random_lines(rng, 4))
    b = bhattacharyya_matrix(h1, h2)
    assert b.shape == (7, 4) and b.dtype == np.float32
    np.testing.assert_array_equal(bhattacharyya_matrix(h1.reshape(7, -1), h2), b)
    np.testing.assert_array_equal(bhattacharyya_matrix(h1, h2.reshape(4, -1)), b)
    s1, s2 = sqrt_histograms(h1), sqrt_histograms(h2)
    assert s1.shape == (7, 512) and s1.dtype == np.float32 and s1.flags.c_contiguous
    np.testing.assert_array_equal(bhattacharyya_from_sqrt(s1, s2), b)
    np.testing.assert_allclose(bhattacharyya_matrix(h2, h1), b.T, atol=1e-6)
    with pytest.raises(ValueError):
        bhattacharyya_matrix(h1, h2[:, :8])
    with pytest.raises(ValueError):
        sqrt_histograms(np.zeros(5))


def test_sqrt_histograms_clips_rounding_negatives():
    s = sqrt_histograms(np.array([[0.25, -1e-17, 0.75]]))
    np.testing.assert_allclose(s, [[0.5, 0.0, math.sqrt(0.75)]], rtol=1e-6)


def test_label_model_lines_picks_the_best_scene_line():
    rng = np.random.default_rng(20)
    model = indoor_like_lines(50, rng)
    perm = rng.permutation(50)
    scene = model[perm] + rng.normal(0, 0.2, (50, 4))
    s_model = sqrt_histograms(pairwise_histograms(model))
    s_scene = sqrt_histograms(pairwise_histograms(scene))
    labels, scores = label_model_lines(s_model, s_scene)
    b = bhattacharyya_from_sqrt(s_model, s_scene)
    np.testing.assert_array_equal(scores, b.max(axis=1))
    assert (perm[labels] == np.arange(50)).mean() > 0.8


# ---------------------------------------------------------------- blur


def test_blur_is_circular_in_angle_and_keeps_a_distribution():
    lines = np.array([[0.0, 0.0, 100.0, 0.0], [0.0, 20.0, 50.0, 20.0]])
    h = pairwise_histograms(lines, blur=(1.0, 0.0))[0]
    k = int((20.0 + 150.0) // (300.0 / 32))
    assert h[1, k] == pytest.approx(h[15, k])  # angle bin 0 spreads to both neighbours
    assert h[2, k] == pytest.approx(h[14, k])
    assert h[0, k] > h[1, k] > h[2, k] > 0
    assert h.sum() == pytest.approx(1.0)
    assert np.count_nonzero(h.sum(axis=0)) == 1  # no distance blur asked for
    sharp = pairwise_histograms(lines, blur=(0.0, 0.0))
    np.testing.assert_array_equal(sharp, pairwise_histograms(lines))


# ---------------------------------------------------------------- parameter study


def test_default_parameters_separate_a_noisy_view_from_unrelated_views():
    (row,) = run_study((Setting(),), n_lines=150, draws=3, seed=1)
    assert row["n05"] > row["n10"] > row["unrel"]
    assert row["n05"] > 0.97
    assert row["n05"] - 3 * row["n05_std"] > row["unrel"] + 3 * row["unrel_std"]
    assert row["acc05"] > 0.6
    assert row["jit"] > 0.999
