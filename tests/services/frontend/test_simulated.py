"""Sensor mode images (issue #24): the simulated sensor renders pairs and the front end service
makes the captures from them, on a loopback router."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from services import base as base_service
from services import frontend as frontend_service
from services import sensor as sensor_service
from services.common import request, service_rng
from services.common.calibrations import SIM_CALIBRATION_ID, sim_calibration
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import (
    CameraCalibration,
    CaptureRequest,
    StereoView,
    TruthPose,
)
from shared.bus.session import Router
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.method.stereo import scene_lines, stereo_edges
from shared.sim.perturbation import profile, true_rig
from shared.sim.stereo_images import render_stereo_pair
from tests.services.frontend.test_frontend import capture
from tests.support.service_harness import running, settings_for

START = Pose2D(0.9, 7.75, -0.06)  # in world 0's corridor, facing along it


@pytest.fixture(scope="module")
def module_session(router: Router) -> Iterator[zenoh.Session]:
    from shared.bus.session import open_session

    with open_session(router.client_settings()) as s:
        yield s


@pytest.fixture(scope="module")
def simulated(router: Router, module_session: zenoh.Session, world0) -> Iterator[dict]:
    """A base, a sensor in mode images and a front end rendering from it."""
    s = module_session
    sensor_settings = settings_for(router, "sensor", sensor="images", profile="paper")
    with running(s, base_service.run, settings_for(router, "base", start_pose=START)), \
            running(s, sensor_service.run, sensor_settings, world=world0), \
            running(s, frontend_service.run, settings_for(router, "frontend")):
        yield {"sensor_settings": sensor_settings}


def test_an_images_capture_is_the_front_end_on_the_rendered_pair(
        module_session, simulated, world0) -> None:
    session = module_session
    truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
    reply = capture(session, pan_rad=0.5236, want_model=True)
    # the oracle: the pair the sensor renders (its own rng, first draw) through the front end
    rig = true_rig(StereoRig(), profile("paper"))
    rng = service_rng(simulated["sensor_settings"], "sensor")
    pose = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)
    left, right = render_stereo_pair(world0, rig, pose, 0.5236, rng)
    edges = stereo_edges(left, right, sim_calibration())
    scene = reply.scene
    assert (scene.robot_id, scene.pan_rad, scene.stamp_s) == ("robot-1", 0.5236, truth.stamp_s)
    assert len(scene.lines_px) > 30  # an indoor view has edges
    np.testing.assert_allclose(scene.lines_px, edges.lines_px, atol=1e-3)
    assert reply.model is not None and reply.model.pan_rad == 0.5236
    np.testing.assert_allclose(reply.model.segments_cam_m,
                               edges.segments_cam_m[edges.lifted], atol=1e-5)
    assert len(reply.model.segments_cam_m) > 10
    # the scene alone (a control step) is the left image's segments, no disparity needed
    again = capture(session)
    left2, _ = render_stereo_pair(world0, rig, pose, 0.0, rng)
    np.testing.assert_allclose(again.scene.lines_px, scene_lines(left2), atol=1e-3)
    # and the console's view is that capture's left image and segments
    view = request(session, keys.robot_stereo_view("robot-1"), None, StereoView)
    np.testing.assert_array_equal(view.left, left2)
    np.testing.assert_allclose(view.lines_px, again.scene.lines_px)


def test_the_simulated_sensor_serves_the_nominal_rig_and_no_scenes(module_session,
                                                                   simulated) -> None:
    calib = request(module_session, keys.camera_calibration(SIM_CALIBRATION_ID), None,
                    CameraCalibration)
    nominal = StereoRig()
    assert (calib.focal_px, calib.baseline_m, calib.width_px) == (
        nominal.fx_px, nominal.baseline_m, nominal.width_px)
    # in mode images the captures are the front end's alone: one answer, not two
    replies = list(module_session.get(keys.robot_capture("robot-1"),
                                      payload=encode(CaptureRequest(robot_id="robot-1",
                                                                    pan_rad=0.0)),
                                      timeout=20.0))
    assert len(replies) == 1


