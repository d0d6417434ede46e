"""Relocalisation (issue 10, DESIGN §8): the bag of PGH words, the tf-idf shortlist, the
decision, the index cache, and the kidnapped robot on a part of the default world's map.

The vectorised ranking is checked against its plain-loop oracle; the word assignment against
a brute-force nearest centre."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from shared.experiments.kidnapped import draw_starts, run_trial
from shared.method.relocalisation import (
    ConfirmJob,
    InProcessConfirmer,
    RelocalisationParams,
    decide,
    load_or_build_index,
)
from shared.method.relocalisation.relocalise import estimate_offset_m
from shared.method.relocalisation.shortlist import (
    ModelIndex,
    NodeScore,
    rank_nodes,
    rank_nodes_reference,
    tfidf_vectors,
)
from shared.method.relocalisation.vocabulary import assign_words, kmeans
from shared.method.topomap import TopologicalMap

# --- the words ------------------------------------------------------------------------------


def test_kmeans_finds_well_separated_clusters():
    rng = np.random.default_rng(0)
    true = rng.normal(size=(4, 8)) * 10
    x = np.concatenate([c + rng.normal(scale=0.1, size=(200, 8)) for c in true])
    centres = kmeans(x, 4, 20, np.random.default_rng(1), seeding_rows=400)
    # every true centre has a found centre within the noise, and vice versa
    d = np.linalg.norm(true[:, None] - centres[None], axis=2)
    assert d.min(axis=1).max() < 0.1 and d.min(axis=0).max() < 0.1


def test_kmeans_keeps_every_word_in_use():
    x = np.repeat(np.eye(3, dtype=np.float32), 50, axis=0)  # 3 distinct points, 5 words
    labels = assign_words(x, kmeans(x, 5, 5, np.random.default_rng(0)))
    assert len(np.unique(labels)) == 3  # the 3 points, never merged by an empty word


def test_assign_words_is_the_nearest_centre():
    rng = np.random.default_rng(2)
    words = rng.random((16, 12)).astype(np.float32)
    x = rng.random((40, 12)).astype(np.float32)
    brute = np.argmin(((x[:, None] - words[None]) ** 2).sum(axis=2), axis=1)
    assert np.array_equal(assign_words(x, words), brute)


def test_tfidf_weighs_down_a_word_every_model_holds():
    counts = np.zeros((3, 1, 4), np.float32)
    counts[:, 0, 0] = 5  # word 0 in every model
    counts[0, 0, 1] = counts[1, 0, 2] = counts[2, 0, 3] = 5
    idf, vec = tfidf_vectors(counts)
    assert idf[0] < idf[1] == idf[2] == idf[3]
    assert np.allclose(np.linalg.norm(vec, axis=-1), 1.0)
    assert vec[0, 0, 1] > vec[0, 0, 0]


# --- the shortlist's vote -------------------------------------------------------------------


def fake_index(n_nodes: int, views: int, rng: np.random.Generator) -> ModelIndex:
    m = n_nodes * views
    counts = rng.integers(0, 4, size=(m, 2, 8)).astype(np.float32)
    idf, tfidf = tfidf_vectors(counts)
    return ModelIndex(
        words=np.zeros((8, 4), np.float32), scales=np.array([0.8, 1.0]), counts=counts,
        idf=idf, tfidf=tfidf, node_ids=np.repeat(np.arange(n_nodes), views),
        views=np.tile(np.arange(views), n_nodes),
        directions_rad=np.tile(np.arange(views) * math.tau / views, n_nodes)
        + rng.normal(scale=0.05, size=m),
        n_lines=rng.integers(10, 200, size=m), depth_m=rng.uniform(2, 6, size=m))


@pytest.mark.parametrize("seed", range(4))
def test_rank_nodes_matches_its_plain_loop_oracle(seed):
    rng = np.random.default_rng(seed)
    index = fake_index(7, 12, rng)
    headings = rng.uniform(-math.pi, math.pi) + np.arange(24) * math.tau / 24
    sims = rng.random((24, len(index.node_ids)))
    fast = rank_nodes(sims, headings, index, offsets=(-1, 0, 1), min_model_lines=25)
    slow = rank_nodes_reference(sims, list(headings), index, offsets=(-1, 0, 1),
                                min_model_lines=25)
    assert [(s.node, s.offset) for s in fast] == [(s.node, s.offset) for s in slow]
    assert np.allclose([s.score for s in fast], [s.score for s in slow])


def test_rank_nodes_finds_the_node_whose_views_match_at_one_offset():
    rng = np.random.default_rng(5)
    index = replace(fake_index(5, 12, rng), n_lines=np.full(60, 100))
    headings = np.arange(24) * math.tau / 24
    sims = rng.random((24, 60)) * 0.2
    rows = np.flatnonzero(index.node_ids == 3)
    match = np.array([np.argmin(np.abs(np.angle(np.exp(1j * (index.directions_rad[m]
                                                              - headings))))) for m in rows])
    sims[(match + 1) % 24, rows] = 1.0  # node 3's views, seen one step further round
    best = rank_nodes(sims, headings, index)[0]
    assert (best.node, best.offset) == (3, 1)


# --- the decision ---------------------------------------------------------------------------


def test_offset_from_forward_readings_is_least_squares():
    truth = np.array([0.3, -0.2])
    dirs = np.array([0.0, math.pi / 2, 2.0])
    fwd = np.cos(dirs) * truth[0] + np.sin(dirs) * truth[1]
    assert np.allclose(estimate_offset_m(dirs, fwd, np.ones(3)), truth)
    # one direction only: the offset along it (the minimum-norm solution)
    assert np.allclose(estimate_offset_m(np.array([0.0]), np.array([0.4]), np.ones(1)),
                       [0.4, 0.0])


class FakeResult:
    def __init__(self, trusted: bool, margin: float, scale: float = 1.0) -> None:
        self.trusted, self.margin, self.scale = trusted, margin, scale


def test_decide_says_lost_without_enough_trusted_evidence(map0):
    index_rows = [(n.id, v) for n in map0.nodes for v in range(12)]
    index = replace(fake_index(len(map0.nodes), 12, np.random.default_rng(0)),
                    node_ids=np.array([r[0] for r in index_rows]),
                    views=np.array([r[1] for r in index_rows]),
                    directions_rad=np.array([map0.node(n).view_direction_rad(v)
                                             for n, v in index_rows]),
                    n_lines=np.full(len(index_rows), 100), depth_m=np.full(len(index_rows), 4.0))
    cands = [NodeScore(10, 2.0, 0), NodeScore(30, 1.5, 0)]
    jobs = [ConfirmJob(10, v, v) for v in range(4)] + [ConfirmJob(30, v, v) for v in range(4)]
    params = RelocalisationParams()
    # a single trusted view, its margin under the threshold: lost, never a guess
    weak = [FakeResult(True, 0.35)] + [FakeResult(False, 0.5)] * 7
    loc = decide(map0, index, cands, jobs, weak, params)
    assert loc.lost and loc.node is None and loc.confidence < 0.5 and "lost" in loc.message
    # node 30's views all trusted with margin: node 30 (at scale 1: the robot on it)
    strong = [FakeResult(False, 0.1)] * 4 + [FakeResult(True, 0.6)] * 4
    loc = decide(map0, index, cands, jobs, strong, params)
    assert not loc.lost and loc.node == 30 and loc.confidence == 1.0
    assert loc.candidates[0].node == 30 and loc.candidates[0].trusted_views == (0, 1, 2, 3)
    assert math.dist(loc.position_m, (map0.node(30).pose.x_m, map0.node(30).pose.y_m)) < 1e-6
    # the same views at scale 0.5: the robot 4 m behind node 30, beyond where the confirming
    # scales reach (max_offset_m): lost, and no hint to step towards
    far = [FakeResult(False, 0.1)] * 4 + [FakeResult(True, 0.6, 0.5)] * 4
    loc = decide(map0, index, cands, jobs, far, params)
    assert loc.lost and loc.node is None and loc.position_m is None
    assert "not credible" in loc.message


# --- the index cache ------------------------------------------------------------------------


def small_map(tmap: TopologicalMap, n: int) -> TopologicalMap:
    """The first `n` nodes of a map and the edges between them."""
    return TopologicalMap(tmap.nodes[:n], tuple(e for e in tmap.edges if max(e) < n), tmap.meta)


def test_index_is_cached_atomically_and_a_corrupt_cache_is_rebuilt(map0, tmp_path):
    tmap = small_map(map0, 3)
    calls = []

    def segments(n, v):
        calls.append((n, v))
        return tmap.node(n).models[v].segments_cam_m

    from shared.method.relocalisation import VocabularyParams
    vocab = VocabularyParams(n_words=16, sample_lines=2000, iterations=4)
    first = load_or_build_index(tmap, segments, "fp0", tmp_path, params=vocab)
    files = list(tmp_path.iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz" and "fp0" in files[0].name
    assert len(calls) == 36 and first.counts.shape == (36, 5, 16)
    again = load_or_build_index(tmap, segments, "fp0", tmp_path, params=vocab)
    assert len(calls) == 36  # read from the cache: no model asked again
    assert np.array_equal(again.counts, first.counts) and np.allclose(again.tfidf, first.tfidf)
    files[0].write_bytes(b"not a cache file")
    rebuilt = load_or_build_index(tmap, segments, "fp0", tmp_path, params=vocab)
    assert len(calls) == 72 and np.array_equal(rebuilt.counts, first.counts)
    assert [p.name for p in tmp_path.iterdir()] == [files[0].name]  # no temporary left


# --- the kidnapped robot, on a part of the default world's map -------------------------------


def test_relocalisation_from_ten_random_poses(world0, map0):
    """10 random free poses within 1 m of a node of the first 24 nodes of the default map,
    random headings, `paper` noise: each robot relocalises and approaches the node it names,
    and is judged as `localize-eval` judges (DESIGN §8): correct when it ends on that node
    (the true nearest to where it stops), wrong when it is not. Most must be correct (the
    others say lost) and at most one wrong: when this test was written, one was (a start by
    node 18 named node 12, 1.1 m off and in sight, and the approach ended nearest node 18), a
    known failure of the method, left visible here; the issue's bounds (wrong <= 1 %) are the
    full evaluation's (`stereonav localize-eval`, tests marked slow). With the second look
    (`locate`: a lost robot with a hint steps towards it and looks again) and 3 nodes
    confirmed: 7 correct (one after a second look), 2 lost (no hint: summed margins 0.00 and
    0.06), the same one wrong; it asked 6 correct before. With the probe (a lost robot
    servos onto its best candidate before the second look): 8 correct (two after a second
    look), 1 lost (0.33 summed after the probe reached its node), the same one wrong. With
    weak answers probed too (`weak_margin`): that one (0.70 summed, for candidate 17) is
    probed and then correct (5.26 on node 17): 9 correct, 1 lost, none wrong."""
    from shared.sim.perturbation import profile

    tmap = small_map(map0, 24)
    index = load_or_build_index(tmap, lambda n, v: tmap.node(n).models[v].segments_cam_m,
                                "test-small", None)
    confirmer = InProcessConfirmer(tmap)
    results = [run_trial(world0, tmap, index, confirmer, node, start, profile("paper"), seed=k)
               for k, (node, start) in enumerate(draw_starts(world0, tmap, 10, seed=3))]
    outcomes = [(r.start_node, r.outcome, r.node, r.end_nearest) for r in results]
    assert sum(r.outcome == "wrong" for r in results) == 0, outcomes
    assert sum(r.outcome == "correct" for r in results) >= 9, outcomes
    for r in results:
        if r.outcome == "correct":  # on the node: within a servoing residual of it
            assert r.end_distance_m is not None and r.end_distance_m < 0.15, outcomes


def test_in_process_confirmation_equals_the_workers_full_databases(world0, map0):
    """The confirmer's databases hold the confirming scale range only and its scenes are
    prepared once per view: every result equals ``run_job`` on the full database (as the
    recognition workers build it) with the same scale range."""
    from shared.method.geometry import Pose2D
    from shared.method.recognition import build_model_database, run_job
    from shared.method.relocalisation import TurnViews
    from shared.sim.perturbation import profile
    from shared.sim.robot import SimulatedRobot

    node = map0.node(5)
    robot = SimulatedRobot(world0, Pose2D(node.true_pose.x_m + 0.2, node.true_pose.y_m, 0.0),
                           profile("paper"), np.random.default_rng(0))
    turn = TurnViews(np.zeros(2), (robot.capture(), robot.capture()))
    jobs = [ConfirmJob(5, 0, 0), ConfirmJob(5, 1, 1), ConfirmJob(6, 0, 0), ConfirmJob(5, 0, 1)]
    confirmer = InProcessConfirmer(map0)
    lo, hi = confirmer.params.scale_range
    assert lo <= confirmer.database(5, 0).scales.min() and confirmer.database(5, 0).scales.max() <= hi
    got = confirmer(turn, jobs)
    for job, res in zip(jobs, got, strict=True):
        full = build_model_database(map0.node(job.node).models[job.view].segments_cam_m, 0.0)
        assert full.n_entries > confirmer.database(job.node, job.view).n_entries
        want = run_job(turn.scenes_px[job.scene], full, scale_range=confirmer.params.scale_range)
        assert (res.trusted, res.margin, res.scale, res.score) == (
            want.trusted, want.margin, want.scale, want.score)


def three_node_index(map0: TopologicalMap, fingerprint: str, cache_dir):
    """The first 3 nodes of the default map and a small index of them (16 words)."""
    from shared.method.relocalisation import VocabularyParams

    tmap = small_map(map0, 3)
    return tmap, load_or_build_index(
        tmap, lambda n, v: tmap.node(n).models[v].segments_cam_m, fingerprint, cache_dir,
        params=VocabularyParams(n_words=16, sample_lines=2000, iterations=4))


class _Base:
    """A holonomic base integrating its commands (period 0.1 s); the compass is its heading."""

    def __init__(self, x_m: float, y_m: float, theta_rad: float) -> None:
        self.x, self.y, self.theta = x_m, y_m, theta_rad

    def command(self, vx_mps, vy_mps, omega_radps):
        c, s = math.cos(self.theta), math.sin(self.theta)
        self.x += 0.1 * (c * vx_mps - s * vy_mps)
        self.y += 0.1 * (s * vx_mps + c * vy_mps)
        self.theta += 0.1 * omega_radps

    def compass_rad(self):
        return self.theta


class _Sensor:
    def __init__(self) -> None:
        self.rng, self.captures = np.random.default_rng(0), 0

    def capture(self):
        self.captures += 1
        return self.rng.uniform(0, 480, size=(60, 4))


def test_a_lost_robot_with_a_hint_steps_towards_it_and_looks_again(map0, tmp_path):
    """`locate`: the first look leaves the robot lost, but its best candidate's one trusted
    view (scale 0.9: the robot behind that node) says where it is; it steps
    `retry_step_m` towards the node and turns again, and the second look names the node.
    Without a hint, or with no retries, it stays lost where it is."""
    from shared.method.relocalisation import locate

    tmap, index = three_node_index(map0, "fp-locate", tmp_path)
    looks: list[list[ConfirmJob]] = []

    def confirm(first_trusted, then_strong):
        def run(turn, jobs):
            looks.append(list(jobs))
            strong = len(looks) > 1 and then_strong
            hinted = next(j for j in jobs if j.node == jobs[0].node)
            return [FakeResult(True, 0.6, 1.0) if strong and j.node == hinted.node else
                    FakeResult(True, 0.3, 0.9) if first_trusted and j is hinted else
                    FakeResult(False, 0.0) for j in jobs]
        return run

    start = tmap.node(1).pose
    base = _Base(start.x_m + 0.5, start.y_m, 0.3)
    params = RelocalisationParams(views=8)
    loc = locate(_Sensor(), base, tmap, index, confirm(True, True), params)
    first = looks[0][0]
    assert len(looks) == 2 and loc.timings_s["attempts"] == 2
    assert not loc.lost and loc.node is not None
    # the step: from the first look's estimate towards the hinted node, retry_step_m long
    # (the estimate is 0.1 · depth behind that node on the hinted view's line)
    row = index.row(first.node, first.view)
    dist = index.depth_m[row] * (1 / 0.9 - 1)
    step = min(params.retry_step_m, dist)
    d = index.directions_rad[row]
    moved = math.hypot(base.x - start.x_m - 0.5, base.y - start.y_m)
    assert moved == pytest.approx(step, abs=0.02)
    assert (base.x - start.x_m - 0.5) * math.cos(d) + (base.y - start.y_m) * math.sin(d) == \
        pytest.approx(step, abs=0.02)  # along the view's direction, towards the node

    for first_trusted, retries in ((False, 1), (True, 0)):
        looks.clear()
        base = _Base(start.x_m + 0.5, start.y_m, 0.3)
        loc = locate(_Sensor(), base, tmap, index, confirm(first_trusted, True),
                     replace(params, retries=retries))
        assert loc.lost and loc.node is None and len(looks) == 1
        assert loc.timings_s["attempts"] == 1
        assert math.hypot(base.x - start.x_m - 0.5, base.y - start.y_m) < 1e-9


def test_a_trial_is_on_the_node_it_named_when_another_lies_at_the_same_place():
    """Two nodes 1 cm apart (a path through a junction twice, as world 11's 44 and 48): a
    robot stopped on them is on either; a node 0.4 m off is not the one it is on."""
    from shared.experiments.kidnapped import on_node
    from shared.method.geometry import Pose2D
    from tests.support.scripted_system import synthetic_map

    tmap = synthetic_map(((0.0, 0.0), (0.01, 0.0), (0.4, 0.0)), ((0, 1), (1, 2)))
    x0, y0 = tmap.node(0).true_pose.x_m, tmap.node(0).true_pose.y_m  # (the truth is offset)
    here = Pose2D(x0 + 0.012, y0, 0.0)  # nearest node 1, 1.2 cm from node 0
    assert on_node(tmap, 1, here) and on_node(tmap, 0, here)
    assert not on_node(tmap, 2, here)
    between = Pose2D(x0 + 0.25, y0, 0.0)  # 0.15 m from node 2, 0.24 m from node 1
    assert on_node(tmap, 2, between) and not on_node(tmap, 1, between)


def test_a_lost_robot_with_a_probe_servos_onto_its_best_candidate_and_looks_again(
        map0, tmp_path):
    """`locate` with a probe: the first look leaves the robot lost with a hint (two trusted
    views of its best candidate, margins 0.45 and 0.5: 0.55 over the trust threshold, under
    the bar); rather than stepping towards the
    estimate it probes that candidate on the view with the larger margin — once, between the
    looks, the base left to the probe — and the second look (strong) names the node. A probe
    that does not get there still leads to the second look, judged by the same bar; with no
    retries there is no probe."""
    from shared.method.relocalisation import locate

    tmap, index = three_node_index(map0, "fp-probe", tmp_path)
    looks: list[list[ConfirmJob]] = []
    hinted: list[ConfirmJob] = []

    def confirm(turn, jobs):
        looks.append(list(jobs))
        if len(looks) == 1:
            mine = [j for j in jobs if j.node == jobs[0].node]
            hinted[:] = mine[:2]
            return [FakeResult(True, 0.45, 0.95) if j is mine[0] else
                    FakeResult(True, 0.5, 0.95) if j is mine[1] else
                    FakeResult(False, 0.0) for j in jobs]
        return [FakeResult(True, 0.6, 1.0) if j.node == hinted[0].node else
                FakeResult(False, 0.0) for j in jobs]

    probes: list[tuple[int, int]] = []

    def probe(reached):
        def run(node, view):
            probes.append((node, view))
            return reached
        return run

    params = RelocalisationParams(views=8)
    start = tmap.node(1).pose
    for reached in (True, False):
        looks.clear()
        probes.clear()
        base = _Base(start.x_m + 0.5, start.y_m, 0.3)
        loc = locate(_Sensor(), base, tmap, index, confirm, params, probe=probe(reached))
        assert len(looks) == 2 and loc.timings_s["attempts"] == 2
        assert probes == [(hinted[0].node, hinted[1].view)]  # the larger margin's view
        assert loc.timings_s["probes_reached"] == float(reached)
        assert not loc.lost and loc.node is not None
        # no step of its own: the probe (here, one that stays) moved the robot
        assert math.hypot(base.x - start.x_m - 0.5, base.y - start.y_m) < 1e-9
    looks.clear()
    probes.clear()
    loc = locate(_Sensor(), _Base(start.x_m, start.y_m, 0.3), tmap, index, confirm,
                 replace(params, retries=0), probe=probe(True))
    assert loc.lost and probes == [] and len(looks) == 1


def test_a_candidate_put_beyond_the_offset_guard_is_probed_and_the_second_look_decides(
        map0, tmp_path):
    """`locate` with a probe: the first look's best candidate has strong trusted views, but
    they put the robot beyond `max_offset_m` from it — no answer, and no position to step
    from. The candidate is still a place to look from: the robot probes it on its best
    trusted view, and the second look (within the guard) names the node. Without a probe,
    or with `probe_far` off, such a robot is lost after one look."""
    from shared.method.relocalisation import locate

    tmap, index = three_node_index(map0, "fp-far", tmp_path)
    looks: list[int] = []

    def confirm(turn, jobs):
        looks.append(len(jobs))
        mine = [j for j in jobs if j.node == jobs[0].node][:2]
        scale = 0.8 if len(looks) == 1 else 1.0  # (0.8: the robot 0.25 · depth behind it)
        return [FakeResult(True, 0.9, scale) if j in mine else FakeResult(False, 0.0)
                for j in jobs]

    probes: list[tuple[int, int]] = []

    def probe(node, view):
        probes.append((node, view))
        return True

    params = RelocalisationParams(views=8, max_offset_m=0.1)
    start = tmap.node(1).pose
    loc = locate(_Sensor(), _Base(start.x_m, start.y_m, 0.3), tmap, index, confirm, params,
                 probe=probe)
    assert len(looks) == 2 and len(probes) == 1
    assert not loc.lost and loc.node is not None and loc.candidates[0].node == probes[0][0]
    for kwargs, p in (({}, params), ({"probe": probe}, replace(params, probe_far=False))):
        looks.clear()
        probes.clear()
        loc = locate(_Sensor(), _Base(start.x_m, start.y_m, 0.3), tmap, index, confirm, p,
                     **kwargs)
        assert len(looks) == 1 and probes == [] and loc.lost and loc.position_m is None
        assert "beyond 0.1 m: not credible" in loc.message


class _ScriptedLoops:
    """A local navigator that drives forward and says `reached` at its `reach_at`-th step."""

    def __init__(self, reach_at: int | None) -> None:
        self.reach_at, self.steps, self.begun = reach_at, 0, []

    def begin(self, node, view):
        self.begun.append((node.id, view))

    def step(self, scene_lines_px):
        from shared.method.navigation import LocalStep

        self.steps += 1
        return LocalStep(0.1, 0.0, 0.0, self.steps == self.reach_at)


def test_servo_probe_turns_to_the_view_and_gives_up_after_its_steps(map0):
    """`servo_probe`: the robot turns by compass to the view's direction, servos onto the node
    on that view, and says whether it got there; loops that never get there stop after
    `probe_steps` control steps (not the mission's budget), the robot left where they were."""
    from shared.method.relocalisation import servo_probe

    node = map0.node(4)
    params = RelocalisationParams(probe_steps=7)
    for reach_at, want in ((3, True), (None, False)):
        base, loops = _Base(0.0, 0.0, 0.0), _ScriptedLoops(reach_at)
        probe = servo_probe(map0.node, _Sensor(), base, loops, params)
        assert probe(4, 5) is want
        assert loops.begun[0] == (4, 5)
        assert abs(math.remainder(base.theta - node.view_direction_rad(5), math.tau)) < 0.05
        assert loops.steps == (3 if want else params.probe_steps)


def test_a_canceled_relocalisation_stops_between_the_turns_steps(map0, tmp_path):
    """`locate` checks `should_cancel` before each capture of the turn: Canceled, no
    confirmation asked."""
    from shared.method.navigation import Canceled
    from shared.method.relocalisation import locate

    tmap, index = three_node_index(map0, "fp-cancel", tmp_path)
    sensor, asked = _Sensor(), []
    with pytest.raises(Canceled):
        locate(sensor, _Base(0.0, 0.0, 0.0), tmap, index, lambda t, j: asked.append(j),
               RelocalisationParams(views=8), should_cancel=lambda: sensor.captures >= 3)
    assert sensor.captures == 3 and asked == []


def test_a_weak_answer_is_probed_and_the_look_from_the_candidate_decides(map0, tmp_path):
    """`locate` with a probe: a first look that answers with a summed margin under
    `weak_margin` (two trusted views of 0.55: 0.7 over the trust threshold, over the bar but
    weak) does not answer yet: the robot probes the candidate and the second look decides —
    here it sees nothing, so the robot is lost, not named on the weak evidence. Without a
    probe, or with `weak_margin` 0, the first look's answer stands."""
    from shared.method.relocalisation import locate

    tmap, index = three_node_index(map0, "fp-weak", tmp_path)
    looks: list[int] = []

    def confirm(turn, jobs):
        looks.append(len(jobs))
        if len(looks) > 1:
            return [FakeResult(False, 0.0) for _ in jobs]
        mine = [j for j in jobs if j.node == jobs[0].node][:2]
        return [FakeResult(True, 0.55, 1.0) if j in mine else FakeResult(False, 0.0)
                for j in jobs]

    probes: list[tuple[int, int]] = []

    def probe(node, view):
        probes.append((node, view))
        return True

    params = RelocalisationParams(views=8)
    assert params.weak_margin > 0.7
    start = tmap.node(1).pose
    loc = locate(_Sensor(), _Base(start.x_m, start.y_m, 0.3), tmap, index, confirm, params,
                 probe=probe)
    assert len(looks) == 2 and len(probes) == 1 and loc.lost and loc.node is None
    for kwargs, p in (({}, params), ({"probe": probe}, replace(params, weak_margin=0.0))):
        looks.clear()
        probes.clear()
        loc = locate(_Sensor(), _Base(start.x_m, start.y_m, 0.3), tmap, index, confirm, p,
                     **kwargs)
        assert len(looks) == 1 and probes == [] and not loc.lost and loc.node is not None
        assert loc.candidates[0].margin_sum == pytest.approx(0.7)


def test_a_trial_whose_approach_fails_is_judged_lost_as_the_controller_answers(
        world0, map0, monkeypatch):
    """The controller answers `lost` when it cannot reach the node it named, after looking
    again once from where the approach stopped (it never names such a node); the trial judges
    what the system says, so the same case is lost, not wrong."""
    from shared.experiments import kidnapped as trial
    from shared.method.navigation import NodeNotReached
    from shared.method.relocalisation.relocalise import Localisation
    from shared.sim.perturbation import profile

    node, start = draw_starts(world0, map0, 1, seed=3)[0]
    named = next(n.id for n in map0.nodes if n.id != node)
    looks: list[int] = []

    def locate(*args, **kwargs):
        looks.append(1)
        return Localisation(named, 0, 0.9, False)

    monkeypatch.setattr(trial, "locate", locate)

    def unreachable(loc, *a, **k):
        raise NodeNotReached(f"node {loc.node} not reached within 600 control steps")

    monkeypatch.setattr(trial, "approach", unreachable)
    r = trial.run_trial(world0, map0, None, None, node, start, profile("paper"), seed=0)
    assert r.outcome == "lost" and r.node is None, r
    assert f"named node {named} but could not reach it" in r.message
    assert looks == [1, 1]  # it looked again from where the missed approach stopped


def test_a_named_node_not_reached_is_looked_for_again_once_and_never_named():
    """`reach_named_node`: a look naming a node the approach misses (NodeNotReached) is
    followed by a look from where the robot stopped, whose node is approached; a second miss,
    or a second look that is lost, leaves the robot lost, naming no node. `looks_after_miss`
    0 answers the first miss lost. A cancel is no miss: Canceled passes, no look after it."""
    from shared.method.navigation import Canceled, NodeNotReached
    from shared.method.relocalisation import reach_named_node
    from shared.method.relocalisation.relocalise import Localisation

    def run(answers, misses, params=None):
        looks, approached = [], []

        def look():
            looks.append(answers[len(looks)])
            node = looks[-1]
            return Localisation(None, None, 0.1, True, message="lost: weak") if node is None \
                else Localisation(node, 0, 0.9, False, (0.0, 0.0), message=f"node {node}")

        def approach_to(loc):
            approached.append(loc.node)
            if loc.node in misses:
                raise misses[loc.node](f"node {loc.node} not reached within 600 control steps")

        return reach_named_node(look, approach_to, params or RelocalisationParams()), looks, \
            approached

    loc, looks, approached = run([4, 7], {4: NodeNotReached})
    assert (loc.node, loc.lost, looks, approached) == (7, False, [4, 7], [4, 7])
    loc, looks, approached = run([4, 7], {4: NodeNotReached, 7: NodeNotReached})
    assert loc.lost and loc.node is None and loc.view is None and approached == [4, 7]
    assert "named node 7 but could not reach it" in loc.message
    loc, looks, approached = run([4, None], {4: NodeNotReached})
    assert loc.lost and loc.message == "lost: weak" and approached == [4]
    loc, looks, approached = run([4, 7], {4: NodeNotReached},
                                 replace(RelocalisationParams(), looks_after_miss=0))
    assert loc.lost and looks == [4] and "named node 4 but could not reach it" in loc.message
    loc, looks, approached = run([None], {})
    assert loc.lost and approached == []
    with pytest.raises(Canceled):
        run([4, 7], {4: Canceled})


def test_localize_eval_passes_its_options_to_the_relocalisation(monkeypatch, tmp_path):
    """`stereonav localize-eval`'s options reach `RelocalisationParams` (the README's runs of
    the method before a rule use them); the defaults are the params' own."""
    from services.cli import localize_eval
    from services.cli.main import main

    seen = []

    def evaluate(config, progress=None):
        seen.append(config.params)
        return {"trials": 0, "correct_rate": 0.0, "lost_rate": 0.0, "wrong_rate": 0.0,
                "first_look_rate": 0.0,
                "median_s": 0.0, "p95_s": 0.0, "wall_s": 0.0, "load_avg_before": [0.0] * 3,
                "load_avg_after": [0.0] * 3}

    monkeypatch.setattr(localize_eval, "evaluate", evaluate)
    assert main(["localize-eval", "--trials", "1"]) == 0
    assert main(["localize-eval", "--trials", "1", "--looks-after-miss", "0", "--no-probe-far",
                 "--probe-steps", "0", "--retries", "2"]) == 0
    assert seen[0] == RelocalisationParams()
    assert seen[1] == replace(RelocalisationParams(), looks_after_miss=0, probe_far=False,
                              probe_steps=0, retries=2)
