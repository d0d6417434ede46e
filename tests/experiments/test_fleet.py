"""The kinematic fleet evaluation (issue #26): with traffic control no robots touch and no two
stand on one mutex group; without it, on the same starts and goals, they do."""

from __future__ import annotations

import json

import pytest

from shared.experiments.fleet import FleetConfig, run_fleet
from tests.support.scripted_system import synthetic_map

# a 4 x 4 grid of nodes 2 m apart: paths cross everywhere
GRID_XY = [(2.0 * i, 2.0 * j) for j in range(4) for i in range(4)]
GRID_EDGES = ([(j * 4 + i, j * 4 + i + 1) for j in range(4) for i in range(3)]
              + [(j * 4 + i, (j + 1) * 4 + i) for j in range(3) for i in range(4)])


@pytest.fixture(scope="module")
def grid():
    return synthetic_map(GRID_XY, GRID_EDGES)


def test_traffic_control_prevents_the_conflicts_it_is_for(grid) -> None:
    on = run_fleet(grid, FleetConfig(robots=4, goals=16, seed=0))
    off = run_fleet(grid, FleetConfig(robots=4, goals=16, seed=0, traffic=False))
    assert (on["collisions"], on["node_conflicts"], on["unresolved_deadlocks"]) == (0, 0, 0)
    assert on["succeeded"] == on["goals"] == 16
    assert on["wait_s"]["count"] > 0 and on["wait_s"]["p95"] >= on["wait_s"]["mean"] > 0
    assert off["collisions"] > 0 and off["node_conflicts"] > 0
    assert off["wait_s"]["count"] == 0 and off["deadlocks"] == 0
    # waiting costs time: the fleet without right of way finishes sooner (and crashes)
    assert off["throughput_goals_per_min"] > on["throughput_goals_per_min"] > 0


def test_the_run_is_reproducible_and_accounts_for_every_goal(grid) -> None:
    config = FleetConfig(robots=3, goals=9, seed=4)
    result = run_fleet(grid, config)
    assert result == run_fleet(grid, config)
    assert result["succeeded"] + result["failed"] == 9


def test_the_command_writes_both_runs(grid, tmp_path, capsys) -> None:
    from services.cli.main import main
    from shared.sim.mapbuild import save_built

    save_built(grid, tmp_path / "grid.snmap")
    out = tmp_path / "fleet.json"
    assert main(["fleet-eval", "--map", str(tmp_path / "grid.snmap"), "--robots", "4",
                 "--goals", "16", "--compare", "--json", str(out)]) == 0
    body = json.loads(out.read_text())
    assert body["on"]["traffic_control"] is True and body["off"]["traffic_control"] is False
    assert body["on"]["collisions"] == 0 and body["off"]["collisions"] > 0
    assert {"goals", "succeeded", "collisions", "deadlocks", "node_conflicts", "wait_s",
            "throughput_goals_per_min"} <= set(body["on"])
    assert "traffic control off" in capsys.readouterr().out


# a corridor 0-1-2-3-4 with a dead-end bay 5 off node 2
CORRIDOR_XY = [(0.0, 0.0), (2.0, 0.0), (4.0, 0.0), (6.0, 0.0), (8.0, 0.0), (4.0, 2.0)]
CORRIDOR_EDGES = [(0, 1), (1, 2), (2, 3), (3, 4), (2, 5)]


def test_a_robot_done_in_the_corridor_parks_in_the_bay_so_the_other_gets_through() -> None:
    corridor = synthetic_map(CORRIDOR_XY, CORRIDOR_EDGES)
    # robot-1 ends its work on node 2, in robot-2's way from 0 to 4
    assigned = ((3, (2,)), (0, (4,)))
    parked = run_fleet(corridor, FleetConfig(robots=2, goals=2, assigned=assigned))
    walled = run_fleet(corridor, FleetConfig(robots=2, goals=2, assigned=assigned,
                                             parking=False))
    assert walled["succeeded"] == 1 and walled["failed"] == 1
    assert parked["succeeded"] == 2 and parked["parks"] + parked["yields"] >= 1
    assert (parked["collisions"], parked["node_conflicts"]) == (0, 0)


def test_a_robot_walling_in_the_one_on_its_target_steps_aside_and_gets_there() -> None:
    corridor = synthetic_map(CORRIDOR_XY, CORRIDOR_EDGES)
    # robot-1 rests in bay 5, whose only way out is node 2, where robot-2 starts for bay 5
    assigned = ((5, ()), (2, (5,)))
    backed = run_fleet(corridor, FleetConfig(robots=2, goals=1, assigned=assigned))
    walled = run_fleet(corridor, FleetConfig(robots=2, goals=1, assigned=assigned,
                                             back_off=False))
    assert walled["succeeded"] == 0 and walled["failed"] == 1
    assert backed["succeeded"] == 1 and backed["back_offs"] == 1 and backed["yields"] == 1
    assert (backed["collisions"], backed["node_conflicts"]) == (0, 0)


def test_parking_keeps_the_grid_fleet_safe_and_live(grid) -> None:
    on = run_fleet(grid, FleetConfig(robots=6, goals=30, seed=1))
    assert on["succeeded"] == 30 and on["unresolved_deadlocks"] == 0
    assert (on["collisions"], on["node_conflicts"]) == (0, 0)
