"""The front end service: a robot's stereo frames to the scene and models (issue #24,
DESIGN §10), in sensor mode ``images``.

It answers the robot's ``robot_capture`` queries, as the sensor does in mode ``lines``, so the
controller does not know which mode runs. A capture takes one stereo frame, from

- ``simulated`` (the default): the simulated sensor, asked to render a pair at the robot's
  true pose and the request's pan (``keys.robot_stereo_render``);
- ``bus``: the latest frame a camera published on ``keys.robot_stereo_frames`` (``stereonav
  camera``, the ROS 2 camera adapter, a robot's own driver): no simulator anywhere;

and turns it into the scene (the left image's segments) and, when asked, the 3D stereo edge
model with ``shared.method.stereo`` and the rig its calibration id names
(:mod:`services.common.calibrations`). Both sources meet in :func:`frame_capture`, which
knows nothing of the simulation.

Why a service of its own, one per robot, and not the recognition workers: the front end runs
once per capture, and every recognition job of a control step waits for that capture's
scene, so putting it in a worker would parallelise nothing; it would instead ship each pair
(0.6 MB at 640 x 480) to a worker where the scene (a few kB) goes now. One per camera scales
with the robots, and it can run on the robot, beside its camera.

Bad input never stops it: a frame that does not decode (another dtype or shape, left and
right out of sync), of the wrong size for its calibration, or with a calibration no one
knows is logged and dropped (counted); a capture that finds no usable frame answers an error.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
import zenoh

from services.common import QueryServer, ServiceError, ServiceSettings, request, serving
from services.common.calibrations import CalibrationBook, CalibrationError
from shared.bus import keys
from shared.bus.codec import WireError, decode
from shared.bus.schemas import (
    CaptureReply,
    CaptureRequest,
    ErrorCode,
    RenderedFrame,
    Scene,
    StereoFrame,
    StereoModel,
    StereoView,
)
from shared.bus.session import open_session
from shared.method.stereo import FrontEndParams, check_pair, scene_lines, stereo_edges

log = logging.getLogger(__name__)

RENDER_TIMEOUT_S = 8.0  #: the simulated sensor's render of one pair (within the capture's 10 s)
FRAME_MAX_AGE_S = 1.0  #: a camera's latest frame older than this is not the robot's view [s]
PAN_TOLERANCE_RAD = math.radians(1.0)  #: a frame this close to the asked pan serves it


@dataclass(frozen=True)
class FrontEndSettings:
    """The front end's own settings (besides ServiceSettings)."""

    source: str = "simulated"
    """where frames come from: ``simulated`` (rendered on request) or ``bus`` (a camera)"""
    calibration_files: tuple[str, ...] = ()
    params: FrontEndParams = FrontEndParams()

    def __post_init__(self) -> None:
        if self.source not in ("simulated", "bus"):
            raise ValueError(f"frame source {self.source!r}: expected simulated or bus")


@dataclass(frozen=True)
class Received:
    frame: StereoFrame
    at_s: float  #: monotonic time of arrival


def frame_capture(frame: StereoFrame, book: CalibrationBook, want_model: bool,
                  params: FrontEndParams) -> tuple[CaptureReply, StereoView]:
    """The capture a frame gives: its scene and, if asked, its model, and the view the
    console shows.

    Raises CalibrationError (unknown id) or ValueError (images not of the rig's size)."""
    rig = book.rig(frame.calibration_id)
    left, right = check_pair(frame.left, frame.right, rig)
    if want_model:
        edges = stereo_edges(left, right, rig, params)
        lines, lifted = edges.lines_px, edges.lifted
        model = edges.model(frame.pan_rad)
        stereo_model = StereoModel(
            robot_id=frame.robot_id, stamp_s=frame.stamp_s, pan_rad=frame.pan_rad,
            segments_cam_m=np.asarray(model.segments_cam_m, np.float32))
    else:  # the scene needs the left image's segments only: no disparity
        lines = scene_lines(left, params)
        lifted = np.zeros(len(lines), bool)
        stereo_model = None
    lines32 = np.asarray(lines, np.float32).reshape(-1, 4)
    scene = Scene(robot_id=frame.robot_id, stamp_s=frame.stamp_s, pan_rad=frame.pan_rad,
                  lines_px=lines32)
    view = StereoView(robot_id=frame.robot_id, seq=frame.seq, stamp_s=frame.stamp_s,
                      left=left, lines_px=lines32, lifted=np.asarray(lifted, bool))
    return CaptureReply(scene=scene, model=stereo_model), view


class FrontEnd:
    """One robot's frames, the latest view, and the captures made of them."""

    def __init__(self, session: zenoh.Session, robot_id: str, fe: FrontEndSettings,
                 book: CalibrationBook | None = None) -> None:
        self.session, self.robot_id, self.fe = session, robot_id, fe
        self.book = book or CalibrationBook(session)
        self._latest: Received | None = None
        self._view: StereoView | None = None
        self._lock = threading.Lock()
        self.dropped: Counter[str] = Counter()
        """Frames dropped, per reason."""

    def _drop(self, reason: str, message: str, *args: object) -> None:
        with self._lock:
            self.dropped[reason] += 1
            n = self.dropped[reason]
        if n in (1, 10, 100) or n % 1000 == 0:
            log.error("dropping a stereo frame of %s: " + message + " (%d %s so far)",
                      self.robot_id, *args, n, reason)

    # frames from a camera ------------------------------------------------------------------

    def on_frame(self, sample: zenoh.Sample) -> None:
        """A camera's frame: kept as the latest once it decodes and is the robot's."""
        try:
            frame = decode(sample.payload.to_bytes(), expected=StereoFrame)
        except WireError as e:
            self._drop("undecodable", "%s", e)
            return
        if frame.robot_id != self.robot_id:
            self._drop("other_robot", "it is stamped %s", frame.robot_id)
            return
        with self._lock:
            self._latest = Received(frame, time.monotonic())

    def latest_frame(self, pan_rad: float) -> StereoFrame:
        with self._lock:
            got = self._latest
        if got is None:
            raise ServiceError(ErrorCode.UNAVAILABLE,
                               f"no stereo frame of {self.robot_id} yet on "
                               f"{keys.robot_stereo_frames(self.robot_id)}")
        age_s = time.monotonic() - got.at_s
        if age_s > FRAME_MAX_AGE_S:
            raise ServiceError(ErrorCode.UNAVAILABLE,
                               f"the latest stereo frame of {self.robot_id} is {age_s:.1f} s "
                               f"old (at most {FRAME_MAX_AGE_S} s)")
        if abs(got.frame.pan_rad - pan_rad) > PAN_TOLERANCE_RAD:
            log.debug("a capture at pan %.3f rad served by a frame at %.3f rad", pan_rad,
                      got.frame.pan_rad)
        return got.frame

    # captures ------------------------------------------------------------------------------

    def capture(self, req: CaptureRequest, _key: str = "") -> CaptureReply:
        if req.robot_id != self.robot_id:
            raise ServiceError(ErrorCode.NOT_FOUND,
                               f"this front end belongs to {self.robot_id}, not {req.robot_id}")
        if self.fe.source == "simulated":
            frame = request(self.session, keys.robot_stereo_render(self.robot_id), req,
                            RenderedFrame, timeout_s=RENDER_TIMEOUT_S).frame
        else:
            frame = self.latest_frame(req.pan_rad)
        try:
            reply, view = frame_capture(frame, self.book, req.want_model, self.fe.params)
        except CalibrationError as e:
            self._drop("calibration", "%s", e)
            raise ServiceError(ErrorCode.UNAVAILABLE, str(e)) from None
        except ValueError as e:
            self._drop("size", "%s", e)
            raise ServiceError(ErrorCode.UNAVAILABLE,
                               f"the stereo frame of {self.robot_id} is unusable: {e}") from None
        with self._lock:
            self._view = view
        return reply

    def view(self, _req: None = None, _key: str = "") -> StereoView:
        with self._lock:
            view = self._view
        if view is None:
            raise ServiceError(ErrorCode.NOT_FOUND, f"no capture of {self.robot_id} yet")
        return view


def run(settings: ServiceSettings, stop_event: threading.Event, *,
        fe: FrontEndSettings | None = None) -> None:
    """Serve ``settings.robot_id``'s captures from stereo frames until ``stop_event`` is set."""
    fe = fe or FrontEndSettings()
    with open_session(settings.bus) as session:
        front = FrontEnd(session, settings.robot_id, fe)
        front.book.add_files(fe.calibration_files)
        sub = None
        if fe.source == "bus":
            sub = session.declare_subscriber(keys.robot_stereo_frames(settings.robot_id),
                                             front.on_frame)
        server = QueryServer(session)
        server.add(keys.robot_capture(settings.robot_id), CaptureRequest, front.capture)
        server.add(keys.robot_stereo_view(settings.robot_id), None, front.view)
        try:
            with serving(session, server, "frontend", settings.instance):
                log.info("front end of %s: frames from %s", settings.robot_id, fe.source)
                server.serve(stop_event)
        finally:
            if sub is not None:
                sub.undeclare()
            log.info("front end of %s stopped; dropped %s", settings.robot_id,
                     dict(front.dropped))
