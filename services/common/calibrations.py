"""The calibrations a front end knows stereo frames by (issue #24): id -> rectified rig.

A frame names its calibration by id (``StereoFrame.calibration_id``). The front end learns a
rig from the camera that stamps frames with it, which answers ``keys.camera_calibration(id)``
(the simulated sensor, ``stereonav camera``, the ROS 2 camera adapter), or from calibration
files given at start-up (``STEREONAV_CALIBRATION_FILES``), whose ids are ``calib-`` and the
first 12 hex digits of the file's SHA-256 (what ``stereonav camera`` stamps). A file that
does not parse is logged and left out: the front end runs with the others.
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections.abc import Iterable
from pathlib import Path

import zenoh

from services.common.queries import ServiceError, request
from shared.bus import keys
from shared.bus.schemas import CameraCalibration
from shared.method.camera import StereoRig
from shared.method.stereo.calibration_file import CalibrationFormatError, read_calibration
from shared.method.stereo.rig import RigCalibration

log = logging.getLogger(__name__)

SIM_CALIBRATION_ID = "sim-nominal"
"""The simulated head's id: its frames are triangulated with the nominal rig (DESIGN §3)."""
ASK_TIMEOUT_S = 2.0  #: how long a camera has to answer for its calibration [s]
MAX_CALIBRATIONS = 64  #: ids remembered (they come from the network)


def calibration_id(path: Path) -> str:
    """``calib-`` + the first 12 hex digits of the file's SHA-256."""
    return "calib-" + hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def to_message(calibration_id: str, rig: RigCalibration) -> CameraCalibration:
    return CameraCalibration(calibration_id=calibration_id, focal_px=rig.focal_px,
                             cx_px=rig.cx_px, cy_px=rig.cy_px, baseline_m=rig.baseline_m,
                             doffs_px=rig.doffs_px, width_px=rig.width_px,
                             height_px=rig.height_px)


def from_message(msg: CameraCalibration) -> RigCalibration:
    return RigCalibration(focal_px=msg.focal_px, cx_px=msg.cx_px, cy_px=msg.cy_px,
                          baseline_m=msg.baseline_m, doffs_px=msg.doffs_px,
                          width_px=msg.width_px, height_px=msg.height_px)


def sim_calibration(rig: StereoRig | None = None) -> RigCalibration:
    """The nominal rig of the simulated head as a rectified rig (square pixels, no doffs)."""
    r = rig or StereoRig()
    return RigCalibration(focal_px=r.fx_px, cx_px=r.cx_px, cy_px=r.cy_px,
                          baseline_m=r.baseline_m, width_px=r.width_px, height_px=r.height_px)


class CalibrationError(ValueError):
    """A frame's calibration id that no file and no camera knows."""


class CalibrationBook:
    """Rigs by calibration id: from files, else asked of the camera once and remembered."""

    def __init__(self, session: zenoh.Session | None = None, *,
                 timeout_s: float = ASK_TIMEOUT_S) -> None:
        self._session, self.timeout_s = session, timeout_s
        self._rigs: dict[str, RigCalibration] = {}
        self._lock = threading.Lock()

    def add(self, calib_id: str, rig: RigCalibration) -> None:
        with self._lock:
            if len(self._rigs) >= MAX_CALIBRATIONS and calib_id not in self._rigs:
                self._rigs.pop(next(iter(self._rigs)))
            self._rigs[calib_id] = rig

    def add_files(self, paths: Iterable[str | Path]) -> list[str]:
        """Read each file; the ids added. One that does not parse is logged and skipped."""
        added = []
        for path in paths:
            try:
                rig = read_calibration(Path(path)).rectified_rig()
                calib_id = calibration_id(Path(path))
            except (CalibrationFormatError, OSError, ValueError) as e:
                log.error("calibration file left out: %s", e)
                continue
            self.add(calib_id, rig)
            added.append(calib_id)
            log.info("calibration %s from %s: f %.1f px, baseline %.4f m, %d x %d px",
                     calib_id, path, rig.focal_px, rig.baseline_m, rig.width_px, rig.height_px)
        return added

    def rig(self, calib_id: str) -> RigCalibration:
        """The rig of ``calib_id``; CalibrationError when neither a file nor a camera has it."""
        with self._lock:
            rig = self._rigs.get(calib_id)
        if rig is not None:
            return rig
        if self._session is None:
            raise CalibrationError(f"calibration {calib_id!r} is unknown")
        try:
            msg = request(self._session, keys.camera_calibration(calib_id), None,
                          CameraCalibration, timeout_s=self.timeout_s)
            if msg.calibration_id != calib_id:
                raise ServiceError("bad_reply", f"the camera answered for {msg.calibration_id}")
            rig = from_message(msg)
        except (ServiceError, keys.InvalidIdError, ValueError) as e:
            raise CalibrationError(f"calibration {calib_id!r} is unknown: no file gave it and "
                                   f"no camera answered for it ({e})") from None
        self.add(calib_id, rig)
        log.info("calibration %s from its camera: f %.1f px, baseline %.4f m", calib_id,
                 rig.focal_px, rig.baseline_m)
        return rig
