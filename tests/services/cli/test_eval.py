"""`stereonav eval`: figures from results, and (slow) the whole command on the default map."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from services.cli.evaluate import write_figures, write_json
from shared.experiments.table1 import ExperimentResult

PNG = b"\x89PNG\r\n\x1a\n"


def test_figures_and_json_from_results(map0, tmp_path):
    path = map0.plan(0, 12)
    traj = [[n.true_pose.x_m, n.true_pose.y_m, n.true_pose.theta_rad]
            for n in (map0.node(k) for k in path)]
    r = ExperimentResult(0, 12, path, True, len(path) - 1, 1.0, 0.5, 1.2, 0.4, 0.2, 0.1,
                         300, approaches=[{"node": path[1], "view": 0, "steps": 20, "dx_cm": 1.0,
                                           "dy_cm": 1.2, "dtheta_deg": 0.2}], trajectory=traj)
    figs = write_figures(tmp_path / "figs", map0, 0, "paper", [r], seed=0)
    assert [f.name for f in figs] == ["trajectories.png", "overlay.png"]
    for f in figs:
        assert f.read_bytes()[:8] == PNG and f.stat().st_size > 10_000
    write_json(tmp_path / "e.json", [r], {"profile": "paper"})
    back = json.loads((tmp_path / "e.json").read_text())
    exp = back["experiments"][0]
    for key in ("reached", "nodes_approached", "dx_cm_mean", "dx_cm_std", "dy_cm_mean",
                "dy_cm_std", "dtheta_deg_mean", "dtheta_deg_std", "trajectory"):
        assert key in exp
    assert np.allclose(exp["trajectory"], traj)


@pytest.mark.slow
def test_eval_command_on_the_default_world(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", "eval", "--world-seed", "0", "--experiments", "2",
         "--profile", "paper", "--json", str(tmp_path / "e.json"), "--png", str(tmp_path)],
        capture_output=True, text=True, timeout=1200)
    data = json.loads((tmp_path / "e.json").read_text())
    assert len(data["experiments"]) == 2
    assert all(e["reached"] for e in data["experiments"]), out.stdout
    assert out.returncode == 0 and "Table 1" in out.stdout


@pytest.mark.slow
def test_eval_over_several_worlds_writes_the_summary(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", "eval", "--world-seeds", "0-1", "--experiments",
         "1", "--profile", "crowded", "--jobs", "2", "--json", str(tmp_path / "e.json")],
        capture_output=True, text=True, timeout=1800)
    data = json.loads((tmp_path / "e.json").read_text())
    assert [e["world_seed"] for e in data["experiments"]] == [0, 1]
    s = data["summary"]
    assert s["experiments"] == 2 and s["nodes"] == sum(len(e["approaches"])
                                                       for e in data["experiments"])
    assert s["reached_rate"] == np.mean([e["reached"] for e in data["experiments"]])
    for key in ("dx_cm", "dy_cm", "dtheta_deg"):
        assert set(s[key]) == {"mean", "p50", "p95", "max"}
    assert data["profile"] == "crowded" and data["world_seeds"] == [0, 1]
    assert "Table 1 — world seed 1" in out.stdout, out.stderr


def _scripted_runs(monkeypatch, map0, fail_on_call: int | None) -> None:
    """Experiments that return at once (the `fail_on_call`-th raising): the pool, the files
    and the command around them are the real ones."""
    import shared.sim.mapbuild
    from services.cli import evaluate

    monkeypatch.setattr(shared.sim.mapbuild, "load_or_build", lambda *a, **k: map0)
    calls = []

    def run_task(config, world, tmap, k, start, target, world_seed, on_node_reached=None):
        calls.append(k)  # each worker process counts its own
        if len(calls) == fail_on_call:
            raise RuntimeError("the machine went down")
        path = tmap.plan(start, target)
        r = ExperimentResult(start, target, path, True, len(path) - 1, 1.0, 0.5, 1.2, 0.4,
                             0.2, 0.1, 300, approaches=[{"node": path[1], "view": 0, "steps": 20,
                                                         "dx_cm": float(k), "dy_cm": 1.0,
                                                         "dtheta_deg": 0.2}])
        return {"world_seed": world_seed, "wall_s": 0.0, **r.to_dict()}

    monkeypatch.setattr(evaluate, "run_task", run_task)


def test_a_run_stopped_early_keeps_the_experiments_that_finished(map0, tmp_path, monkeypatch):
    from services.cli.main import main

    _scripted_runs(monkeypatch, map0, fail_on_call=3)
    out = tmp_path / "e.json"
    with pytest.raises(RuntimeError, match="went down"):
        main(["eval", "--world-seed", "0", "--experiments", "3", "--jobs", "1",
              "--json", str(out)])
    data = json.loads(out.read_text())
    assert data["complete"] is False and data["experiments_planned"] == 3
    assert len(data["experiments"]) == 2 and data["summary"]["experiments"] == 2
    assert not list(tmp_path.glob(".*.tmp"))  # renamed into place, nothing half-written


def test_a_finished_run_is_marked_complete_in_task_order(map0, tmp_path, monkeypatch):
    from services.cli.main import main
    from shared.experiments.table1 import choose_experiments

    _scripted_runs(monkeypatch, map0, fail_on_call=None)
    out = tmp_path / "e.json"
    words = ["eval", "--world-seed", "0", "--experiments", "3", "--jobs", "2", "--json", str(out)]
    assert main(words) == 0
    data = json.loads(out.read_text())
    assert data["complete"] is True and data["experiments_planned"] == 3
    assert data["command"] == " ".join(["stereonav", *words])  # not pytest's own argv
    assert [(e["start_node"], e["target_node"]) for e in data["experiments"]] == \
        choose_experiments(map0, 3, 0)
