"""Sensor mode images through the real services (issue #24): the controller's captures and a
hop driven from rendered pixels."""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from services import controller
from services.common import request
from services.controller import ControllerParams
from services.controller.adapters import BusSensor
from shared.bus import keys
from shared.bus.schemas import GoalRequest, GoalStatus, StereoView
from tests.support.scripted_system import ROBOT, StatusLog, real_services
from tests.support.service_harness import running, settings_for


def test_the_controller_s_sensor_port_gets_front_end_scenes_and_models(corridor_map: Path,
                                                                         world0) -> None:
    with real_services(corridor_map, world0, "none", sensor_mode="images") as (_, client):
        head = BusSensor(client, ROBOT)
        scene = head.capture()
        # the front end made it: its view of that capture holds the same segments
        view = request(client, keys.robot_stereo_view(ROBOT), None, StereoView)
        model = head.capture_model(0.5236)
    assert scene.dtype == np.float32 and scene.shape[1] == 4 and len(scene) > 30
    np.testing.assert_array_equal(view.lines_px, scene)
    assert view.left.shape == (480, 640) and not view.lifted.any()  # a scene: no stereo
    assert model.shape[1:] == (2, 3) and len(model) > 10
    assert np.all((model[..., 2] > 0.3) & (model[..., 2] < 24.0))  # lifted, in front


@pytest.mark.slow
def test_a_hop_driven_from_rendered_pixels(corridor_map: Path, world0) -> None:
    with ExitStack() as stack:
        router, client = stack.enter_context(real_services(corridor_map, world0, "none",
                                                           sensor_mode="images"))
        stack.enter_context(running(client, controller.run, settings_for(router, "controller"),
                                    params=replace(ControllerParams(), job_timeout_s=30.0)))
        status = StatusLog(client)
        goal = request(client, keys.CONTROLLER_GOAL_SUBMIT,
                       GoalRequest(robot_id=ROBOT, target_node=1), GoalStatus)
        final = status.wait(goal.goal_id, "succeeded", timeout_s=400.0)
        status.sub.undeclare()
    assert final.path_nodes == (0, 1)
    (r,) = final.residuals
    print(f"images hop residual: {r.dx_cm:.2f} cm, {r.dy_cm:.2f} cm, {r.dtheta_deg:.2f} deg")
    assert abs(r.dx_cm) < 15 and abs(r.dy_cm) < 15 and abs(r.dtheta_deg) < 2.0
