"""Each perturbation source measured over many draws against DESIGN §3's table."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from shared.method.camera import StereoRig
from shared.method.geometry import rotation_xyz
from shared.sim.perturbation import (
    PROFILE_NAMES,
    SOURCES,
    PerturbationProfile,
    perturb_disparity,
    perturb_lines,
    profile,
    true_rig,
)

PAPER = profile("paper")


def random_lines(rng: np.random.Generator, n: int, min_len: float, max_len: float) -> np.ndarray:
    """(n, 4) segments in random directions with lengths uniform in [min_len, max_len] px."""
    start = rng.uniform(0.0, 640.0, (n, 2))
    angle = rng.uniform(-math.pi, math.pi, n)
    length = rng.uniform(min_len, max_len, n)
    end = start + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return np.concatenate([start, end], axis=1)


def unit(lines: np.ndarray) -> np.ndarray:
    d = lines[:, 2:] - lines[:, :2]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def length(lines: np.ndarray) -> np.ndarray:
    return np.linalg.norm(lines[:, 2:] - lines[:, :2], axis=1)


# -- profiles ---------------------------------------------------------------------------------


def test_paper_profile_holds_the_table():
    p = PAPER
    assert p.name == "paper" and p == PerturbationProfile()
    assert (p.image_noise_sigma_px, p.lateral_shift_sigma_px) == (0.5, 0.5)
    assert (p.loss_p, p.fragment_p, p.fragment_pieces, p.fragment_gap_px) == (
        0.10, 0.20, (2, 3), (2.0, 6.0))
    assert (p.approximation_sigma_px, p.split_length_px, p.split_offset_px) == (1.5, 100.0, 1.0)
    assert (p.corner_loss_p, p.corner_retract_px) == (0.15, (3.0, 10.0))
    assert p.corner_match_sigma_px == 0.3
    assert (p.stereo_match_sigma_px, p.gross_mismatch_p, p.gross_mismatch_px) == (
        0.2, 0.02, (2.0, 8.0))
    assert (p.baseline_error_frac, p.focal_error_frac, p.principal_point_error_px) == (
        0.01, -0.005, (1.5, -1.0))
    assert np.allclose(np.degrees(p.rotation_error_rad), 0.1)
    assert p.active_sources == SOURCES


def test_double_doubles_every_magnitude_and_probability():
    d = profile("double")
    assert d.name == "double"
    for name in ("image_noise_sigma_px", "lateral_shift_sigma_px", "loss_p", "fragment_p",
                 "approximation_sigma_px", "split_offset_px", "corner_loss_p",
                 "corner_match_sigma_px", "stereo_match_sigma_px", "gross_mismatch_p",
                 "baseline_error_frac", "focal_error_frac"):
        assert getattr(d, name) == pytest.approx(2 * getattr(PAPER, name)), name
    for name in ("fragment_gap_px", "corner_retract_px", "gross_mismatch_px",
                 "principal_point_error_px", "rotation_error_rad"):
        assert np.allclose(getattr(d, name), 2 * np.array(getattr(PAPER, name))), name
    assert d.fragment_gap_px == (4.0, 12.0)
    # counts and thresholds are not magnitudes
    assert d.fragment_pieces == (2, 3) and d.split_length_px == 100.0


def test_scaling_caps_probabilities():
    big = PAPER.scaled(20.0)
    assert big.loss_p == 1.0 and big.fragment_p == 0.0
    assert big.corner_loss_p == 1.0 and big.gross_mismatch_p == pytest.approx(0.4)


def test_none_is_all_zero():
    assert profile("none").active_sources == ()


def test_unknown_profile_lists_the_valid_ones():
    with pytest.raises(ValueError) as e:
        profile("bogus")
    for name in PROFILE_NAMES:
        assert name in str(e.value)


def test_only_and_without():
    p = PAPER.only("image_noise", "stereo_match")
    assert p.active_sources == ("image_noise", "stereo_match")
    assert p.name == "paper[only=image_noise,stereo_match]"
    q = PAPER.without("calibration")
    assert q.active_sources == SOURCES[:-1]
    with pytest.raises(ValueError, match="valid"):
        PAPER.only("no_such_source")
    with pytest.raises(ValueError):
        PAPER.without("image-noise")


def test_invalid_profiles_are_refused():
    with pytest.raises(ValueError):
        replace(PAPER, loss_p=1.5)
    with pytest.raises(ValueError):
        replace(PAPER, loss_p=0.6, fragment_p=0.6)
    with pytest.raises(ValueError):
        replace(PAPER, fragment_gap_px=(6.0, 2.0))


# -- none and determinism ---------------------------------------------------------------------


def test_none_leaves_data_and_rng_untouched():
    rng = np.random.default_rng(1)
    lines = random_lines(rng, 300, 5.0, 300.0)
    disparity = rng.uniform(1.0, 60.0, (300, 2))
    state = rng.bit_generator.state
    none = profile("none")
    out = perturb_lines(lines, none, rng)
    assert np.array_equal(out.lines_px, lines)
    assert np.array_equal(out.source_index, np.arange(300))
    assert np.array_equal(out.source_t, np.tile([0.0, 1.0], (300, 1)))
    disp = perturb_disparity(disparity, none, rng)
    assert np.array_equal(disp.disparity_px, disparity) and disp.valid.all()
    assert not disp.gross.any()
    assert true_rig(StereoRig(), none) == StereoRig()
    assert rng.bit_generator.state == state


def test_disabled_sources_change_nothing():
    rng = np.random.default_rng(2)
    lines = random_lines(rng, 200, 20.0, 300.0)
    state = rng.bit_generator.state
    off = PAPER.without(*SOURCES)
    assert np.array_equal(perturb_lines(lines, off, rng).lines_px, lines)
    assert true_rig(StereoRig(), off) == StereoRig()
    assert rng.bit_generator.state == state


def test_same_seed_same_result():
    lines = random_lines(np.random.default_rng(3), 500, 5.0, 300.0)
    disparity = np.random.default_rng(4).uniform(1.0, 60.0, (500, 2))
    runs = []
    for seed in (7, 7, 8):
        rng = np.random.default_rng(seed)
        runs.append((perturb_lines(lines, PAPER, rng), perturb_disparity(disparity, PAPER, rng)))
    (a, da), (b, db), (c, _) = runs
    assert np.array_equal(a.lines_px, b.lines_px) and np.array_equal(a.source_t, b.source_t)
    assert np.array_equal(a.source_index, b.source_index)
    assert np.array_equal(da.disparity_px, db.disparity_px, equal_nan=True)
    assert a.lines_px.shape != c.lines_px.shape or not np.allclose(a.lines_px, c.lines_px)


def test_bad_shape_is_refused():
    with pytest.raises(ValueError):
        perturb_lines(np.zeros((3, 3)), PAPER, np.random.default_rng(0))


# -- sources 1-5 ------------------------------------------------------------------------------


def test_image_noise_sigma():
    rng = np.random.default_rng(10)
    lines = random_lines(rng, 3000, 20.0, 200.0)
    out = perturb_lines(lines, PAPER.only("image_noise"), rng)
    err = out.lines_px - lines
    assert abs(err.mean()) < 0.02
    assert err.std() == pytest.approx(0.5, rel=0.1)
    assert np.allclose(err.std(axis=0), 0.5, rtol=0.1)  # every coordinate


def test_lateral_shift_is_perpendicular_with_sigma():
    rng = np.random.default_rng(11)
    lines = random_lines(rng, 3000, 20.0, 200.0)
    out = perturb_lines(lines, PAPER.only("lateral_shift"), rng)
    da, db = out.lines_px[:, :2] - lines[:, :2], out.lines_px[:, 2:] - lines[:, 2:]
    assert np.allclose(da, db)  # the whole segment moves
    u = unit(lines)
    assert np.abs(np.einsum("ij,ij->i", da, u)).max() < 1e-9  # no along-line component
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    assert np.einsum("ij,ij->i", da, normal).std() == pytest.approx(0.5, rel=0.1)


def test_edge_loss_and_fragmentation():
    rng = np.random.default_rng(12)
    n = 5000
    lines = random_lines(rng, n, 30.0, 300.0)
    out = perturb_lines(lines, PAPER.only("edge_loss"), rng)
    counts = np.bincount(out.source_index, minlength=n)
    assert np.all(np.diff(out.source_index) >= 0)
    assert set(np.unique(counts)) == {0, 1, 2, 3}
    assert np.mean(counts == 0) == pytest.approx(0.10, abs=0.015)
    fragmented = counts >= 2
    assert fragmented.mean() == pytest.approx(0.20, abs=0.02)
    assert np.mean(counts[fragmented] == 2) == pytest.approx(0.5, abs=0.06)
    # kept lines are untouched; fragments lie on their source line in its direction
    whole = np.isin(out.source_index, np.flatnonzero(counts == 1))
    assert np.array_equal(out.lines_px[whole], lines[out.source_index[whole]])
    src = lines[out.source_index]
    u = unit(src)
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    for e in (0, 2):
        off = np.einsum("ij,ij->i", out.lines_px[:, e:e + 2] - src[:, :2], normal)
        assert np.abs(off).max() < 1e-9
    assert np.all(np.diff(out.source_t, axis=1) > 0)
    assert out.source_t.min() >= -1e-12 and out.source_t.max() <= 1 + 1e-12
    # gaps between consecutive pieces of one line lie in [2, 6] px
    same = out.source_index[1:] == out.source_index[:-1]
    gaps = np.linalg.norm(out.lines_px[1:, :2] - out.lines_px[:-1, 2:], axis=1)[same]
    assert len(gaps) > 1000
    assert gaps.min() >= 2.0 - 1e-9 and gaps.max() <= 6.0 + 1e-9
    assert gaps.mean() == pytest.approx(4.0, abs=0.1)
    # total length conserved minus the gaps
    piece_total = np.bincount(out.source_index, weights=length(out.lines_px), minlength=n)
    gap_total = np.bincount(out.source_index[1:][same], weights=gaps, minlength=n)
    idx = np.flatnonzero(fragmented)
    assert np.allclose(piece_total[idx] + gap_total[idx], length(lines)[idx])
    # the first and last piece keep the source's endpoints
    first = np.r_[True, ~same]
    last = np.r_[~same, True]
    assert np.allclose(out.lines_px[first, :2], src[first, :2])
    assert np.allclose(out.lines_px[last, 2:], src[last, 2:])


def test_fragmentation_leaves_too_short_lines_whole():
    rng = np.random.default_rng(13)
    lines = random_lines(rng, 500, 1.0, 1.5)  # shorter than any gap
    out = perturb_lines(lines, replace(PAPER, loss_p=0.0, fragment_p=1.0).only("edge_loss"), rng)
    assert np.array_equal(out.lines_px, lines)


def test_geometric_approximation_moves_endpoints_along_the_line():
    rng = np.random.default_rng(14)
    lines = random_lines(rng, 3000, 30.0, 85.0)  # never over 100 px after the movement
    out = perturb_lines(lines, PAPER.only("geometric_approximation"), rng)
    assert np.array_equal(out.source_index, np.arange(3000))
    u = unit(lines)
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    along = []
    for e in (0, 2):
        d = out.lines_px[:, e:e + 2] - lines[:, e:e + 2]
        assert np.abs(np.einsum("ij,ij->i", d, normal)).max() < 1e-9
        along.append(np.einsum("ij,ij->i", d, u))
    along = np.concatenate(along)
    assert abs(along.mean()) < 0.08
    assert along.std() == pytest.approx(1.5, rel=0.1)


def test_long_segments_split_with_a_1px_joint():
    rng = np.random.default_rng(15)
    lines = random_lines(rng, 2000, 120.0, 400.0)
    out = perturb_lines(lines, PAPER.only("geometric_approximation"), rng)
    assert np.array_equal(np.bincount(out.source_index), np.full(2000, 2))
    first, second = out.lines_px[0::2], out.lines_px[1::2]
    joint = first[:, 2:]
    assert np.array_equal(joint, second[:, :2])  # the two pieces share the joint
    # the joint lies 1 px off the source line, half-way between the moved endpoints
    u = unit(lines)
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    off = np.einsum("ij,ij->i", joint - lines[:, :2], normal)
    assert np.allclose(np.abs(off), 1.0)
    assert np.mean(off > 0) == pytest.approx(0.5, abs=0.05)
    mid = 0.5 * (first[:, :2] + second[:, 2:])
    assert np.allclose(np.linalg.norm(joint - mid, axis=1), 1.0)


def test_corner_loss_rate_and_retraction():
    rng = np.random.default_rng(16)
    lines = random_lines(rng, 4000, 25.0, 200.0)
    out = perturb_lines(lines, PAPER.only("corner_loss"), rng)
    assert np.array_equal(out.source_index, np.arange(4000))
    u = unit(lines)
    retract = np.stack([
        np.einsum("ij,ij->i", out.lines_px[:, :2] - lines[:, :2], u),
        np.einsum("ij,ij->i", lines[:, 2:] - out.lines_px[:, 2:], u),
    ], axis=1)
    moved = np.linalg.norm(out.lines_px - lines, axis=1) > 0
    hit = retract > 1e-9
    assert np.mean(hit) == pytest.approx(0.15, abs=0.015)
    assert moved.sum() == np.any(hit, axis=1).sum()
    assert retract[hit].min() >= 3.0 - 1e-9 and retract[hit].max() <= 10.0 + 1e-9
    assert retract[hit].mean() == pytest.approx(6.5, abs=0.2)
    assert np.abs(retract[~hit]).max() < 1e-9


def test_corner_loss_drops_a_segment_it_consumes():
    rng = np.random.default_rng(17)
    lines = np.array([[0.0, 0.0, 4.0, 0.0], [0.0, 0.0, 50.0, 0.0]])
    out = perturb_lines(lines, replace(PAPER, corner_loss_p=1.0).only("corner_loss"), rng)
    assert np.array_equal(out.source_index, [1])


def test_source_t_locates_perturbed_endpoints_on_the_source():
    rng = np.random.default_rng(18)
    lines = random_lines(rng, 2000, 20.0, 300.0)
    out = perturb_lines(lines, PAPER.without("calibration"), rng)
    src = lines[out.source_index]
    for e in (0, 1):
        on_line = src[:, :2] + out.source_t[:, e:e + 1] * (src[:, 2:] - src[:, :2])
        # what remains is the perpendicular error only: lateral shift, noise, split joints
        gap = np.linalg.norm(out.lines_px[:, 2 * e:2 * e + 2] - on_line, axis=1)
        assert np.percentile(gap, 99) < 4.0
        resid = np.einsum("ij,ij->i", out.lines_px[:, 2 * e:2 * e + 2] - on_line, unit(src))
        assert np.abs(resid).max() < 1e-6


# -- sources 6-7 ------------------------------------------------------------------------------


def test_corner_match_sigma():
    rng = np.random.default_rng(20)
    d = rng.uniform(10.0, 60.0, (5000, 2))
    out = perturb_disparity(d, PAPER.only("corner_match"), rng)
    assert out.valid.all() and not out.gross.any()
    assert (out.disparity_px - d).std() == pytest.approx(0.3, rel=0.1)


def test_stereo_match_sigma_and_gross_mismatches():
    rng = np.random.default_rng(21)
    d = rng.uniform(20.0, 60.0, (10000, 2))
    out = perturb_disparity(d, PAPER.only("stereo_match"), rng)
    err = out.disparity_px - d
    assert out.gross.mean() == pytest.approx(0.02, abs=0.004)
    assert err[~out.gross].std() == pytest.approx(0.2, rel=0.1)
    gross = np.abs(err[out.gross])
    assert gross.min() >= 2.0 - 1e-9 and gross.max() <= 8.0 + 1e-9
    assert np.mean(err[out.gross] > 0) == pytest.approx(0.5, abs=0.1)


def test_double_profile_doubles_measured_effects():
    rng = np.random.default_rng(22)
    d = rng.uniform(20.0, 60.0, (10000, 2))
    out = perturb_disparity(d, profile("double").only("stereo_match"), rng)
    err = out.disparity_px - d
    assert out.gross.mean() == pytest.approx(0.04, abs=0.006)
    assert err[~out.gross].std() == pytest.approx(0.4, rel=0.1)
    assert np.abs(err[out.gross]).min() >= 4.0 - 1e-9
    assert np.abs(err[out.gross]).max() <= 16.0 + 1e-9
    lines = random_lines(rng, 3000, 20.0, 200.0)
    noisy = perturb_lines(lines, profile("double").only("image_noise"), rng)
    assert (noisy.lines_px - lines).std() == pytest.approx(1.0, rel=0.1)


def test_non_positive_disparities_are_marked_invalid():
    rng = np.random.default_rng(23)
    d = np.full(2000, 0.3)
    out = perturb_disparity(d, PAPER.only("stereo_match", "corner_match"), rng)
    assert 0 < (~out.valid).sum() < 2000
    assert np.isnan(out.disparity_px[~out.valid]).all()
    assert (out.disparity_px[out.valid] > 0).all()
    strict = perturb_disparity(d, profile("none"), rng, min_disparity_px=0.5)
    assert not strict.valid.any()


# -- source 8 ---------------------------------------------------------------------------------


def test_calibration_rig():
    nominal = StereoRig()
    rig = true_rig(nominal, PAPER)
    assert rig.baseline_m == pytest.approx(0.1212)
    assert rig.fx_px == pytest.approx(497.5) and rig.fy_px == pytest.approx(497.5)
    assert (rig.cx_px, rig.cy_px) == pytest.approx((321.5, 239.0))
    r = math.radians(0.1)
    assert np.allclose(rig.rotation_error, rotation_xyz(r, r, r))
    assert np.allclose(rig.rotation_error @ rig.rotation_error.T, np.eye(3))
    angle = math.degrees(math.acos((np.trace(rig.rotation_error) - 1) / 2))
    assert angle == pytest.approx(0.1 * math.sqrt(3), rel=0.01)
    assert (rig.width_px, rig.height_m, rig.min_length_px) == (640, 1.2, 10.0)
    assert nominal.baseline_m == 0.12  # the nominal rig is untouched
    twice = true_rig(nominal, profile("double"))
    assert twice.baseline_m == pytest.approx(0.1224) and twice.cx_px == pytest.approx(323.0)
