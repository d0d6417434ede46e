"""Load (slow, issue #7): 8 robots x 5 goals on 2 recognition workers, the launched system with
its goal store on disk. Every goal succeeds; a retry of every submission with its
Idempotency-Key makes no second goal; the store holds all of them once the system stopped.

Each robot shuttles between its start node and a neighbour of a four-node corridor, `none`
profile, lockstep: the load is 40 missions' recognition jobs through one controller and two
workers, not the vision's accuracy.
"""

from __future__ import annotations

import time

import httpx
import pytest

from services.cli.launcher import LocalSystem, SystemConfig
from services.common.goals.model import GoalState
from services.common.goals.store import STATE_FILE, open_store
from shared.bus.session import free_tcp_port
from tests.support.wait import FINAL_STATES, wait_until
from tests.system.test_system import N_NODES, corridor_map  # noqa: F401 - the fixture

ROBOTS, GOALS_EACH = 8, 5


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_eight_robots_five_goals_each_on_two_workers(corridor_map, tmp_path) -> None:  # noqa: F811
    starts = [k * N_NODES // ROBOTS for k in range(ROBOTS)]  # two robots a node
    state_dir = tmp_path / "state"
    config = SystemConfig(workers=2, robots=ROBOTS, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}",
                          map_path=str(corridor_map), log_dir=tmp_path / "logs",
                          start_nodes=starts, profile="none", state_dir=state_dir)
    plan = {}  # robot -> targets: to a neighbour and back, five times
    for rid, s in zip(config.robot_ids(), starts, strict=True):
        other = s + 1 if s + 1 < N_NODES else s - 1
        plan[rid] = [other if k % 2 == 0 else s for k in range(GOALS_EACH)]
    t0 = time.monotonic()
    with LocalSystem(config, N_NODES) as system, httpx.Client(
            base_url=system.gateway_url, headers=system.auth_headers(), timeout=30.0) as http:
        ids = {}
        for attempt in range(2):  # the second round is every client retrying
            for rid, targets in plan.items():
                for k, target in enumerate(targets):
                    r = http.post("/api/v1/goals", json={"robot_id": rid, "target_node": target},
                                  headers={"Idempotency-Key": f"{rid}-{k}"})
                    assert r.status_code == 202, r.text
                    goal_id = r.json()["goal_id"]
                    assert ids.setdefault((rid, k), goal_id) == goal_id, attempt
        pages: list[dict] = []

        def all_final() -> dict | None:
            pages[:] = [http.get("/api/v1/goals", params={"limit": 500}).json()]
            final = all(g["state"] in FINAL_STATES for g in pages[0]["data"])
            return pages[0] if final else None

        # the goals' revisions are their progress: 10 min without a change fails, never a
        # total budget that a loaded machine outlasts
        page = wait_until(all_final, 600, interval_s=2.0,
                          progress=lambda: sum(g["revision"] for g in pages[0]["data"]),
                          message="the goals stopped progressing")
        assert page["count"] == ROBOTS * GOALS_EACH
        failed = [(g["robot_id"], g["error"]) for g in page["data"] if g["state"] != "succeeded"]
        assert failed == []
    minutes = (time.monotonic() - t0) / 60
    print(f"\n{ROBOTS} robots x {GOALS_EACH} goals on 2 workers: {minutes:.1f} min")

    store = open_store(state_dir / STATE_FILE)  # the system is down: what it kept on disk
    goals = store.goals()
    store.close()
    assert {g.goal_id for g in goals} == set(ids.values())
    assert all(g.state == GoalState.SUCCEEDED for g in goals)
    for rid, targets in plan.items():
        mine = [g for g in goals if g.robot_id == rid]  # submission order
        assert [g.target_node for g in mine] == targets
        assert all([r.node for r in g.residuals] == list(g.path[1:]) for g in mine)
