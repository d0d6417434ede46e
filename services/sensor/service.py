"""The sensor service: renders what the robot's stereo head sees at its true pose.

The scene is the left view perturbed by sources 1-5 (``shared.sim.stereo_head.capture_scene``); a
model, when asked, is triangulated with the nominal rig (sources 1-8,
``shared.sim.stereo_head.capture_model``). Randomness comes from one generator seeded from (world
seed, robot id), so a lockstep run is reproducible.

Profile ``crowded`` renders people and the fleet's other robots into the scenes (never into
models: a map is taught with nobody there). People walk as a function of the capture's
simulated time (the truth's stamp), seeded with the world, so every robot's sensor sees the
same people; the other robots stand where their bases last published their true poses
(``sim_truth``, subscribed for every robot).

Sensor mode ``images`` (issue #24): the sensor renders stereo pairs instead
(``shared.sim.stereo_images``, with the true rig, calibration error included) and answers
``robot_stereo_render`` with each as a StereoFrame stamped with the nominal rig's calibration
id, which it serves on ``camera_calibration``; the front end service (``services.frontend``)
answers the captures from them. Each rendered frame is also published on
``robot_stereo_frames``, as a camera would, for whoever watches it.
"""

from __future__ import annotations

import logging
import threading

import zenoh

from services.common import (
    QueryServer,
    ServiceError,
    ServiceSettings,
    request,
    service_rng,
    serving,
)
from services.common.calibrations import SIM_CALIBRATION_ID, sim_calibration, to_message
from shared.bus import keys
from shared.bus.codec import WireError, decode, encode
from shared.bus.schemas import (
    CameraCalibration,
    CaptureReply,
    CaptureRequest,
    ErrorCode,
    RenderedFrame,
    Scene,
    StereoFrame,
    StereoModel,
    TruthPose,
)
from shared.bus.session import open_session
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.sim.crowd import ROBOT, Crowd, place, with_obstacles
from shared.sim.perturbation import true_rig
from shared.sim.profiles import sim_profile
from shared.sim.stereo_head import capture_model, capture_scene
from shared.sim.stereo_images import render_stereo_pair
from shared.sim.world import World, generate_world

log = logging.getLogger(__name__)

TRUTH_TIMEOUT_S = 2.0  #: how long a capture waits for the base's true pose [s]


class Sensor:
    """The world, the rigs and the noise of one robot's stereo head."""

    def __init__(self, settings: ServiceSettings, world: World | None = None) -> None:
        self.robot_id = settings.robot_id
        self.world = world if world is not None else generate_world(settings.world_seed)
        sim = sim_profile(settings.profile)
        self.profile = sim.perturbation
        self.nominal_rig = StereoRig()
        self.true_rig = true_rig(self.nominal_rig, self.profile)
        self.rng = service_rng(settings, "sensor")
        self.crowd = Crowd(self.world, seed=settings.world_seed, n_people=sim.people) \
            if sim.people else None
        self.robots_visible = sim.robots_visible
        self._others: dict[str, Pose2D] = {}  # the other robots' latest true poses
        self.frames = 0  #: stereo pairs rendered (sensor mode images)
        self._lock = threading.Lock()

    def note_truth(self, robot_id: str, truth: TruthPose) -> None:
        """Another robot's true pose (its base's publication); our own is ignored."""
        if robot_id != self.robot_id:
            with self._lock:
                self._others[robot_id] = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)

    def others(self) -> list[Pose2D]:
        with self._lock:
            return [self._others[k] for k in sorted(self._others)]

    def scene_world(self, stamp_s: float) -> World:
        """The world as the camera finds it at simulated time `stamp_s`."""
        robots = self.others() if self.robots_visible else []
        if self.crowd is None and not robots:
            return self.world
        solid = (self.crowd.solid_at(stamp_s, robots) if self.crowd is not None
                 else place(ROBOT, robots))
        return with_obstacles(self.world, solid)

    def capture(self, req: CaptureRequest, truth: TruthPose) -> CaptureReply:
        pose = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)
        lines = capture_scene(self.scene_world(truth.stamp_s), self.true_rig, pose,
                              self.profile, self.rng, pan_rad=req.pan_rad)
        scene = Scene(robot_id=self.robot_id, stamp_s=truth.stamp_s, pan_rad=req.pan_rad,
                      lines_px=lines)
        model = None
        if req.want_model:
            m = capture_model(self.world, self.true_rig, self.nominal_rig, pose, req.pan_rad,
                              self.profile, self.rng)
            model = StereoModel(
                robot_id=self.robot_id, stamp_s=truth.stamp_s, pan_rad=req.pan_rad,
                segments_cam_m=m.segments_cam_m,
            )
        return CaptureReply(scene=scene, model=model)


    def render(self, req: CaptureRequest, truth: TruthPose) -> RenderedFrame:
        """Sensor mode ``images``: the pair the head takes at the true pose and ``req``'s pan."""
        pose = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)
        left, right = render_stereo_pair(self.scene_world(truth.stamp_s), self.true_rig, pose,
                                         req.pan_rad, self.rng)
        self.frames += 1
        frame = StereoFrame(robot_id=self.robot_id, seq=self.frames, stamp_s=truth.stamp_s,
                            right_stamp_s=truth.stamp_s, calibration_id=SIM_CALIBRATION_ID,
                            left=left, right=right, pan_rad=req.pan_rad)
        return RenderedFrame(frame=frame)

    def calibration(self, _req: None, _key: str) -> CameraCalibration:
        """The rig the front end triangulates rendered frames with: the nominal one."""
        return to_message(SIM_CALIBRATION_ID, sim_calibration(self.nominal_rig))


def run(settings: ServiceSettings, stop_event: threading.Event, *, world: World | None = None
        ) -> None:
    """Serve captures for ``settings.robot_id`` until ``stop_event`` is set.

    ``world``: an already generated world of ``settings.world_seed`` (tests); else generated.
    """
    sensor = Sensor(settings, world)  # before the session: generating takes a moment
    truth_key = keys.sim_truth(settings.robot_id)
    with open_session(settings.bus) as session:

        def true_pose(req: CaptureRequest) -> TruthPose:
            if req.robot_id != settings.robot_id:
                raise ServiceError(
                    ErrorCode.NOT_FOUND,
                    f"this sensor belongs to {settings.robot_id}, not {req.robot_id}",
                )
            try:
                return request(session, truth_key, None, TruthPose, timeout_s=TRUTH_TIMEOUT_S)
            except ServiceError as e:
                raise ServiceError(
                    ErrorCode.UNAVAILABLE, f"no true pose from the base of {req.robot_id}: {e}"
                ) from None

        def on_capture(req: CaptureRequest, key: str) -> CaptureReply:
            return sensor.capture(req, true_pose(req))

        frames = session.declare_publisher(keys.robot_stereo_frames(settings.robot_id)) \
            if settings.sensor == "images" else None

        def on_render(req: CaptureRequest, key: str) -> RenderedFrame:
            rendered = sensor.render(req, true_pose(req))
            if frames is not None:
                frames.put(encode(rendered.frame))
            return rendered

        def on_truth(sample: zenoh.Sample) -> None:
            try:
                robot = keys.robot_id_from_truth_key(str(sample.key_expr))
                sensor.note_truth(robot, decode(sample.payload.to_bytes(), expected=TruthPose))
            except (keys.InvalidIdError, WireError) as e:
                log.warning("ignoring a true pose on %s: %s", sample.key_expr, e)

        truth_sub = None
        if sensor.robots_visible:
            truth_sub = session.declare_subscriber(keys.SIM_TRUTH_ALL, on_truth)
            # a lockstep base publishes only when commanded: ask every base where it stands
            for reply in session.get(keys.SIM_TRUTH_ALL, timeout=TRUTH_TIMEOUT_S):
                if reply.ok is not None:
                    on_truth(reply.ok)
        server = QueryServer(session)
        if settings.sensor == "images":  # the front end answers the captures
            server.add(keys.robot_stereo_render(settings.robot_id), CaptureRequest, on_render)
            server.add(keys.camera_calibration(SIM_CALIBRATION_ID), None, sensor.calibration)
        else:
            server.add(keys.robot_capture(settings.robot_id), CaptureRequest, on_capture)
        try:
            with serving(session, server, "sensor", settings.instance):
                log.info("sensor of %s: world seed %d (%d segments), profile %s, %s",
                         settings.robot_id, settings.world_seed, len(sensor.world.segments),
                         settings.profile, settings.sensor)
                server.serve(stop_event)
        finally:
            if truth_sub is not None:
                truth_sub.undeclare()
            if frames is not None:
                frames.undeclare()


