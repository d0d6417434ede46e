"""Recovery in the simulated world (issue #10): an obstacle put across an edge after the map
was taught; the goal reaches its target by another path.

The map is a ladder in world 0's corridor (two rows of four nodes 1 m apart, rungs between
them); a box then stands across the edge 1-2 of the south row, in the scene the sensor
renders and in the way of the base (`HolonomicBase.blocked`). The real planner, base,
sensor, recognition workers and controller run in threads on a loopback router (profile
`none`: this is about the mission logic, not the vision's noise). Slow: real recognition on
every control step, two failed attempts included (~130 s on 2 loaded cores).
"""

from __future__ import annotations

from contextlib import ExitStack

import numpy as np
import pytest

from services import controller
from services.common import request
from services.controller import ControllerParams
from shared.bus import keys
from shared.bus.schemas import GoalRequest, GoalStatus
from shared.method.geometry import Pose2D
from shared.method.navigation import NavigationParams
from shared.method.teaching import ExplorationParams
from shared.sim.crowd import box, bumps_into, place, with_obstacles
from shared.sim.exploration import explore
from shared.sim.mapbuild import save_built
from shared.sim.perturbation import profile
from tests.support.scripted_system import ROBOT, StatusLog, real_services
from tests.support.service_harness import (
    ServiceThread,
    mid_corridor_m,
    settings_for,
    wait_ready,
)

pytestmark = pytest.mark.slow

BOX_M = (0.4, 0.4, 0.8)  #: the obstacle: length, width, height [m]


def ladder_path(world) -> np.ndarray:
    """South row west to east, a rung north, north row back west: 8 nodes 1 m apart."""
    x0, y = mid_corridor_m(world)
    return np.array([(x0, y - 0.5), (x0 + 3.0, y - 0.5), (x0 + 3.0, y + 0.5), (x0, y + 0.5)])


def test_an_obstacle_across_an_edge_the_goal_goes_around_it(world0, tmp_path) -> None:
    # only 1 m edges (rows and rungs): the 1.41 m diagonals would pass the box
    tmap = explore(world0, ladder_path(world0), profile=profile("none"),
                   params=ExplorationParams(n_nodes=8, views_per_node=12, edge_radius_m=1.2))
    assert {(0, 1), (1, 2), (2, 3), (1, 6), (2, 5)} <= set(tmap.edges)
    assert not {(0, 2), (1, 5), (2, 6)} & set(tmap.edges)
    map_path = tmp_path / "ladder.snmap"
    save_built(tmap, map_path)
    a, b = tmap.node(1).true_pose, tmap.node(2).true_pose
    obstacle = Pose2D((a.x_m + b.x_m) / 2, (a.y_m + b.y_m) / 2, 0.0)  # across the edge 1-2
    scene = with_obstacles(world0, place(box(*BOX_M), [obstacle]))
    hit = bumps_into([obstacle], BOX_M[:2])
    assert not any(hit(n.true_pose) for n in tmap.nodes)  # every node stays free

    params = ControllerParams(sensor_timeout_s=20.0, job_timeout_s=60.0,
                              navigation=NavigationParams(max_steps_per_node=60))
    with ExitStack() as stack:
        router, client = stack.enter_context(real_services(map_path, scene, profile="none",
                                                           blocked=hit))
        status = StatusLog(client)
        stack.callback(status.sub.undeclare)
        ctl = ServiceThread(controller.run, settings_for(router, "controller"), params=params)
        stack.callback(ctl.stop)
        wait_ready(client, ctl, timeout_s=60.0)
        goal = request(client, keys.CONTROLLER_GOAL_SUBMIT,
                       GoalRequest(robot_id=ROBOT, target_node=3), GoalStatus, timeout_s=10.0)
        with status.cond:  # the goal ends (within the budgets: 3 hops, 2 failures, 4 more)
            status.cond.wait_for(lambda: status.history(goal.goal_id)
                                 and status.history(goal.goal_id)[-1].state
                                 in ("succeeded", "failed", "canceled"), 900.0)
        final = status.history(goal.goal_id)[-1]
        assert final.state == "succeeded", final
    # the edge under the box was given up on (other edges may be too: the box stands in
    # some of their views), each after two tries, and the path driven uses none of them
    blocked = set(final.blocked_edges)
    assert (1, 2) in blocked and final.recoveries >= 2 * len(blocked), final
    hops = {tuple(sorted(h)) for h in zip(final.path_nodes, final.path_nodes[1:], strict=False)}
    assert final.path_nodes[0] == 0 and final.path_nodes[-1] == 3
    assert not hops & blocked, final.path_nodes
