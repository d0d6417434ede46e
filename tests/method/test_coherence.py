"""Temporal coherence: the narrow search equals the full one near the estimate, and widens."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shared.method import coherence as C
from shared.method import local_navigation as LN
from shared.method import recognition as R
from shared.method.geometry import Pose2D, compose
from shared.method.recognition.job import entry_window
from tests.support.result_compare import assert_close, assert_same_result
from tests.support.synthetic_scene import model_segments, synthetic_world, view_lines

NODE = Pose2D(0.0, 0.0, 0.0)
BEHIND = compose(NODE, Pose2D(-0.3, 0.05, math.radians(1.0)))


@pytest.fixture(scope="module")
def dbs(synthetic_world0: np.ndarray) -> list[R.ScaledModelDatabase]:
    seg = model_segments(synthetic_world0, NODE)
    return [R.build_model_database(seg, a) for a in (-3.0, 0.0, 3.0)]


def test_the_range_narrows_on_a_trusted_step_and_widens_to_the_full_search() -> None:
    p = C.CoherenceParams()
    state = C.CoherenceState()
    assert C.scale_range(state, p) is None  # a new approach searches everything
    state = C.advance(state, trusted=True, scale=0.9)
    lo, hi = C.scale_range(state, p)
    assert (lo, hi) == pytest.approx((0.9 / 1.25, 0.9 * 1.25))
    widths = []
    for _ in range(3):
        state = C.advance(state, trusted=False, scale=5.0)  # an untrusted scale is ignored
        rng = C.scale_range(state, p)
        widths.append(None if rng is None else rng[1] / rng[0])
    assert widths[0] == pytest.approx(1.25**4) and widths[1] == pytest.approx(1.25**8)
    assert widths[2] is None
    state = C.advance(state, trusted=True, scale=1.1)
    assert C.scale_range(state, p) == pytest.approx((1.1 / 1.25, 1.1 * 1.25))
    assert C.scale_range(state, dataclasses.replace(p, enabled=False)) is None
    many = C.CoherenceState(scale=1.0, untrusted_steps=10_000)
    assert C.scale_range(many, p) is None


def test_entry_window_picks_the_entries_in_range(dbs) -> None:
    db = dbs[1]
    lo, hi = entry_window(db, (0.85, 1.25))
    assert np.all((db.scales[lo:hi] >= 0.85) & (db.scales[lo:hi] <= 1.25))
    assert lo > 0 and hi < db.n_entries and hi - lo == 4
    assert entry_window(db, None) == (0, db.n_entries)
    assert entry_window(db, (5.0, 6.0)) == (0, db.n_entries)  # nothing in range: everything


def test_narrow_search_equals_the_full_one_near_the_estimate(synthetic_world0, dbs) -> None:
    scene = view_lines(synthetic_world0, BEHIND)
    for db in dbs:
        full = R.run_job(scene, db)
        assert full.trusted
        s = full.scale
        narrow = R.run_job(scene, db, scale_range=(s / 1.25, s * 1.25))
        assert_same_result(narrow, full, skip=("entry_scores",))
        lo, hi = entry_window(db, (s / 1.25, s * 1.25))
        assert hi - lo < db.n_entries
        assert_close(narrow.entry_scores[lo:hi], full.entry_scores[lo:hi], "entry_scores")
        assert np.all(np.isnan(np.delete(narrow.entry_scores, np.arange(lo, hi))))


def test_a_range_away_from_the_estimate_finds_another_entry(synthetic_world0, dbs) -> None:
    scene = view_lines(synthetic_world0, BEHIND)
    full = R.run_job(scene, dbs[1])
    away = R.run_job(scene, dbs[1], scale_range=(1.6, 2.0))
    assert away.entry_scales[away.best_entry] >= 1.6 > full.entry_scales[full.best_entry]
    assert away.score < full.score


def test_run_jobs_locates_the_best_angle_only(synthetic_world0, dbs) -> None:
    scene = R.prepare_scene(view_lines(synthetic_world0, BEHIND), dbs[0].pgh)
    one_by_one = [R.run_job(scene, db) for db in dbs]
    batch = R.run_jobs(scene, dbs)
    best = int(np.argmax([r.score for r in one_by_one]))
    for k, (alone, got) in enumerate(zip(one_by_one, batch, strict=True)):
        assert_close(got.score, alone.score, "score")
        np.testing.assert_array_equal(got.scene_lines, alone.scene_lines)
        if k == best:
            assert got.located
            assert_same_result(got, alone)
        else:
            assert not got.located and not got.trusted and np.all(np.isnan(got.position_px))
    for got, alone in zip(R.run_jobs(scene, dbs, locate_all=True), one_by_one, strict=True):
        assert_same_result(got, alone)
    assert R.run_jobs(scene, []) == []


def steps(nav: LN.LocalNavigator, world: np.ndarray, n: int
          ) -> tuple[list[LN.NavigationStep], list[Pose2D]]:
    """`n` closed-loop steps from BEHIND (a plain integrator, no noise), and the poses the
    robot passed through."""
    pose, out, poses = BEHIND, [], [BEHIND]
    for _ in range(n):
        step = nav.step(view_lines(world, pose))
        out.append(step)
        pose = compose(pose, Pose2D(step.vx_mps * 0.1, step.vy_mps * 0.1, step.omega_radps * 0.1))
        poses.append(pose)
    return out, poses


#: the trajectories of the narrow and the full search agree to a micrometre and a microradian
#: over the steps: what float32 rounding in other matrix shapes can move, and nothing more
TRAJECTORY_TOL = 1e-6


def test_navigator_with_coherence_drives_as_the_full_search(synthetic_world0) -> None:
    seg = model_segments(synthetic_world0, NODE)
    navs = []
    for enabled in (True, False):
        params = LN.NavigatorParams(coherence=C.CoherenceParams(enabled=enabled))
        nav = LN.LocalNavigator(params)
        nav.set_model(seg, key="node0")
        navs.append(nav)
    (narrow, narrow_poses), (full, full_poses) = (steps(nav, synthetic_world0, 8) for nav in navs)
    for a, b in zip(narrow, full, strict=True):
        assert a.reached == b.reached and a.estimates.trusted == b.estimates.trusted
        for name in ("vx_mps", "vy_mps", "omega_radps"):
            assert_close(getattr(a, name), getattr(b, name), name)
    for p, q in zip(narrow_poses, full_poses, strict=True):
        np.testing.assert_allclose((p.x_m, p.y_m, p.theta_rad), (q.x_m, q.y_m, q.theta_rad),
                                   rtol=0.0, atol=TRAJECTORY_TOL)
    assert all(s.estimates.trusted for s in narrow)
    rng = navs[0].scale_range()
    assert rng is not None and rng[0] < narrow[-1].estimates.scale < rng[1]
    assert navs[1].scale_range() is None


def test_navigator_widens_on_untrusted_steps_and_restarts_on_a_new_model(synthetic_world0) -> None:
    nav = LN.LocalNavigator()
    nav.set_model(model_segments(synthetic_world0, NODE), key="node0")
    nav.step(view_lines(synthetic_world0, BEHIND))
    narrow = nav.scale_range()
    assert narrow is not None
    unrelated = view_lines(synthetic_world(7), Pose2D(0.0, 0.0, 1.0))
    out = nav.step(unrelated)
    assert not out.estimates.trusted
    wider = nav.scale_range()
    assert wider is not None and wider[0] < narrow[0] and wider[1] > narrow[1]
    for _ in range(2):
        nav.step(unrelated)
    assert nav.scale_range() is None
    nav.step(view_lines(synthetic_world0, BEHIND))
    assert nav.scale_range() is not None
    nav.set_model(model_segments(synthetic_world0, NODE), key="node0")
    assert nav.scale_range() is None
