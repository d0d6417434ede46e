"""Service telemetry: duration histograms, step timing, the report a service publishes."""

from __future__ import annotations

import itertools

from services.common import MessageCounters
from services.common.telemetry import DurationHistogram, message_counts, timed_steps
from shared.method.navigation import MissionEvents


def test_histogram_buckets_are_inclusive_upper_bounds() -> None:
    h = DurationHistogram("control_step", (0.1, 1.0))
    for d in (0.05, 0.1, 0.5, 1.0, 7.0, -1.0):  # a negative duration counts as 0
        h.observe(d)
    snap = h.snapshot()
    assert snap.bucket_counts == (3, 2, 1)  # (<=0.1: 0.05, 0.1, 0), (<=1: 0.5, 1.0), (7.0)
    assert snap.sum_s == 0.05 + 0.1 + 0.5 + 1.0 + 7.0
    assert snap.upper_bounds_s == (0.1, 1.0) and snap.name == "control_step"


def test_timed_steps_times_each_step_and_not_the_turns() -> None:
    ticks = iter([10.0, 10.4, 11.0, 11.5, 20.0, 20.2])
    seen: list[tuple] = []
    events = MissionEvents(on_step=lambda node, step: seen.append(("step", node)),
                           on_node_reached=lambda a: seen.append(("reached", a)))
    h = DurationHistogram("control_step", (0.25, 0.5, 1.0))
    timed = timed_steps(events, h, clock=lambda: next(ticks))
    timed.on_node_start(1, 0)  # t=10
    timed.on_step(1, None)  # 0.4
    timed.on_step(1, None)  # 0.6
    timed.on_step(1, None)  # 0.5
    timed.on_node_reached("approach")  # the turn and the hop to the next node are not steps
    timed.on_node_start(2, 3)  # t=20
    timed.on_step(2, None)  # 0.2
    snap = h.snapshot()
    assert snap.bucket_counts == (1, 2, 1, 0)
    assert abs(snap.sum_s - 1.7) < 1e-9
    assert seen == [("step", 1)] * 3 + [("reached", "approach"), ("step", 2)]


def test_message_counts_sum_every_key() -> None:
    c = MessageCounters()
    for key, bad in itertools.product(("a", "b"), (False, True, False)):
        c.count(key, rejected=bad)
    assert message_counts(c)() == (6, 2)
