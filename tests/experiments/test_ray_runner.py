"""The evaluation on Ray: the same results as the process pool on the same tasks, maps put
into the object store once, and a worker killed mid-task losing only that task (retried)."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest
import ray

from services.cli.evaluate import EvalConfig, evaluate_worlds, load_maps
from shared.experiments.search_space import method_setting

#: the pool's workers fork from a process whose OpenBLAS already runs a thread per core, Ray's
#: start with one thread: the GEMMs sum in another order, and the loops, fed back, carry the
#: last bits into the trajectory (measured: |ΔX| means 1.1114 and 1.1133 cm on a one-hop
#: experiment). What both runners promise is the same experiment: the same pairs, the same
#: outcome, nodes and views, the same residuals to well under a millimetre.
RESIDUAL_ATOL = {"dx_cm": 0.05, "dy_cm": 0.05, "dtheta_deg": 0.005}


def assert_same_results(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for key in ("world_seed", "start_node", "target_node", "path", "reached",
                    "nodes_approached", "error"):
            assert x[key] == y[key], key
        assert [(p["node"], p["view"]) for p in x["approaches"]] == \
            [(p["node"], p["view"]) for p in y["approaches"]]
        assert abs(x["steps"] - y["steps"]) <= max(2, 0.05 * y["steps"]), (x["steps"], y["steps"])
        for p, q in zip(x["approaches"], y["approaches"], strict=True):
            for key, atol in RESIDUAL_ATOL.items():
                assert abs(p[key] - q[key]) <= atol, (key, p[key], q[key])
        end_x, end_y = x["trajectory"][-1], y["trajectory"][-1]
        assert abs(end_x[0] - end_y[0]) <= 0.005 and abs(end_x[1] - end_y[1]) <= 0.005


def _config(**kw) -> EvalConfig:
    return EvalConfig((0, 1), experiments=1, min_path_nodes=2, jobs=2, **kw)


def test_ray_gives_the_process_pools_results(tiny_maps, local_ray):
    # two experiments of one world; a setting other than the defaults travels with the tasks
    config = EvalConfig((0,), experiments=2, min_path_nodes=2, jobs=2,
                        setting=method_setting({"navigator.rate_x": 1.5,
                                                "navigator.thresholds.position_px": 3.0}))
    maps = load_maps(config)
    pool, _ = evaluate_worlds(config, maps)
    ray_results, _ = local_ray.evaluate(config, maps)
    assert [r["world_seed"] for r in ray_results] == [0, 0]
    assert all(r["reached"] and r["nodes_approached"] >= 1 for r in ray_results)
    assert_same_results(ray_results, pool)
    # the world's map went into the object store once for both tasks
    assert list(local_ray._maps) == [(0, id(maps[0]))]


def test_the_eval_command_runs_on_ray(tiny_maps, local_ray, tmp_path):
    from services.cli.main import main

    out = tmp_path / "e.json"
    assert main(["eval", "--world-seed", "0", "--experiments", "1", "--min-path-nodes", "2",
                 "--runner", "ray", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert [e["reached"] for e in data["experiments"]] == [True]
    assert ray.is_initialized()  # it joined the Ray it found, and left it running


def _ray_task_pids(name: str = "evaluation_task") -> list[int]:
    """Ray workers now running a task of `name` (their process title says so)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if cmdline.startswith(f"ray::{name}".encode()):
                pids.append(int(entry.name))
    return pids


@pytest.mark.slow
def test_a_worker_killed_mid_task_loses_only_that_task(tiny_maps, local_ray):
    config = _config()
    maps = load_maps(config)
    expected, _ = local_ray.evaluate(config, maps)
    killed: list[int] = []

    def kill_one() -> None:
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            pids = _ray_task_pids()
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    got, _ = local_ray.evaluate(config, maps)
    killer.join()
    assert killed, "no Ray worker was seen running a task"
    # the killed task ran again from its own seeds on a fresh worker: the same result to the
    # bit (both on one BLAS thread), and the other task untouched
    drop = {"wall_s"}
    assert [{k: v for k, v in r.items() if k not in drop} for r in got] == \
        [{k: v for k, v in r.items() if k not in drop} for r in expected]
