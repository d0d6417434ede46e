"""`stereonav tune` on the tiny maps: a study writes a standard JSON and an SQLite study that
Optuna (and so optuna-dashboard) reads, its first trial the defaults, the chosen setting
validated beside the defaults on a world the study never saw; a study killed mid-run resumes
from its file without repeating a finished trial; and the pieces the command is made of."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest

from services.cli.main import main
from services.cli.study import OBJECTIVES, TuneConfig, objective_values, prune_reason
from services.common.entry import EXIT_CONFIG
from shared.experiments.accuracy_goals import compare, recommended
from shared.experiments.search_space import defaults

FINISHED = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)


def _tune_args(db: Path, trials: int, *extra: str) -> list[str]:
    return ["tune", "--tune-worlds", "0", "--validate-worlds", "1", "--trials", str(trials),
            "--experiments", "1", "--min-path-nodes", "2", "--storage", f"sqlite:///{db}",
            "--jobs", "2", *extra]


def test_a_tiny_study_writes_its_json_and_an_sqlite_study(tiny_maps, tmp_path):
    db, out, figs = tmp_path / "study.db", tmp_path / "tune.json", tmp_path / "figs"
    assert main(_tune_args(db, 2, "--json", str(out), "--png", str(figs))) == 0
    doc = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert doc["finished_trials"] == 2 and len(doc["trials"]) == 2
    assert doc["ray_cluster"]["nodes"] == 1
    first = doc["trials"][0]
    assert first["params"] == pytest.approx(defaults())  # a new study starts from the defaults
    for t in doc["trials"]:
        if t["state"] == "COMPLETE":
            assert len(t["values"]) == len(OBJECTIVES)
            assert 0.0 <= t["values"][2] <= 1.0  # the reached rate
            assert t["user_attrs"]["summary"]["experiments"] == 1
    assert set(doc["pareto_front"]) <= {t["number"] for t in doc["trials"]}
    v = doc["validation"]
    assert v["worlds"] == [1]
    assert v["chosen"]["experiments"] == v["defaults"]["experiments"] == 1
    assert len(v["goals"]) == 7 and v["recommended"] == all(r["no_worse"] for r in v["goals"])
    # the study in its file, as optuna-dashboard would read it
    study = optuna.load_study(study_name="stereonav", storage=f"sqlite:///{db}")
    assert study.metric_names == [n for n, _ in OBJECTIVES]
    assert len(study.get_trials(states=FINISHED)) == 2
    assert study.user_attrs["tune_worlds"] == [0]
    assert (figs / "pareto_front.png").stat().st_size > 1000


def test_a_study_for_other_worlds_is_refused(tiny_maps, tmp_path, capsys):
    db = tmp_path / "study.db"
    config = TuneConfig((0,), (1,), 1, 1, min_path_nodes=2, storage=f"sqlite:///{db}")
    from services.cli.study import open_study

    open_study(config)
    assert main(_tune_args(db, 1, "--experiments", "2", "--runner", "pool")) == EXIT_CONFIG
    assert "was made for" in capsys.readouterr().err


def test_the_validation_worlds_must_be_unseen():
    with pytest.raises(ValueError, match="never sees"):
        TuneConfig((0, 1, 2), (2, 3), trials=1, experiments=1)


@pytest.mark.slow
def test_a_killed_study_resumes_without_repeating_finished_trials(tiny_maps, tmp_path):
    db = tmp_path / "study.db"
    storage = f"sqlite:///{db}"
    cmd = [sys.executable, "-m", "services.cli", *_tune_args(db, 3, "--runner", "pool")]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env={**os.environ})
    before: dict[int, tuple] = {}
    try:
        deadline = time.monotonic() + 600
        while not before and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            if db.exists():
                try:
                    study = optuna.load_study(study_name="stereonav", storage=storage)
                except (KeyError, Exception):  # the study is still being created
                    continue
                before = {t.number: (t.state, t.params, t.values)
                          for t in study.get_trials(states=FINISHED)}
        assert proc.poll() is None, "the study ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the command and its pool's processes
        proc.wait()
    assert before, "no trial finished in time"
    study = optuna.load_study(study_name="stereonav", storage=storage)
    assert len(study.get_trials(states=FINISHED)) < 3  # it was killed mid-study
    assert main(_tune_args(db, 3, "--runner", "pool")) == 0
    study = optuna.load_study(study_name="stereonav", storage=storage)
    finished = study.get_trials(states=FINISHED)
    assert len(finished) == 3  # the resumed run topped it up, it did not start again
    by_number = {t.number: t for t in study.trials}
    for number, (state, params, values) in before.items():
        t = by_number[number]
        assert (t.state, t.params, t.values) == (state, params, values)
    # no finished trial was run twice: the defaults (trial 0) once, every other draw unique
    keys = [tuple(sorted(t.params.items())) for t in finished]
    assert len(set(keys)) == len(keys)


def _result(reached: bool, residuals: list[tuple[float, float, float]], steps: int = 40,
            wall_s: float = 2.0) -> dict:
    return {"start_node": 0, "target_node": 1, "path": [0, 1], "reached": reached,
            "nodes_approached": len(residuals), "dx_cm_mean": 0.0, "dx_cm_std": 0.0,
            "dy_cm_mean": 0.0, "dy_cm_std": 0.0, "dtheta_deg_mean": 0.0,
            "dtheta_deg_std": 0.0, "steps": steps, "error": None, "wall_s": wall_s,
            "approaches": [{"node": 1, "view": 0, "steps": steps, "dx_cm": dx, "dy_cm": dy,
                            "dtheta_deg": dth} for dx, dy, dth in residuals]}


def test_objectives_are_residuals_in_units_of_their_bounds_and_the_costs():
    raw = [_result(True, [(1.5, -0.3, 0.03), (0.3, 0.6, -0.06)], steps=30, wall_s=3.0),
           _result(False, [(-0.6, 0.0, 0.15)], steps=60, wall_s=1.5)]
    mean_r, p95_r, reached, steps, compute = objective_values(raw)
    assert mean_r == pytest.approx(max(0.8 / 3.0, 0.3 / 3.0, 0.08 / 0.3))
    assert reached == 0.5
    assert steps == pytest.approx((30 + 30 + 60) / 3)
    assert compute == pytest.approx(4.5 / 3)
    assert p95_r >= mean_r
    assert objective_values([_result(False, [])])[0] == math.inf


def test_a_setting_failing_an_early_world_is_pruned():
    assert prune_reason([_result(True, [(0.5, 0.5, 0.05)])]) is None
    assert "reached 0 of 1" in prune_reason([_result(False, [(0.5, 0.5, 0.05)])])
    assert "residual" in prune_reason([_result(True, [(9.0, 0.5, 0.05)])])


def _summary(reached_rate: float, mean: float, p95: float) -> dict:
    stats = {"mean": mean, "p50": mean, "p95": p95, "max": p95}
    return {"reached_rate": reached_rate, "dx_cm": stats, "dy_cm": stats,
            "dtheta_deg": {k: v / 10 for k, v in stats.items()}}


def test_a_setting_is_recommended_only_if_no_worse_on_every_goal():
    base = _summary(1.0, 1.0, 2.0)
    better = compare(_summary(1.0, 0.8, 1.9), base)
    assert recommended(better) and all(r["chosen_meets"] for r in better)
    # better means but one more failure: not recommended
    fewer = compare(_summary(0.9, 0.5, 1.0), base)
    assert not recommended(fewer) and [r["no_worse"] for r in fewer].count(False) == 1
    # a worse tail alone is enough to refuse it
    assert not recommended(compare(_summary(1.0, 0.8, 2.5), base))
    # a p95 over three times its mean misses that goal
    rows = compare(_summary(1.0, 0.5, 1.6), base)
    assert not next(r for r in rows if r["goal"].startswith("dx_cm p95"))["chosen_meets"]


class _ScriptedRunner:
    """Answers each evaluation with the scripted results of its worlds, and records calls
    (what the study does with a runner's answers, without simulating)."""

    concurrent = False

    def __init__(self, by_world: dict[int, dict]) -> None:
        self.by_world = by_world
        self.calls: list[tuple[int, ...]] = []

    def evaluate(self, config, maps, on_result=None, progress=True):
        self.calls.append(config.world_seeds)
        return [{**self.by_world[ws], "world_seed": ws} for ws in config.world_seeds], 0.0


@pytest.mark.parametrize("early_reached, state", [(False, "PRUNED"), (True, "COMPLETE")])
def test_a_setting_failing_the_early_world_costs_no_other_world(early_reached, state):
    from services.cli.study import make_objective

    good = _result(True, [(0.5, 0.5, 0.05)])
    runner = _ScriptedRunner({0: _result(early_reached, [(0.5, 0.5, 0.05)]), 1: good, 2: good})
    config = TuneConfig((0, 1, 2), (3,), trials=1, experiments=1, prune_worlds=1)
    study = optuna.create_study(directions=[d for _, d in OBJECTIVES])
    study.optimize(make_objective(config, runner, {}), n_trials=1)
    trial = study.trials[0]
    assert trial.state.name == state
    if state == "PRUNED":
        assert runner.calls == [(0,)] and "reached 0 of 1" in trial.user_attrs["pruned"]
    else:
        assert runner.calls == [(0,), (1, 2)] and trial.values[2] == 1.0


def test_the_choice_is_the_fronts_surest_then_most_accurate_setting():
    from optuna.distributions import FloatDistribution
    from optuna.trial import create_trial

    from services.cli.study import choose

    study = optuna.create_study(directions=[d for _, d in OBJECTIVES])
    dist = {"navigator.rate_x": FloatDistribution(0.5, 2.0, log=True)}
    for rate_x, values in ((0.6, (0.2, 0.5, 0.9, 30, 1.0)),   # most accurate, one failure
                           (0.8, (0.5, 0.9, 1.0, 20, 1.0)),   # every target, fewest steps
                           (1.2, (0.4, 1.0, 1.0, 40, 1.0))):  # every target, more accurate
        study.add_trial(create_trial(params={"navigator.rate_x": rate_x}, distributions=dist,
                                     values=list(values)))
    assert choose(study).params == {"navigator.rate_x": 1.2}
