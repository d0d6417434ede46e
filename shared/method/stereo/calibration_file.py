"""Stereo calibration files in OpenCV's YAML and XML formats (``cv2.FileStorage``).

The one module of the front end that touches files. The nodes are those OpenCV's own
``stereo_calib`` sample writes (its intrinsics and extrinsics files in one): ``M1``, ``D1``,
``M2``, ``D2``, ``R``, ``T`` and, when present, ``R1``, ``R2``, ``P1``, ``P2``, ``Q``; beside
them ``image_width``, ``image_height`` and ``rms``. A file without the rectification is
rectified on reading (``stereoRectify``). The format follows the name: ``.yml``/``.yaml`` or
``.xml`` (``.gz`` after either also works). Anything that does not parse, or lacks a node,
raises :class:`CalibrationFormatError` naming the file and what is wrong.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from shared.method.stereo.calibration import StereoCalibration, rectification

SUFFIXES = (".yml", ".yaml", ".xml", ".yml.gz", ".yaml.gz", ".xml.gz")
_REQUIRED = ("M1", "D1", "M2", "D2", "R", "T")
_RECTIFIED = ("R1", "R2", "P1", "P2", "Q")
_SHAPES = {"M1": (3, 3), "M2": (3, 3), "R": (3, 3), "R1": (3, 3), "R2": (3, 3),
           "P1": (3, 4), "P2": (3, 4), "Q": (4, 4)}


class CalibrationFormatError(ValueError):
    """A calibration file that is missing, does not parse, or lacks what a rig needs."""


def _check_suffix(path: Path) -> None:
    if not str(path).lower().endswith(SUFFIXES):
        raise CalibrationFormatError(f"{path}: a calibration file is named .yml, .yaml or "
                                     f".xml (OpenCV's FileStorage formats)")


def _opencv_reason(e: BaseException) -> str:
    """The useful part of a cv2.error: "(-212:Parsing error) ... in function 'where'"."""
    text = str(e.__cause__ or e).strip().splitlines()
    return text[-1].split(" error: ")[-1].strip() if text else type(e).__name__


def write_calibration(path: Path, calib: StereoCalibration) -> None:
    """Write every matrix of the rig, the image size and the RMS error."""
    path = Path(path)
    _check_suffix(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", int(calib.width_px))
        fs.write("image_height", int(calib.height_px))
        fs.write("rms", float(calib.rms_px))
        for name in (*_REQUIRED, *_RECTIFIED):
            value = np.asarray(getattr(calib, name), np.float64)
            fs.write(name, value.reshape(-1, 1) if value.ndim == 1 else value)
    finally:
        fs.release()


def read_calibration(path: Path) -> StereoCalibration:
    """The rig of a calibration file, or a CalibrationFormatError saying why not."""
    path = Path(path)
    _check_suffix(path)
    if not path.is_file():
        raise CalibrationFormatError(f"{path}: no such calibration file")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # the parser's cv2.error, wrapped by the binding
        raise CalibrationFormatError(f"{path}: does not parse as OpenCV YAML/XML "
                                     f"({_opencv_reason(e)})") from None
    try:
        if not fs.isOpened():
            raise CalibrationFormatError(f"{path}: OpenCV cannot open it as YAML/XML")
        mats = {}
        for name in (*_REQUIRED, *_RECTIFIED):
            node = fs.getNode(name)
            try:
                mat = None if node.empty() else node.mat()
            except cv2.error as e:
                raise CalibrationFormatError(f"{path}: {name} is not a matrix "
                                             f"({_opencv_reason(e)})") from None
            if mat is None:
                if name in _REQUIRED:
                    raise CalibrationFormatError(f"{path}: no matrix {name!r}: a stereo "
                                                 f"calibration needs {', '.join(_REQUIRED)}")
                continue
            mat = np.asarray(mat, np.float64)
            if name in _SHAPES and mat.shape != _SHAPES[name]:
                raise CalibrationFormatError(f"{path}: {name} is {mat.shape[0]} x "
                                             f"{mat.shape[1]}, not {_SHAPES[name][0]} x "
                                             f"{_SHAPES[name][1]}")
            if not np.all(np.isfinite(mat)):
                raise CalibrationFormatError(f"{path}: {name} holds values that are not finite")
            mats[name] = mat
        width, height = fs.getNode("image_width").real(), fs.getNode("image_height").real()
        if not (width >= 1 and height >= 1):
            raise CalibrationFormatError(f"{path}: needs image_width and image_height (px)")
        rms_node = fs.getNode("rms")
        rms = float("nan") if rms_node.empty() else rms_node.real()
    finally:
        fs.release()
    if mats["T"].size != 3:
        raise CalibrationFormatError(f"{path}: T must hold 3 values (m), not {mats['T'].size}")
    if all(name in mats for name in _RECTIFIED):
        return StereoCalibration(int(width), int(height), mats["M1"], mats["D1"].ravel(),
                                 mats["M2"], mats["D2"].ravel(), mats["R"], mats["T"].ravel(),
                                 mats["R1"], mats["R2"], mats["P1"], mats["P2"], mats["Q"], rms)
    return rectification(int(width), int(height), mats["M1"], mats["D1"], mats["M2"],
                         mats["D2"], mats["R"], mats["T"], rms)
