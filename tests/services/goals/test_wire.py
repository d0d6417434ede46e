"""Goals on the wire: the longest goals still fit one bus message a page."""

from __future__ import annotations

from services.common.goals.model import (
    GoalErrorCode,
    Residual,
)
from services.common.goals.store import GoalStore


def test_a_full_page_of_the_longest_goals_fits_one_bus_message() -> None:
    from services.common.goals.wire import goal_to_wire
    from shared.bus.codec import MAX_PAYLOAD_BYTES, encode
    from shared.bus.schemas import GOAL_PAGE_MAX, GoalStatusList

    store = GoalStore(id_factory=lambda: "f" * 32)
    g = store.submit("robot-with-a-long-name-" + "x" * 40, 71)
    store.activate(g.robot_id)
    for node in range(1, 72):  # every node of the default map, each with its residual
        store.update_feedback(g.goal_id, path=range(72), current_node=node, next_node=node + 1,
                              nodes_remaining=71 - node, distance_remaining_m=123.456,
                              eta_s=987.654, residual=Residual(node, 1.23456, -2.3456, 0.1234))
    g = store.fail(g.goal_id, GoalErrorCode.INTERNAL, "m" * 2000)
    page = GoalStatusList(goals=(goal_to_wire(g),) * GOAL_PAGE_MAX, total=10_000,
                          next_cursor="9" * 18)
    assert len(encode(page)) < MAX_PAYLOAD_BYTES
