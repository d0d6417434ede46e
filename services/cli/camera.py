"""`stereonav camera`: a recorded stereo sequence published on the bus as a camera would.

``stereonav camera --left-dir L --right-dir R --calib FILE [--robot-id ID] [--fps HZ]``
pairs the sorted images of the two folders in order and publishes one
:class:`~shared.bus.schemas.StereoFrame` per pair on ``keys.robot_stereo_frames(ID)`` at
``--fps``, stamped with the wall clock at publication (a recording has no exposure times of
its own). ``--rectify`` warps raw images with the calibration first. The calibration file must
parse; its id on the wire is ``calib-`` and the first 12 hex digits of its SHA-256, so a
consumer can tell which file a frame was taken with, and while it publishes it answers
``keys.camera_calibration`` of that id with the rectified rig. A pair that cannot be read, or is not of
the calibration's size, is logged and skipped: the sequence goes on.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import zenoh

from services.cli.edges import read_grey
from services.common.calibrations import calibration_id, to_message
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import StereoFrame
from shared.bus.session import BusSettings, open_session
from shared.method.stereo.calibration import StereoCalibration, rectify_pair
from shared.method.stereo.calibration_file import read_calibration
from shared.method.stereo.frontend import check_pair

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")
#: time the last frames get to leave the link's queue before the session closes (s)
DRAIN_S = 1.0


def list_images(folder: Path) -> list[Path]:
    """The image files of a folder, sorted by name; a ValueError when there is none."""
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"{folder}: no image files ({', '.join(IMAGE_SUFFIXES)})")
    return files


@dataclass(frozen=True)
class Recording:
    """A recorded sequence: the paired files and the calibration they were taken with."""

    pairs: tuple[tuple[Path, Path], ...]
    calibration: StereoCalibration
    calibration_id: str
    rectify: bool = False

    @classmethod
    def open(cls, left_dir: Path, right_dir: Path, calib: Path, rectify: bool = False
             ) -> Recording:
        lefts, rights = list_images(left_dir), list_images(right_dir)
        if len(lefts) != len(rights):
            raise ValueError(f"{len(lefts)} images in {left_dir} but {len(rights)} in "
                             f"{right_dir}: they pair in sorted order")
        return cls(tuple(zip(lefts, rights, strict=True)), read_calibration(calib),
                   calibration_id(calib), rectify)

    def frames(self, robot_id: str, clock=time.time) -> Iterator[StereoFrame]:
        """One frame per readable pair of the calibration's size (seq counts every pair)."""
        rig = self.calibration.rectified_rig()
        for seq, (a, b) in enumerate(self.pairs):
            try:
                left, right = check_pair(read_grey(a), read_grey(b), rig)
                if self.rectify:
                    left, right = rectify_pair(left, right, self.calibration)
            except ValueError as e:
                log.warning("pair %d (%s, %s) skipped: %s", seq, a.name, b.name, e)
                continue
            stamp = float(clock())
            yield StereoFrame(robot_id=robot_id, seq=seq, stamp_s=stamp, right_stamp_s=stamp,
                              calibration_id=self.calibration_id, left=left, right=right)


def _matching(status: object) -> bool:
    """zenoh 1.10 hands a MatchingStatus (its stubs say bool): read either."""
    return bool(getattr(status, "matching", status))


def publish(recording: Recording, settings: BusSettings, robot_id: str, fps: float,
            stop: threading.Event | None = None, wait_subscriber_s: float = 5.0) -> int:
    """Publish the recording's frames at ``fps``; the number published.

    A publisher only sends once it has heard of a matching subscriber, so the first frames
    of a sequence would be lost while the routes settle: it waits up to `wait_subscriber_s`
    for one before the first frame (then goes on regardless, as a camera does).
    """
    stop = stop or threading.Event()
    period_s = 1.0 / fps
    sent = 0
    with open_session(settings) as session:
        # a recording is replayed whole: a frame (~0.6 MB, many fragments) waits for room in
        # the link's queue rather than being dropped, as zenoh's default would
        publisher = session.declare_publisher(keys.robot_stereo_frames(robot_id),
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        matched = threading.Event()
        listener = publisher.declare_matching_listener(
            lambda status: matched.set() if _matching(status) else None)
        if not (_matching(publisher.matching_status) or matched.wait(wait_subscriber_s)):
            log.info("no subscriber of %s after %.1f s: publishing anyway",
                     keys.robot_stereo_frames(robot_id), wait_subscriber_s)
        listener.undeclare()
        # a front end learns the rig of the frames' calibration id from the camera itself
        calib = to_message(recording.calibration_id, recording.calibration.rectified_rig())
        calib_payload = encode(calib)
        calib_server = session.declare_queryable(
            keys.camera_calibration(recording.calibration_id),
            lambda query: query.reply(query.key_expr, calib_payload))
        next_s = time.monotonic()
        for frame in recording.frames(robot_id):
            if stop.wait(max(0.0, next_s - time.monotonic())):
                break
            publisher.put(encode(frame))
            sent += 1
            next_s += period_s
        # put() returns once a frame is queued, not sent: closing the session at once can drop
        # the last frame's fragments still in the link's queue, so give them time to leave
        time.sleep(DRAIN_S)
        publisher.undeclare()
        calib_server.undeclare()
    return sent


def cmd_camera(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s stereonav camera %(levelname)s: %(message)s")
    if not args.fps > 0:
        raise ValueError(f"--fps must be positive, got {args.fps}")
    recording = Recording.open(args.left_dir, args.right_dir, args.calib, args.rectify)
    settings = (BusSettings(mode="client", connect=(args.zenoh_connect,))
                if args.zenoh_connect else BusSettings.from_env(os.environ))
    key = keys.robot_stereo_frames(args.robot_id)
    print(f"publishing {len(recording.pairs)} stereo pairs on {key} at {args.fps:g} Hz "
          f"(calibration {recording.calibration_id})", flush=True)
    sent = publish(recording, settings, args.robot_id, args.fps,
                   wait_subscriber_s=args.wait_subscriber_s)
    print(f"published {sent} of {len(recording.pairs)} pairs", flush=True)
    return 0


def add_camera_parser(sub: argparse._SubParsersAction) -> None:
    """The `camera` subcommand of `stereonav`."""
    c = sub.add_parser("camera", help="publish a recorded stereo sequence on the bus, as a "
                       "camera would")
    c.add_argument("--left-dir", type=Path, required=True)
    c.add_argument("--right-dir", type=Path, required=True)
    c.add_argument("--calib", type=Path, required=True, metavar="FILE.yml|FILE.xml")
    c.add_argument("--rectify", action="store_true",
                   help="the images are raw: rectify them with the calibration first")
    c.add_argument("--robot-id", default="robot-1")
    c.add_argument("--fps", type=float, default=10.0, help="frames a second")
    c.add_argument("--wait-subscriber-s", type=float, default=5.0,
                   help="wait this long for a subscriber before the first frame")
    c.add_argument("--zenoh-connect", default=None, metavar="ENDPOINT",
                   help="the router to publish through (default: $STEREONAV_ZENOH_*)")
    c.set_defaults(func=cmd_camera)
