"""The goal state machine of the controller's GoalStore (in memory and on disk): every
transition, the per-robot FIFO, listeners, waiting, round trip."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator

import pytest

from services.common.goals.model import (
    Goal,
    GoalErrorCode,
    GoalFinalError,
    GoalNotFound,
    GoalState,
    InvalidTransition,
    Residual,
    RobotBusy,
)
from services.common.goals.store import GoalStore, open_store


class FakeClock:
    def __init__(self, t0: float = 1000.0) -> None:
        self.t = t0

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


@pytest.fixture(params=["memory", "file"])
def store(request, tmp_path) -> Iterator[GoalStore]:
    ids = (f"g{i}" for i in itertools.count())
    where = ":memory:" if request.param == "memory" else tmp_path / "goals.sqlite3"
    s = (GoalStore(where, clock=FakeClock(), id_factory=lambda: next(ids))
         if request.param == "memory" else
         open_store(where, clock=FakeClock(), id_factory=lambda: next(ids)))
    yield s
    s.close()


def test_submit_queues_with_clock_and_ids(store: GoalStore) -> None:
    g = store.submit("r1", 5)
    assert (g.goal_id, g.robot_id, g.target_node, g.state) == ("g0", "r1", 5, GoalState.QUEUED)
    assert g.created_at == g.updated_at == 1001.0
    assert g.revision == 0 and g.error is None and g.path == ()
    assert store.get("g0") == g and store.find("g0") == g


def test_default_ids_are_unique_hex() -> None:
    s = GoalStore()
    ids = {s.submit("r", 0).goal_id for _ in range(50)}
    assert len(ids) == 50
    assert all(len(i) == 32 and int(i, 16) >= 0 for i in ids)


@pytest.mark.parametrize("robot_id, node", [("", 1), (3, 1), ("r", -1), ("r", 1.0), ("r", True)])
def test_submit_rejects_bad_arguments(store: GoalStore, robot_id, node) -> None:
    with pytest.raises(ValueError):
        store.submit(robot_id, node)
    assert store.goals() == []


def test_one_active_per_robot_fifo_queue(store: GoalStore) -> None:
    a, b, c = (store.submit("r1", n) for n in (1, 2, 3))
    other = store.submit("r2", 9)
    assert store.next_for("r1") == a
    assert [g.goal_id for g in store.queue("r1")] == ["g0", "g1", "g2"]

    first = store.activate("r1")
    assert first is not None and first.goal_id == a.goal_id and first.state == GoalState.ACTIVE
    assert first.revision == 1 and first.updated_at > a.updated_at
    assert store.active("r1") == first
    with pytest.raises(RobotBusy):
        store.activate("r1")
    # another robot is independent
    assert store.activate("r2").goal_id == other.goal_id

    store.succeed(a.goal_id)
    assert store.active("r1") is None
    assert store.activate("r1").goal_id == b.goal_id
    assert [g.goal_id for g in store.queue("r1")] == [c.goal_id]
    store.fail(b.goal_id, GoalErrorCode.UNREACHABLE, "no path")
    assert store.activate("r1").goal_id == c.goal_id
    store.cancel(c.goal_id)
    assert store.activate("r1") is None
    assert store.activate("nobody") is None


def test_cancel_queued_removes_it_from_queue(store: GoalStore) -> None:
    a, b, c = (store.submit("r1", n) for n in (1, 2, 3))
    canceled = store.cancel(b.goal_id, reason="user changed mind")
    assert canceled.state == GoalState.CANCELED
    assert canceled.error is not None and canceled.error.code == GoalErrorCode.CANCELED
    assert canceled.error.message == "user changed mind"
    assert [g.goal_id for g in store.queue("r1")] == [a.goal_id, c.goal_id]


def test_cancel_active_frees_robot_without_starting_next(store: GoalStore) -> None:
    a = store.submit("r1", 1)
    b = store.submit("r1", 2)
    store.activate("r1")
    store.cancel(a.goal_id)
    assert store.active("r1") is None
    assert store.get(b.goal_id).state == GoalState.QUEUED  # the controller pulls it
    with pytest.raises(GoalFinalError):
        store.update_feedback(a.goal_id, current_node=3)
    with pytest.raises(GoalFinalError):
        store.succeed(a.goal_id)


@pytest.mark.parametrize("final", ["succeed", "fail", "cancel"])
@pytest.mark.parametrize("action", ["succeed", "fail", "cancel", "update_feedback"])
def test_final_goals_reject_every_change(store: GoalStore, final: str, action: str) -> None:
    g = store.submit("r1", 1)
    store.activate("r1")
    finish = {
        "succeed": lambda i: store.succeed(i),
        "fail": lambda i: store.fail(i, "node_not_reached", "lost"),
        "cancel": lambda i: store.cancel(i),
    }
    do = {**finish, "update_feedback": lambda i: store.update_feedback(i, eta_s=1.0)}
    ended = finish[final](g.goal_id)
    with pytest.raises(GoalFinalError) as info:
        do[action](g.goal_id)
    assert info.value.state == ended.state
    assert ended.state.value in str(info.value)
    assert store.get(g.goal_id) == ended  # unchanged


def test_queued_goal_cannot_succeed_or_take_feedback(store: GoalStore) -> None:
    g = store.submit("r1", 1)
    with pytest.raises(InvalidTransition) as info:
        store.succeed(g.goal_id)
    assert not isinstance(info.value, GoalFinalError)
    with pytest.raises(InvalidTransition):
        store.update_feedback(g.goal_id, current_node=0)
    # but it may fail before it starts (e.g. a service is missing)
    failed = store.fail(g.goal_id, "service_missing", "no planner")
    assert failed.error.code == GoalErrorCode.SERVICE_MISSING
    assert store.queue("r1") == []


def test_fail_rejects_unknown_code(store: GoalStore) -> None:
    g = store.submit("r1", 1)
    with pytest.raises(ValueError):
        store.fail(g.goal_id, "bogus", "x")
    assert store.get(g.goal_id).state == GoalState.QUEUED


def test_unknown_goal(store: GoalStore) -> None:
    for call in (
        lambda: store.get("nope"),
        lambda: store.cancel("nope"),
        lambda: store.succeed("nope"),
        lambda: store.fail("nope", "internal", "x"),
        lambda: store.update_feedback("nope", eta_s=1.0),
    ):
        with pytest.raises(GoalNotFound, match="nope"):
            call()
    assert store.find("nope") is None


def test_feedback_updates_only_given_fields_and_appends_residuals(store: GoalStore) -> None:
    g = store.submit("r1", 7)
    store.activate("r1")
    g = store.update_feedback(
        g.goal_id, path=[0, 3, 7], current_node=0, next_node=3, nodes_remaining=2,
        distance_remaining_m=4.5, eta_s=11.0,
    )  # fmt: skip
    assert g.path == (0, 3, 7) and g.next_node == 3 and g.eta_s == 11.0
    r = Residual(node=3, dx_cm=6.0, dy_cm=-3.0, dtheta_deg=0.3)
    g = store.update_feedback(g.goal_id, current_node=3, next_node=7, nodes_remaining=1, residual=r)
    assert g.path == (0, 3, 7) and g.distance_remaining_m == 4.5  # untouched
    assert (g.current_node, g.next_node, g.nodes_remaining) == (3, 7, 1)
    assert g.residuals == (r,)
    g = store.update_feedback(g.goal_id, eta_s=None, residual=Residual(7, 1.0, 2.0, -0.1))
    assert g.eta_s is None and [x.node for x in g.residuals] == [3, 7]
    assert g.revision == 4
    done = store.succeed(g.goal_id)
    assert done.residuals == g.residuals and done.error is None


def test_goals_filters_and_order(store: GoalStore) -> None:
    a = store.submit("r1", 1)
    b = store.submit("r2", 2)
    c = store.submit("r1", 3)
    store.activate("r1")
    store.cancel(c.goal_id)
    ids = lambda gs: [g.goal_id for g in gs]  # noqa: E731
    assert ids(store.goals()) == [a.goal_id, b.goal_id, c.goal_id]
    assert ids(store.goals(robot_id="r1")) == [a.goal_id, c.goal_id]
    assert ids(store.goals(state="active")) == [a.goal_id]
    assert ids(store.goals(state=GoalState.QUEUED)) == [b.goal_id]
    assert ids(store.goals(state="canceled", robot_id="r2")) == []
    with pytest.raises(ValueError):
        store.goals(state="bogus")


def test_listeners_see_every_change_and_can_unsubscribe(store: GoalStore) -> None:
    seen: list[tuple[str, GoalState, int]] = []
    unsubscribe = store.subscribe(lambda g: seen.append((g.goal_id, g.state, g.revision)))
    store.subscribe(lambda g: 1 / 0)  # a broken listener neither stops others nor the change
    g = store.submit("r1", 1)
    store.activate("r1")
    store.update_feedback(g.goal_id, eta_s=3.0)
    store.cancel(g.goal_id)
    assert seen == [
        ("g0", GoalState.QUEUED, 0),
        ("g0", GoalState.ACTIVE, 1),
        ("g0", GoalState.ACTIVE, 2),
        ("g0", GoalState.CANCELED, 3),
    ]
    unsubscribe()
    store.submit("r1", 2)
    assert len(seen) == 4


def test_wait_for_work_times_out_then_wakes_on_submit(store: GoalStore) -> None:
    assert store.wait_for_work("r1", timeout=0.01) is None
    got: list[Goal | None] = []
    waiter = threading.Thread(target=lambda: got.append(store.wait_for_work("r1", timeout=10)))
    waiter.start()
    g = store.submit("r1", 4)
    waiter.join(timeout=10)
    assert not waiter.is_alive()
    assert got[0] is not None and got[0].goal_id == g.goal_id
    assert got[0].state == GoalState.ACTIVE
    # with an active goal it returns that goal at once
    assert store.wait_for_work("r1", timeout=0).goal_id == g.goal_id


def test_controller_notices_cancel_of_active_goal(store: GoalStore) -> None:
    g = store.submit("r1", 4)
    store.activate("r1")
    got: list[Goal] = []
    waiter = threading.Thread(target=lambda: got.append(store.wait_until_final(g.goal_id, 10)))
    waiter.start()
    store.update_feedback(g.goal_id, eta_s=2.0)  # not final: keeps waiting
    store.cancel(g.goal_id)
    waiter.join(timeout=10)
    assert got and got[0].state == GoalState.CANCELED
    # wait_for_change returns the newest revision, and does not block when already newer
    assert store.wait_for_change(g.goal_id, revision=0, timeout=0).revision == 3
    assert store.wait_for_change(g.goal_id, revision=3, timeout=0.01).revision == 3


def test_concurrent_submits_keep_fifo_consistent() -> None:
    s = GoalStore()
    threads = [
        threading.Thread(target=lambda: [s.submit("r", n) for n in range(50)]) for _ in range(4)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    queued = s.queue("r")
    assert len(queued) == 200 and len({g.goal_id for g in queued}) == 200
    assert [g.goal_id for g in queued] == [g.goal_id for g in s.goals()]


def test_to_dict_from_dict_round_trip(store: GoalStore) -> None:
    g = store.submit("r1", 7)
    store.activate("r1")
    store.update_feedback(
        g.goal_id, path=[0, 7], current_node=0, next_node=7, nodes_remaining=1,
        distance_remaining_m=2.0, eta_s=5.0, residual=Residual(0, 1.5, -2.5, 0.25),
    )  # fmt: skip
    g = store.fail(g.goal_id, GoalErrorCode.NODE_NOT_REACHED, "node 7 not recognised")
    d = g.to_dict()
    assert d["state"] == "failed" and d["path"] == [0, 7]
    assert d["error"] == {"code": "node_not_reached", "message": "node 7 not recognised"}
    assert d["residuals"] == [{"node": 0, "dx_cm": 1.5, "dy_cm": -2.5, "dtheta_deg": 0.25}]
    assert Goal.from_dict(d) == g
    fresh = store.submit("r2", 1)
    assert Goal.from_dict(fresh.to_dict()) == fresh


def test_listeners_hear_changes_in_the_order_they_were_committed() -> None:
    # A listener still busy with revision r while another thread commits r + 1: were the
    # listeners called outside the lock, r + 1 would be heard (and published) before r, and an
    # event stream would end on the older state.
    import threading

    store = GoalStore()
    goal = store.submit("r1", 3)
    store.activate("r1")
    heard: list[int] = []
    other: list[threading.Thread] = []

    def listener(g) -> None:
        if not other:
            t = threading.Thread(target=store.update_feedback, args=(goal.goal_id,),
                                 kwargs={"current_node": 1})
            other.append(t)
            t.start()
            t.join(timeout=0.5)  # with the lock held, it cannot commit until we return
        heard.append(g.revision)

    store.subscribe(listener)
    store.update_feedback(goal.goal_id, current_node=0)
    other[0].join(timeout=5)
    assert not other[0].is_alive()
    assert len(heard) == 2 and heard == sorted(heard)
    assert store.get(goal.goal_id).revision == heard[-1]
