"""Accuracy of the method against README's bounds: a regression in it fails CI here.

The default suite drives one short path of world 0 under `paper` (biased base noise, the
compass's magnetic field) on the default map, taught under the same biased base (DESIGN §9),
and asserts the residual bounds; the slow suite runs a multi-world evaluation under `paper`
and `crowded` and asserts them over every approached node."""

from __future__ import annotations

import numpy as np
import pytest

from shared.experiments.table1 import run_experiment, summary
from shared.method.local_navigation import LocalNavigator
from shared.sim.perturbation import DetectorNoise
from shared.sim.perturbation import profile as perturbation_profile

#: README's bounds for `paper` (means over the approached nodes)
PAPER_DX_CM, PAPER_DY_CM, PAPER_DTHETA_DEG = 3.0, 3.0, 0.3


# ~25 s on an idle 2-core machine (5 nodes of visual servoing); the default 300 s limit is
# not enough when the machine is shared and loaded
@pytest.mark.timeout(1200)
def test_a_short_path_under_paper_meets_the_bounds(map0, world0):
    # the map a robot could build: taught under its own biased base, heading by compass
    assert map0.meta["base_noise"] == "biased"
    assert map0.meta["teach"]["heading_reference"] == "compass"
    target = next(t for t in range(1, len(map0.nodes)) if len(map0.plan(0, t)) == 6)
    paper = perturbation_profile("paper")
    nav = LocalNavigator(rng=np.random.default_rng([0, 6, 0]), line_noise=DetectorNoise(paper))
    result = run_experiment(map0, world0, 0, target, paper, nav, seed=0)
    assert result.reached, result.error
    assert result.nodes_approached == 5
    s = summary([result])
    assert s["reached_rate"] == 1.0
    assert s["dx_cm"]["mean"] <= PAPER_DX_CM, s
    assert s["dy_cm"]["mean"] <= PAPER_DY_CM, s
    assert s["dtheta_deg"]["mean"] <= PAPER_DTHETA_DEG, s


# ~10 s to build world 104's map on an idle 2-core machine (cached after), ~2 s a run
@pytest.mark.timeout(1200)
def test_a_view_whose_scale_reading_sticks_is_not_declared_reached_short():
    """World 104, node 18, view 8 (a never-tuned world): from the hop's end 0.3 m short the
    scale labelled at the entry 1.00 reads 1.00 (the entry below reads 0.93), and the visual
    loops used to declare the node reached 24-27 cm short. The runner doubts a declaration
    made well inside the standoff and approaches again from nearer.

    The failure was found on the map of the first teach (white base model, odometry
    heading), and this reproduces it there: on the map taught under the biased base the
    poses differ, and the approach is another one."""
    from shared.method.navigation import NavigationParams
    from shared.method.teaching import ExplorationParams
    from shared.sim.mapbuild import load_or_build
    from shared.sim.profiles import sim_profile
    from shared.sim.world import generate_world

    tmap = load_or_build(104, "paper", base_noise="white",
                         params=ExplorationParams(heading_reference="odometry"))
    world = generate_world(104)
    sim = sim_profile("paper")

    def approach(seed: int, params: NavigationParams | None = None):
        nav = LocalNavigator(rng=np.random.default_rng([seed, 6, 0]), line_noise=DetectorNoise(sim.perturbation))
        r = run_experiment(tmap, world, 19, 18, sim.perturbation, nav, seed=seed, params=params,
                           base_params=sim.base_params("biased"))
        assert r.reached, r.error
        return r.approaches[-1]

    for seed in (1, 3):
        stuck = approach(seed, NavigationParams(doubt_short_m=None))
        assert stuck["view"] == 8 and stuck["dx_cm"] < -20.0, stuck  # the failure, without
        a = approach(seed)
        assert a["view"] == 8 and abs(a["dx_cm"]) <= PAPER_DX_CM and abs(a["dy_cm"]) <= PAPER_DY_CM, a


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_several_worlds_under_paper_and_crowded_meet_the_bounds():
    from services.cli.evaluate import EvalConfig, as_results, evaluate_worlds, load_maps

    seeds = (100, 101, 102)
    out = {}
    for profile in ("paper", "crowded"):
        config = EvalConfig(seeds, experiments=2, profile=profile, jobs=2)
        raw, _ = evaluate_worlds(config, load_maps(config))
        out[profile] = summary(as_results(raw))
    paper, crowded = out["paper"], out["crowded"]
    assert paper["reached_rate"] == 1.0, paper
    for key, bound in (("dx_cm", PAPER_DX_CM), ("dy_cm", PAPER_DY_CM),
                       ("dtheta_deg", PAPER_DTHETA_DEG)):
        assert paper[key]["mean"] <= bound, (key, paper)
        assert paper[key]["p95"] <= 3.0 * paper[key]["mean"], (key, paper)
        assert crowded[key]["mean"] <= 2.0 * paper[key]["mean"], (key, crowded)
    assert crowded["reached_rate"] >= 0.95, crowded


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_several_worlds_under_double_reach_every_target():
    from services.cli.evaluate import EvalConfig, as_results, evaluate_worlds, load_maps

    config = EvalConfig((100, 101, 102), experiments=2, profile="double", jobs=2)
    raw, _ = evaluate_worlds(config, load_maps(config))
    double = summary(as_results(raw))
    assert double["reached_rate"] == 1.0, double
