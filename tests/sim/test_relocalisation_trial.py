"""How a kidnapped-robot trial is judged (shared.experiments.kidnapped): "correct" ends on the
node named, within 10 cm of its capture pose; `first_look` when the first look named it."""

from __future__ import annotations

import pytest

from shared.experiments import kidnapped as trial
from shared.method.geometry import Pose2D
from shared.method.relocalisation.relocalise import Localisation
from shared.sim.perturbation import profile
from tests.support.scripted_system import synthetic_map

#: nodes 1 cm apart (a junction passed twice), one 0.4 m off, one far
TMAP = synthetic_map(((0.0, 0.0), (0.01, 0.0), (0.4, 0.0), (3.0, 0.0)), ((0, 1), (1, 2)))


def near(node: int, dx_m: float, dy_m: float = 0.0) -> Pose2D:
    p = TMAP.node(node).true_pose
    return Pose2D(p.x_m + dx_m, p.y_m + dy_m, 0.0)


def test_correct_needs_the_named_node_within_ten_centimetres():
    assert trial.judge(TMAP, 0, near(0, 0.0, 0.06)) == "correct"
    assert trial.judge(TMAP, 1, near(0, 0.0, 0.06)) == "correct"  # the same place
    # nearest to node 0 still, but 12 cm from its capture pose: not on it
    assert trial.judge(TMAP, 0, near(0, -0.12)) == "wrong"
    assert trial.judge(TMAP, 2, near(0, 0.0, 0.06)) == "wrong"  # another node's place
    assert trial.judge(TMAP, 2, near(2, 0.09)) == "correct"


@pytest.fixture
def scripted(monkeypatch, world0):
    """run_trial with the looks scripted (a node per look) and an approach that leaves the
    robot where it stands, or misses the nodes of `misses`."""
    from shared.method.navigation import NodeNotReached

    def run(answers: list[int | None], start: Pose2D, misses: frozenset = frozenset()):
        looks: list[int | None] = []

        def locate(*args, **kwargs):
            node = answers[len(looks)]
            looks.append(node)
            if node is None:
                return Localisation(None, None, 0.1, True, message="lost: weak")
            return Localisation(node, 0, 0.9, False)

        def approach(loc, *args, **kwargs):
            if loc.node in misses:
                raise NodeNotReached(f"node {loc.node} not reached within 600 control steps")

        monkeypatch.setattr(trial, "locate", locate)
        monkeypatch.setattr(trial, "approach", approach)
        return trial.run_trial(world0, TMAP, None, None, 0, start, profile("paper"), seed=0)

    return run


def test_a_first_look_that_names_the_node_the_robot_ends_on_counts(scripted):
    r = scripted([2], near(2, 0.03))
    assert r.outcome == "correct" and r.first_look and r.first_look_node == 2
    assert r.end_named_m == pytest.approx(0.03)


def test_a_second_look_after_a_miss_is_correct_but_not_a_first_look(scripted):
    r = scripted([3, 2], near(2, 0.03), misses=frozenset({3}))
    assert r.outcome == "correct" and r.node == 2
    assert r.first_look_node == 3 and not r.first_look


def test_a_robot_that_ends_too_far_from_the_node_it_named_is_wrong(scripted):
    r = scripted([2], near(2, 0.15))
    assert r.outcome == "wrong" and not r.first_look
    assert r.end_named_m == pytest.approx(0.15)


def test_first_look_rate_in_the_summary(scripted):
    results = [scripted([2], near(2, 0.03)), scripted([3, 2], near(2, 0.03), frozenset({3})),
               scripted([None], near(2, 0.03))]
    s = trial.summary(results)
    assert s["first_look_rate"] == pytest.approx(1 / 3)
    assert (s["correct_rate"], s["lost_rate"]) == pytest.approx((2 / 3, 1 / 3))
