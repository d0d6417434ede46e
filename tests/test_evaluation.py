"""The evaluation's bookkeeping: experiment choice, Table 1 statistics, its layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.evaluation import choose_experiments, summarise, table
from shared.navigation import NodeApproach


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
    from shared.evaluation import ExperimentResult

    r = ExperimentResult(0, 9, list(range(10)), True, 9, 8.0, 2.0, 3.0, 1.0, 0.4, 0.1, 300)
    text = table([r, r])
    lines = text.splitlines()
    assert len(lines) == 4 and "ΔX (cm)" in lines[0]
    assert "8.00 ± 2.00" in lines[1] and lines[3].startswith("mean")
