"""The position Hough against today's implementation kept as its oracle, on recorded scenes.

The scenes are recorded here, not stored: paper-noise captures of world 0 round nodes of the
small map (behind, aside, turned, at the node), run through real recognition jobs while every
call of the position Hough is recorded (its votes and the image size).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.method.recognition import build_model_database, run_job
from shared.method.recognition import job as job_module
from shared.method.recognition.params import RecognitionParams
from shared.method.recognition.position_hough import PositionVotes, accumulate, hough_position
from shared.sim.capture_truth import true_view_pose
from shared.sim.perturbation import profile, true_rig
from shared.sim.stereo_head import capture_scene
from tests.support.position_hough_reference import accumulator_reference, hough_position_reference
from tests.support.service_harness import small_map

PARAMS = RecognitionParams()
#: (metres behind, metres left, radians turned) of the recorded captures
OFFSETS = ((0.3, 0.0, 0.0), (0.15, 0.05, 0.02), (0.0, -0.05, -0.01), (0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def recorded(world0) -> list[tuple[PositionVotes, tuple[int, int], np.ndarray, float]]:
    """Every position-Hough call of the jobs of 12 scenes at 3 nodes, with its oracle answer."""
    prof = profile("paper")
    rig = true_rig(StereoRig(), prof)
    rng = np.random.default_rng(5)
    calls: list[tuple[PositionVotes, tuple[int, int]]] = []

    def spy(votes, size, params):  # type: ignore[no-untyped-def]
        calls.append((votes, size))
        return hough_position(votes, size, params)

    tmap = small_map()
    mp = pytest.MonkeyPatch()
    mp.setattr(job_module, "hough_position", spy)
    try:
        for node_id in (2, 4, 6):
            node = tmap.nodes[node_id]
            view = node.best_aligned_view(node.pose.theta_rad, min_segments=60, min_depth_m=2.0)
            db = build_model_database(node.models[view].segments_cam_m, 0.0)
            h = true_view_pose(node, view).theta_rad
            for back, left, turn in OFFSETS:
                p = node.true_pose
                pose = Pose2D(p.x_m - back * math.cos(h) - left * math.sin(h),
                              p.y_m - back * math.sin(h) + left * math.cos(h), h + turn)
                run_job(capture_scene(world0, rig, pose, prof, rng), db, PARAMS)
    finally:
        mp.undo()
    return [(v, s, *hough_position_reference(v, s, PARAMS)) for v, s in calls]


def test_recorded_scenes_vote(recorded) -> None:
    assert len(recorded) == 2 * 3 * len(OFFSETS)  # two rounds per job
    assert np.median([len(v.means) for v, *_ in recorded]) > 1000


def test_accumulator_equals_the_oracle(recorded) -> None:
    cell = PARAMS.hough_cell_px
    for votes, size, *_ in recorded:
        w, h = size
        x0, y0 = -PARAMS.hough_margin_frac * w, -PARAMS.hough_margin_frac * h
        mu = votes.means
        inside = (mu[:, 0] > x0) & (mu[:, 0] < x0 + math.ceil(2 * w / cell) * cell) & (
            mu[:, 1] > y0) & (mu[:, 1] < y0 + math.ceil(2 * h / cell) * cell)
        want = accumulator_reference(votes, size, PARAMS)
        got = accumulate(mu[inside], votes.covs[inside], size, PARAMS)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-5 * want.max())
        assert np.argmax(got) == np.argmax(want)


def test_peaks_within_a_tenth_of_a_cell_of_the_oracle(recorded) -> None:
    tenth = 0.1 * PARAMS.hough_cell_px
    for votes, size, want_px, want_support in recorded:
        got_px, got_support = hough_position(votes, size, PARAMS)
        assert np.max(np.abs(got_px - want_px)) < tenth
        assert got_support == pytest.approx(want_support, abs=0.01)


def test_no_votes_or_none_inside_give_no_peak() -> None:
    empty = PositionVotes(np.zeros((0, 2)), np.zeros((0, 2, 2)))
    far = PositionVotes(np.array([[1e5, 1e5]]), np.eye(2)[None] * 4.0)
    for votes in (empty, far):
        px, support = hough_position(votes, (640, 480), PARAMS)
        assert np.all(np.isnan(px)) and support == 0.0
