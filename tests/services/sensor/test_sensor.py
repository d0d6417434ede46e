"""The sensor service with a real base on a loopback router: captures at the true pose."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from services import base as base_service
from services import sensor as sensor_service
from services.common import ServiceError, request, service_rng
from shared.bus import keys
from shared.bus.codec import decode
from shared.bus.schemas import (
    CaptureReply,
    CaptureRequest,
    ErrorCode,
    ErrorReply,
    Odometry,
    TruthPose,
    VelocityCommand,
)
from shared.bus.session import Router, open_session, start_router
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.sim.perturbation import profile, true_rig
from shared.sim.stereo_head import capture_model, capture_scene
from tests.support.service_harness import GARBAGE, running, settings_for

# a pose in the corridor of world 0 (node 0 of the exploration path), facing along it
START = Pose2D(0.9, 7.75, -0.06)


@pytest.fixture(scope="module")
def session(router: Router) -> Iterator[zenoh.Session]:
    with open_session(router.client_settings()) as s:
        yield s


@pytest.fixture(scope="module")
def base(router: Router, session: zenoh.Session) -> Iterator[None]:
    with running(session, base_service.run, settings_for(router, "base", start_pose=START)):
        yield


def capture(session: zenoh.Session, pan_rad: float = 0.0, want_model: bool = False,
            robot_id: str = "robot-1") -> CaptureReply:
    return request(session, keys.robot_capture("robot-1"),
                   CaptureRequest(robot_id=robot_id, pan_rad=pan_rad, want_model=want_model),
                   CaptureReply, timeout_s=10.0)


@pytest.mark.parametrize("prof", ["none", "paper"])
def test_capture_equals_a_direct_capture_at_the_true_pose(
    router: Router, session: zenoh.Session, base: None, world0, prof: str
) -> None:
    settings = settings_for(router, "sensor", profile=prof)
    # move the robot first: the sensor must render where the base says it is now
    request(session, keys.robot_cmd("robot-1"),
            VelocityCommand(vx_mps=0.3, vy_mps=0.0, omega_radps=0.2, stamp_s=0.0, seq=1),
            Odometry)
    truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
    pose = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)
    with running(session, sensor_service.run, settings, world=world0):
        reply = capture(session, pan_rad=0.5236)
    # the oracle: the same call, with the rng the sensor seeds for itself
    p = profile(prof)
    rig = true_rig(StereoRig(), p)
    expected = capture_scene(world0, rig, pose, p, service_rng(settings, "sensor"),
                             pan_rad=0.5236)
    scene = reply.scene
    assert reply.model is None
    assert (scene.robot_id, scene.pan_rad, scene.stamp_s) == ("robot-1", 0.5236, truth.stamp_s)
    assert scene.lines_px.dtype == np.float32 and scene.lines_px.shape == expected.shape
    assert len(expected) > 50  # a plausible indoor view
    np.testing.assert_allclose(scene.lines_px, expected, atol=1e-3)
    assert np.all((scene.lines_px[:, 0::2] > -50) & (scene.lines_px[:, 0::2] < 690))


def test_capture_with_model_and_a_wrong_robot(router: Router, session: zenoh.Session,
                                              base: None, world0) -> None:
    settings = settings_for(router, "sensor", profile="paper")
    truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
    pose = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)
    with running(session, sensor_service.run, settings, world=world0):
        reply = capture(session, pan_rad=0.0, want_model=True)
        with pytest.raises(ServiceError) as e:
            capture(session, robot_id="robot-2")
        assert e.value.code == ErrorCode.NOT_FOUND
    rng = service_rng(settings, "sensor")
    p = profile("paper")
    rig = true_rig(StereoRig(), p)
    capture_scene(world0, rig, pose, p, rng)
    expected = capture_model(world0, rig, StereoRig(), pose, 0.0, p, rng)
    m = reply.model
    assert m is not None and m.segments_cam_m.dtype == np.float32
    np.testing.assert_allclose(m.segments_cam_m, expected.segments_cam_m, atol=1e-5)
    assert np.all(m.segments_cam_m[..., 2] > 0.3)  # in front of the camera


def test_the_controllers_bus_sensor_is_a_stereo_head_over_the_service(
        router: Router, session: zenoh.Session, base: None, world0) -> None:
    """`BusSensor.capture_model` (how the controller teaches a map) is the service's model."""
    from services.controller.adapters import BusSensor

    settings = settings_for(router, "sensor", profile="paper")
    truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
    pose = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)
    with running(session, sensor_service.run, settings, world=world0):
        model = BusSensor(session, "robot-1").capture_model(0.5236)
    rng = service_rng(settings, "sensor")
    p = profile("paper")
    rig = true_rig(StereoRig(), p)
    capture_scene(world0, rig, pose, p, rng, pan_rad=0.5236)  # the scene it draws first
    expected = capture_model(world0, rig, StereoRig(), pose, 0.5236, p, rng)
    assert model.dtype == np.float32 and len(model) > 50
    np.testing.assert_allclose(model, expected.segments_cam_m, atol=1e-5)


def test_without_a_base_the_capture_is_unavailable(world0) -> None:
    with (
        start_router() as r,
        open_session(r.client_settings()) as s,
        running(s, sensor_service.run, settings_for(r, "sensor"), world=world0),
        pytest.raises(ServiceError) as e,
    ):
        capture(s)
    assert e.value.code == ErrorCode.UNAVAILABLE and "robot-1" in e.value.message


def test_garbage_is_rejected_and_the_sensor_still_answers(
    router: Router, session: zenoh.Session, base: None, world0
) -> None:
    settings = settings_for(router, "sensor", profile="none")
    key = keys.robot_capture("robot-1")
    with running(session, sensor_service.run, settings, world=world0):
        for junk in (*GARBAGE, b""):
            replies = list(session.get(key, payload=junk, timeout=5.0))
            assert len(replies) == 1 and replies[0].err is not None
            err = decode(replies[0].err.payload.to_bytes(), expected=ErrorReply)
            assert err.code == ErrorCode.BAD_REQUEST
        assert len(capture(session).scene.lines_px) > 50



def test_crowded_scenes_show_the_people_and_the_other_robots(
    router: Router, session: zenoh.Session, base: None, world0
) -> None:
    from shared.method.camera import camera_pose
    from shared.sim.crowd import Crowd, with_obstacles
    from shared.sim.render import render_view

    # robot-2 stands 2 m ahead of robot-1 and never moves: the sensor asks every base for its
    # true pose when it starts, and follows their publications after
    here = request(session, keys.sim_truth("robot-1"), None, TruthPose)
    there = Pose2D(here.x_m + 2.0 * np.cos(here.theta_rad),
                   here.y_m + 2.0 * np.sin(here.theta_rad), 1.0)
    settings = settings_for(router, "sensor", profile="crowded")
    with running(session, base_service.run,
                 settings_for(router, "base", robot_id="robot-2", instance="robot-2",
                              start_pose=there)), \
            running(session, sensor_service.run, settings, world=world0):
        reply = capture(session)
    # the oracle: people where the crowd of world 0 has them at the truth's time, robot-2's box
    p = profile("paper")
    rig = true_rig(StereoRig(), p)
    pose = Pose2D(here.x_m, here.y_m, here.theta_rad)
    seen = with_obstacles(world0, Crowd(world0, seed=0).solid_at(here.stamp_s, [there]))
    expected = capture_scene(seen, rig, pose, p, service_rng(settings, "sensor"))
    assert reply.scene.stamp_s == here.stamp_s
    assert np.array_equal(reply.scene.lines_px, expected.astype(np.float32))
    view = render_view(seen, rig, camera_pose(pose, rig))
    assert np.sum(view.source_index >= len(world0.segments)) >= 4  # robot-2's box is in view
    empty = capture_scene(world0, rig, pose, p, service_rng(settings, "sensor"))
    assert not np.array_equal(empty, expected)
