"""The realtime controller's sensor port asks for the next capture while this one is used."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from services.common import QueryServer
from services.controller.adapters import BusSensor
from shared.bus import keys
from shared.bus.schemas import CaptureReply, CaptureRequest, Scene
from shared.bus.session import open_session, start_router

ROBOT = "robot-1"


class CountingSensor:
    """A capture queryable whose k-th scene holds k in every coordinate."""

    def __init__(self, session: zenoh.Session) -> None:
        self.asked = itertools.count(1)
        self.n = 0
        self.stop = threading.Event()
        self.server = QueryServer(session)
        self.server.add(keys.robot_capture(ROBOT), CaptureRequest, self.on_capture)
        self.thread = threading.Thread(target=self.server.serve, args=(self.stop,), daemon=True)
        self.thread.start()

    def on_capture(self, req: CaptureRequest, key: str) -> CaptureReply:
        self.n = next(self.asked)
        lines = np.full((3, 4), float(self.n), np.float32)
        return CaptureReply(scene=Scene(robot_id=ROBOT, stamp_s=0.0, pan_rad=0.0, lines_px=lines))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.server.close()


@pytest.fixture
def session() -> Iterator[zenoh.Session]:
    with start_router() as router, open_session(router.client_settings()) as s:
        yield s


def test_a_fresh_prefetch_is_the_next_capture(session: zenoh.Session) -> None:
    sensor_service = CountingSensor(session)
    try:
        sensor = BusSensor(session, ROBOT, prefetch_max_age_s=30.0)
        got = [int(sensor.capture()[0, 0]) for _ in range(4)]
    finally:
        sensor.close()
        sensor_service.close()
    assert got == [1, 2, 3, 4]  # each one asked for when the previous one was returned
    assert (sensor.prefetched, sensor.stale) == (3, 0)


def test_a_stale_prefetch_is_dropped_for_a_fresh_capture(session: zenoh.Session) -> None:
    sensor_service = CountingSensor(session)
    try:
        sensor = BusSensor(session, ROBOT, prefetch_max_age_s=0.0)  # every prefetch is old
        got = [int(sensor.capture()[0, 0]) for _ in range(3)]
    finally:
        sensor.close()
        sensor_service.close()
    assert got == [1, 3, 5]  # the prefetched 2 and 4 were too old
    assert (sensor.prefetched, sensor.stale) == (0, 2)


def test_without_prefetch_each_capture_is_taken_when_asked(session: zenoh.Session) -> None:
    sensor_service = CountingSensor(session)
    try:
        sensor = BusSensor(session, ROBOT)
        got = [int(sensor.capture()[0, 0]) for _ in range(3)]
        assert sensor_service.n == 3
    finally:
        sensor.close()
        sensor_service.close()
    assert got == [1, 2, 3] and sensor.prefetched == 0


def test_a_prefetch_is_dropped_once_the_robot_moved_on_by_other_commands(
        session: zenoh.Session) -> None:
    """After a visual step's one command the prefetch is used; after a turn (several
    commands) it is dropped, however young."""
    sensor_service = CountingSensor(session)
    sent = [0]
    try:
        sensor = BusSensor(session, ROBOT, prefetch_max_age_s=30.0, commands_sent=lambda: sent[0])
        first = int(sensor.capture()[0, 0])  # 1; asks for 2
        sent[0] += 1  # the step's command
        second = int(sensor.capture()[0, 0])  # 2, prefetched; asks for 3
        sent[0] += 5  # a turn: five commands
        third = int(sensor.capture()[0, 0])  # 3 dropped: a fresh 4
    finally:
        sensor.close()
        sensor_service.close()
    assert (first, second, third) == (1, 2, 4)
    assert (sensor.prefetched, sensor.stale) == (1, 1)
