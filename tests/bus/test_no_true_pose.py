"""No true pose travels on the bus (DESIGN §9, issue #23 item 3).

What a robot knows (the map's believed node poses, odometry, compass, scenes, models) is all
the method's messages carry. The simulator's truth has two messages of its own, each served
only on the simulator's keys (``stereonav/sim/...``) and only while a simulator runs: the
robot's true pose (TruthPose, for the sensor's rendering and the residuals) and the map's
true capture poses (CaptureTruths, for the residuals). This test fails if a true or capture
pose is added to any other message, or if the simulator's messages stray off its keys.
"""

from __future__ import annotations

import dataclasses
import re

import shared.bus.map_schemas  # noqa: F401  (registers the map messages)
import shared.bus.schemas  # noqa: F401
from shared.bus import keys
from shared.bus.codec import _REGISTRY

#: the simulator's own messages, and the keys each may travel on
SIMULATOR_MESSAGES = {"truth_pose": keys.SIM_TRUTH_ALL,
                      "capture_truths": keys.SIM_CAPTURE_TRUTH}

#: a field that would carry where something truly is, or where a model was captured
TRUTH_FIELD = re.compile(r"(^|_)(true|truth|capture)_")


def test_no_message_of_the_method_carries_a_true_or_capture_pose():
    offenders = {
        tag: [f.name for f in dataclasses.fields(cls) if TRUTH_FIELD.search(f.name)]
        for tag, cls in _REGISTRY.items() if tag not in SIMULATOR_MESSAGES
    }
    assert not {tag: names for tag, names in offenders.items() if names}
    # the node a planner serves and the model it stores: beliefs and segments only
    node = {f.name for f in dataclasses.fields(_REGISTRY["node_info"])}
    assert {"x_m", "y_m", "theta_rad"} <= node and not any("true" in n for n in node)


def test_the_simulators_messages_exist_and_stay_on_its_keys():
    assert set(SIMULATOR_MESSAGES) <= set(_REGISTRY)
    for key in SIMULATOR_MESSAGES.values():
        assert key.startswith(f"{keys.ROOT}/sim/")
    # nobody but the simulated base serves the truth, and the sensor and controller (the
    # residuals) ask it; the planner, which serves the map, never does
    from shared.bus.acl import ROLES

    for role, grants in ROLES.items():
        serves = " ".join(grants.serves)
        if role != "base":
            assert keys.SIM_CAPTURE_TRUTH not in serves, role
            assert "/sim/" not in serves, role
