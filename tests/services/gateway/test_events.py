"""The event stream: the hub's numbering, replay and per-client queues, then
``GET /api/v1/events`` over a real socket (uvicorn in a thread, InProcessBackend)."""

from __future__ import annotations

import asyncio
import itertools
import json
import socket
import threading

import httpx
import pytest

from services.common.goals.model import Residual
from services.common.goals.store import GoalStore
from services.gateway.backend import MapInfo
from services.gateway.console import ConsoleSettings
from services.gateway.events import ClientTooSlow, EventHub, parse_event_id
from services.gateway.main import create_app
from shared.method.geometry import Pose2D
from tests.services.gateway.test_gateway import AS_OPERATOR, OPERATOR_TOKEN, TOKENS, VIEWER_TOKEN
from tests.support.gateway_server import WAIT_S, serving, sse_events
from tests.support.in_process_backend import InProcessBackend, RobotSnapshot
from tests.support.wait import wait_until

EVENTS = "/api/v1/events"
MAP = MapInfo.build(nodes=[(0, 0.0, 0.0), (1, 2.0, 0.0), (2, 2.0, 3.5)], edges=[(0, 1), (1, 2)])


# -- the hub -------------------------------------------------------------------------------------


def drain(loop: asyncio.AbstractEventLoop, sub, timeout_s: float = 0.05):
    return loop.run_until_complete(sub.next_batch(timeout_s))


def test_hub_numbers_events_and_replays_what_a_client_missed() -> None:
    loop = asyncio.new_event_loop()
    try:
        hub = EventHub(buffer_size=10, first_id=100)
        first = [hub.publish("goal", f'{{"n": {k}}}') for k in range(5)]
        assert [e.id for e in first] == [100, 101, 102, 103, 104]
        sub = hub.subscribe(loop, last_event_id=102)
        assert sub.resync is None
        assert [e.id for e in drain(loop, sub)] == [103, 104]
        hub.publish("robot", "{}")
        assert [e.id for e in drain(loop, sub)] == [105]
        assert drain(loop, sub) == []  # nothing new: a heartbeat's turn
        # a client that has everything gets nothing again
        assert drain(loop, hub.subscribe(loop, last_event_id=105)) == []
    finally:
        loop.close()


def test_hub_queues_events_in_id_order_when_producers_race() -> None:
    # The bus's goal callback and the robot poller publish from two threads: a producer
    # still fanning out event n while another numbers n + 1 must not get n + 1 queued first.
    loop = asyncio.new_event_loop()
    try:
        hub = EventHub(first_id=1)
        sub = hub.subscribe(loop)
        push, racer = sub._push, []

        def push_slowly(event) -> None:
            if not racer:
                racer.append(threading.Thread(target=hub.publish, args=("robot", "{}")))
                racer[0].start()
                racer[0].join(timeout=0.5)  # it cannot queue before we do
            push(event)

        sub._push = push_slowly
        hub.publish("goal", "{}")
        racer[0].join(timeout=5)
        assert not racer[0].is_alive()
        assert [e.id for e in drain(loop, sub)] == [1, 2]
    finally:
        loop.close()


@pytest.mark.parametrize("last_id, reason", [(50, "older"), (93, "older"), (9999, "not from")])
def test_hub_says_resync_when_it_cannot_replay(last_id: int, reason: str) -> None:
    loop = asyncio.new_event_loop()
    try:
        hub = EventHub(buffer_size=5, first_id=90)
        for k in range(10):  # ids 90..99, the buffer holds 95..99
            hub.publish("goal", str(k))
        sub = hub.subscribe(loop, last_event_id=last_id)
        assert sub.resync is not None and sub.resync.kind == "resync"
        assert reason in json.loads(sub.resync.data)["reason"]
        assert drain(loop, sub) == []  # nothing replayed: the client fetches the state
        ok = hub.subscribe(loop, last_event_id=94)  # exactly the buffer's start: no loss
        assert ok.resync is None and [e.id for e in drain(loop, ok)] == [95, 96, 97, 98, 99]
    finally:
        loop.close()


def test_hub_cuts_off_a_client_that_falls_behind_and_never_blocks() -> None:
    loop = asyncio.new_event_loop()
    try:
        hub = EventHub(buffer_size=100, client_queue_size=8, first_id=1)
        slow, fast = hub.subscribe(loop), hub.subscribe(loop)
        got = []
        for k in range(20):
            hub.publish("goal", str(k))
            got += drain(loop, fast, 0.0)
        assert [e.id for e in got] == list(range(1, 21))
        assert hub.dropped_clients == 1 and hub.subscribers() == 1
        with pytest.raises(ClientTooSlow):
            drain(loop, slow)
        # it comes back with its last id and is served from the buffer, losing nothing
        back = hub.subscribe(loop, last_event_id=0)
        assert [e.id for e in drain(loop, back)] == list(range(1, 21))
    finally:
        loop.close()


@pytest.mark.parametrize("raw, want", [("17", 17), (" 17 ", 17), ("", None), ("x1", None),
                                       ("-3", None), ("1" * 20, None), ("١٢", None)])
def test_parse_event_id(raw: str, want: int | None) -> None:
    assert parse_event_id(raw) == want


# -- the stream over HTTP ------------------------------------------------------------------------


class Rig:
    def __init__(self, **console) -> None:
        ids = (f"goal{i}" for i in itertools.count())
        self.store = GoalStore(id_factory=ids.__next__)
        self.poses = {"r1": RobotSnapshot(Pose2D(0.0, 0.0, 0.0), 0)}
        robots = {"r1": lambda: self.poses["r1"]}
        self.backend = InProcessBackend(self.store, MAP, robots)
        self.app = create_app(self.backend, TOKENS, console=ConsoleSettings(**console))

    @property
    def hub(self) -> EventHub:
        return self.app.state.console.hub


def collect(response: httpx.Response, until, kinds=("goal",), comments=None, limit=10_000):
    out = []
    for ev in sse_events(response, comments):
        if ev.event in kinds:
            out.append(ev)
            if until(ev) or len(out) >= limit:
                return out
    raise AssertionError("the stream ended")


def test_a_goals_whole_life_arrives_in_order() -> None:
    rig = Rig(robot_period_s=0.05)
    with serving(rig.app) as url, httpx.Client(base_url=url, timeout=WAIT_S, headers=AS_OPERATOR) as http, \
            http.stream("GET", EVENTS) as stream:
        assert stream.status_code == 200
        assert stream.headers["content-type"].startswith("text/event-stream")
        goal = http.post("/api/v1/goals", json={"robot_id": "r1", "target_node": 2}).json()
        gid = goal["goal_id"]
        rig.store.activate("r1")
        rig.store.update_feedback(gid, path=[0, 1, 2], current_node=0, next_node=1,
                                  nodes_remaining=2)
        rig.store.update_feedback(gid, current_node=1, next_node=2, nodes_remaining=1,
                                  residual=Residual(1, 1.0, -2.0, 0.1))
        rig.store.update_feedback(gid, current_node=2, next_node=None, nodes_remaining=0,
                                  residual=Residual(2, 0.5, 0.5, -0.1))
        rig.store.succeed(gid)
        events = collect(stream, lambda e: e.json()["state"] == "succeeded",
                         kinds=("goal", "robot"))
        rest = http.get(f"/api/v1/goals/{gid}").json()
    goals = [e.json() for e in events if e.event == "goal"]
    assert [g["state"] for g in goals] == ["queued", "active", "active", "active", "active",
                                          "succeeded"]
    assert [g["revision"] for g in goals] == sorted({g["revision"] for g in goals})
    assert [g["nodes_remaining"] for g in goals[2:5]] == [2, 1, 0]
    assert [r["node"] for r in goals[-1]["residuals"]] == [1, 2]
    assert goals[-1] == rest  # the event is the REST body
    ids = [int(e.id) for e in events]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    robots = [e.json() for e in events if e.event == "robot"]
    assert robots and robots[0]["robot_id"] == "r1" and set(robots[0]) == {
        "robot_id", "state", "current_node", "pose", "localisation"}


def test_last_event_id_resumes_without_loss() -> None:
    rig = Rig()
    with serving(rig.app) as url, httpx.Client(base_url=url, timeout=WAIT_S, headers=AS_OPERATOR) as http:
        every = ("goal", "robot")
        with http.stream("GET", EVENTS) as stream:
            rig.store.submit("r1", 1)
            first = collect(stream, lambda e: e.event == "goal", kinds=every)
        last = first[-1].id
        missed = [rig.store.submit("r1", 2).goal_id for _ in range(5)]  # while away
        with http.stream("GET", EVENTS, headers={"Last-Event-ID": last}) as stream:
            rig.store.submit("r1", 0)  # and one after coming back
            again = collect(stream, lambda e: e.event == "goal" and e.json()["target_node"] == 0,
                            kinds=every)
        with http.stream("GET", EVENTS, headers={"Last-Event-ID": "12"}) as stream:
            resync = collect(stream, lambda e: True, kinds=("resync",))
        # a new EventSource cannot set headers: the query parameter does the same
        with http.stream("GET", EVENTS, params={"last_event_id": first[-1].id}) as stream:
            by_query = collect(stream, lambda e: False, kinds=("goal",), limit=5)
    assert [e.json()["goal_id"] for e in again if e.event == "goal"][:5] == missed
    ids = [int(first[-1].id)] + [int(e.id) for e in again]
    assert ids == list(range(ids[0], ids[0] + len(ids)))  # consecutive: nothing lost
    assert json.loads(resync[0].data)["last_event_id"] == 12
    assert [e.json()["goal_id"] for e in by_query] == missed


def test_heartbeat_comment_when_idle() -> None:
    rig = Rig(heartbeat_s=0.1)
    comments: list[str] = []
    with serving(rig.app) as url, httpx.Client(base_url=url, timeout=WAIT_S, headers=AS_OPERATOR) as http, \
            http.stream("GET", EVENTS) as stream:
        for line in stream.iter_lines():
            if line.startswith(":"):
                comments.append(line)
            if comments.count(": heartbeat") >= 2:
                break
    assert comments[0].startswith(": connected")


def test_robot_events_every_period_while_navigating() -> None:
    rig = Rig()
    live = rig.app.state.console.live
    hub = rig.hub
    assert live.poll_once() == 1  # the first look at a robot
    assert live.poll_once() == 0  # idle and still: nothing to say
    rig.store.submit("r1", 2)
    rig.store.activate("r1")
    before = hub.last_id
    assert [live.poll_once() for _ in range(3)] == [1, 1, 1]  # navigating: every period
    assert hub.last_id == before + 3
    rig.store.cancel(rig.store.goals()[0].goal_id)
    assert live.poll_once() == 1  # back to idle: once
    rig.poses["r1"] = RobotSnapshot(Pose2D(0.1, 0.0, 0.0), 0)
    assert live.poll_once() == 1  # moved
    assert live.poll_once() == 0


def test_a_slow_client_does_not_slow_the_gateway() -> None:
    """A client that never reads is cut off once its queue is full; publishing never waits
    on it and REST answers meanwhile; a reading client gets every event in order (a burst
    faster than it reads cuts it off too: it comes back with Last-Event-ID, as a browser
    does, and loses nothing)."""
    rig = Rig(client_queue_size=64, buffer_size=4096)
    n_events, blob = 600, "x" * 4000  # ~2.4 MB: more than the socket buffers hold
    with serving(rig.app) as url, \
            httpx.Client(base_url=url, timeout=WAIT_S, headers=AS_OPERATOR) as http:
        slow = socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1])))
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow.sendall(f"GET {EVENTS}?access_token={OPERATOR_TOKEN} HTTP/1.1\r\nHost: x\r\n\r\n"
                     .encode())
        got: list = []
        publisher = threading.Thread(target=lambda: [
            rig.hub.publish("goal", json.dumps({"n": k, "pad": blob})) for k in range(n_events)])
        reconnects, start_id = 0, None
        while not got or got[-1].json()["n"] < n_events - 1:
            last = got[-1].id if got else start_id
            headers = {"Last-Event-ID": str(last)} if last is not None else {}
            with http.stream("GET", EVENTS, headers=headers) as fast:
                if start_id is None:
                    start_id = rig.hub.last_id
                    wait_until(lambda: rig.hub.subscribers() >= 2, WAIT_S, interval_s=0.01,
                               message=lambda: f"{rig.hub.subscribers()} subscribers")
                    assert rig.hub.subscribers() == 2
                    publisher.start()
                for ev in sse_events(fast):
                    if ev.event == "goal":
                        got.append(ev)
                        if ev.json()["n"] == n_events - 1:
                            break
                else:
                    reconnects += 1
            assert reconnects < 100
        publisher.join(WAIT_S)
        assert not publisher.is_alive()
        assert http.get("/health").status_code == 200
        assert [e.json()["n"] for e in got] == list(range(n_events))
        assert rig.hub.dropped_clients == 1 + reconnects
        # the slow client's stream was ended by the gateway: reading it reaches the end
        slow.settimeout(WAIT_S)
        received = 0
        while chunk := slow.recv(65536):
            received += len(chunk)
        slow.close()
    assert received < n_events * len(blob)  # it never got them all


def test_the_stream_takes_its_token_from_the_header_or_the_query() -> None:
    """EventSource cannot set headers: ?access_token= serves on the stream (and only there)."""
    rig = Rig()
    with serving(rig.app) as url, httpx.Client(base_url=url, timeout=WAIT_S) as anon:
        assert anon.get(EVENTS).status_code == 401
        assert anon.get(EVENTS, params={"access_token": "wrong"}).status_code == 401
        assert anon.get("/api/v1/goals", params={"access_token": OPERATOR_TOKEN}).status_code \
            == 401  # a token in a URL is for the stream only
        for token in (OPERATOR_TOKEN, VIEWER_TOKEN):
            with anon.stream("GET", EVENTS, params={"access_token": token}) as r:
                assert r.status_code == 200
                assert r.headers["content-type"].startswith("text/event-stream")
