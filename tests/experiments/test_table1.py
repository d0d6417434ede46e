"""The evaluation's bookkeeping: experiment choice, Table 1 statistics, its layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.experiments.table1 import choose_experiments, summarise, table
from shared.method.navigation import NodeApproach


def test_experiments_are_reproducible_and_long_enough(map0):
    a = choose_experiments(map0, 4, seed=0)
    assert a == choose_experiments(map0, 4, seed=0)
    assert a != choose_experiments(map0, 4, seed=1)
    assert len(set(a)) == 4
    for s, t in a:
        assert len(map0.plan(s, t)) >= 10


def test_impossible_request_is_a_clear_error(map0):
    with pytest.raises(ValueError, match="fewer than"):
        choose_experiments(map0, 3, seed=0, min_path_nodes=500)


def test_summary_is_mean_and_std_of_absolute_residuals():
    approaches = [NodeApproach(1, 0, 10, 0.10, -0.02, math.radians(-0.5)),
                  NodeApproach(2, 0, 12, -0.06, 0.04, math.radians(0.3))]
    s = summarise(approaches)
    assert s["dx_cm_mean"] == pytest.approx(8.0) and s["dx_cm_std"] == pytest.approx(2.0)
    assert s["dy_cm_mean"] == pytest.approx(3.0) and s["dy_cm_std"] == pytest.approx(1.0)
    assert s["dtheta_deg_mean"] == pytest.approx(0.4)
    assert all(np.isnan(v) for v in summarise([]).values())


def test_table_layout_has_a_row_per_experiment_and_the_mean():
    from shared.experiments.table1 import ExperimentResult

    r = ExperimentResult(0, 9, list(range(10)), True, 9, 8.0, 2.0, 3.0, 1.0, 0.4, 0.1, 300)
    text = table([r, r])
    lines = text.splitlines()
    assert len(lines) == 4 and "ΔX (cm)" in lines[0]
    assert "8.00 ± 2.00" in lines[1] and lines[3].startswith("mean")


def _result(reached: bool, residuals: list[tuple[float, float, float]]):
    from shared.experiments.table1 import ExperimentResult

    approaches = [{"node": k, "view": 0, "steps": 10, "dx_cm": dx, "dy_cm": dy,
                   "dtheta_deg": dth} for k, (dx, dy, dth) in enumerate(residuals)]
    return ExperimentResult(0, 9, list(range(10)), reached, len(residuals),
                            *([float("nan")] * 6), 300,
                            error=None if reached else {"code": "node_not_reached",
                                                        "message": "x"},
                            approaches=approaches)


def test_summary_pools_every_approached_node_and_counts_failures():
    from shared.experiments.table1 import summary, summary_table

    ok = _result(True, [(1.0, -2.0, 0.1), (-3.0, 1.0, -0.3)])
    failed = _result(False, [(20.0, 4.0, 0.5)])  # stopped after one node, far off
    s = summary([ok, failed])
    assert (s["experiments"], s["reached"], s["nodes"]) == (2, 1, 3)
    assert s["reached_rate"] == 0.5
    # the failed experiment's node stays in the statistics, absolute values
    assert s["dx_cm"]["mean"] == pytest.approx(8.0)
    assert s["dx_cm"]["max"] == 20.0 and s["dx_cm"]["p50"] == 3.0
    assert s["dx_cm"]["p95"] == pytest.approx(np.percentile([1.0, 3.0, 20.0], 95))
    assert s["dy_cm"]["mean"] == pytest.approx(7.0 / 3.0)
    assert s["dtheta_deg"]["max"] == 0.5
    text = summary_table([("paper", s, 12.0)])
    assert "1/2" in text and "8.00" in text and "12s" in text
    empty = summary([_result(False, [])])
    assert empty["reached_rate"] == 0.0 and math.isnan(empty["dx_cm"]["mean"])


def test_world_seeds_parse_ranges_and_lists():
    from shared.experiments.table1 import parse_world_seeds

    assert parse_world_seeds("100-119") == list(range(100, 120))
    assert parse_world_seeds("3,5,8") == [3, 5, 8]
    assert parse_world_seeds("0-2, 7,1") == [0, 1, 2, 7]
    for bad in ("", "a-b", "5-3", "1,,2", "-4", "1-"):
        with pytest.raises(ValueError):
            parse_world_seeds(bad)


def test_paper_mode_switches_every_addition_off():
    from shared.experiments.table1 import paper_mode
    from shared.method.local_navigation import NavigatorParams
    from shared.method.navigation import NavigationParams

    nav, local = paper_mode()
    default_nav, default_local = NavigationParams(), NavigatorParams()
    assert default_nav.approach_standoff_m is not None and nav.approach_standoff_m is None
    assert default_nav.map_frame_turns and not nav.map_frame_turns
    assert (nav.min_model_segments, nav.min_model_depth_m) == (0, 0.0)
    assert default_local.search_distance_m > 0.0 and local.search_distance_m == 0.0
    assert default_local.rate_theta_i > 0.0 and local.rate_theta_i == 0.0
    assert default_nav.view_patience_steps is not None and nav.view_patience_steps is None
