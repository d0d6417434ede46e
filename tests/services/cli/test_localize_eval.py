"""`stereonav localize-eval` (issue 10): the kidnapped-robot evaluation against the issue's
bounds under `paper` on the default world — correct_rate >= 0.95, wrong_rate <= 0.01. Long (100
trials, each a turn on the spot, the confirmation and an approach): marked slow. The compute
time per trial is reported in the JSON (and the README), never asserted here."""

from __future__ import annotations

import json

import pytest

from services.cli.main import main


@pytest.mark.slow
@pytest.mark.timeout(1800)  # 100 trials: ~3 min on an idle machine, far more under load
def test_localize_eval_meets_the_bounds(tmp_path):
    out = tmp_path / "localize.json"
    assert main(["localize-eval", "--world-seed", "0", "--trials", "100", "--profile", "paper",
                 "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["trials"] == 100 and len(doc["results"]) == 100
    assert abs(doc["correct_rate"] + doc["lost_rate"] + doc["wrong_rate"] - 1.0) < 1e-9
    assert doc["correct_rate"] >= 0.95, doc
    assert doc["wrong_rate"] <= 0.01, doc
    # the first look named the node the robot ends on: part of the correct trials
    assert 0.0 <= doc["first_look_rate"] <= doc["correct_rate"], doc
    assert doc["median_s"] > 0 and doc["command"].startswith("stereonav localize-eval")
