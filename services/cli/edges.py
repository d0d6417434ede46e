"""`stereonav edges`: the stereo front end on one rectified image pair, every segment to JSON.

Reads two rectified images (any format OpenCV reads; colour is converted to grey) or, with
``--rectify``, two raw ones rectified with ``--calib``'s calibration first; runs
:func:`shared.method.stereo.stereo_edges` and writes each left-image segment with its
endpoints (px), endpoint disparities (px) and 3D endpoints (left-camera frame, m; null where
the segment was not lifted).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from shared.method.stereo import FrontEndParams, RigCalibration, StereoEdges, stereo_edges
from shared.method.stereo.calibration import rectify_pair
from shared.method.stereo.calibration_file import read_calibration
from shared.method.stereo.disparity import MATCHERS, DisparityParams
from shared.method.stereo.segments import DETECTORS, SegmentParams

FORMAT_NAME = "stereonav-edges"
FORMAT_VERSION = 1


def read_grey(path: Path) -> np.ndarray:
    """An image file as (H, W) uint8 grey, or a ValueError naming the file."""
    if not path.is_file():
        raise ValueError(f"{path}: no such image file")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"{path}: not an image OpenCV can read")
    return image


def _rounded(a: np.ndarray, digits: int) -> list | None:
    return None if not np.all(np.isfinite(a)) else np.round(a, digits).tolist()


def edges_document(edges: StereoEdges, calib: RigCalibration, command: str) -> dict:
    """The JSON document of one pair's segments (see the module docstring)."""
    length = np.hypot(*(edges.lines_px[:, 2:] - edges.lines_px[:, :2]).T)
    segments = [{"endpoints_px": np.round(edges.lines_px[i].reshape(2, 2), 3).tolist(),
                 "length_px": round(float(length[i]), 3),
                 "lifted": bool(edges.lifted[i]),
                 "disparity_px": _rounded(edges.disparity_px[i], 4),
                 "endpoints_cam_m": _rounded(edges.segments_cam_m[i], 5)}
                for i in range(len(edges.lines_px))]
    return {"format": FORMAT_NAME, "version": FORMAT_VERSION, "command": command,
            "calibration": {"focal_px": calib.focal_px, "cx_px": calib.cx_px,
                            "cy_px": calib.cy_px, "baseline_m": calib.baseline_m,
                            "doffs_px": calib.doffs_px, "width_px": calib.width_px,
                            "height_px": calib.height_px},
            "segments_total": len(segments), "segments_lifted": int(edges.lifted.sum()),
            "segments": segments}


def rig_of(args: argparse.Namespace, size_px: tuple[int, int]) -> RigCalibration:
    """The rectified rig: from --calib's file, else from the four numbers (all needed)."""
    if args.calib is not None:
        return read_calibration(args.calib).rectified_rig()
    missing = [flag for flag, value in (("--focal-px", args.focal_px),
                                        ("--baseline-m", args.baseline_m), ("--cx", args.cx),
                                        ("--cy", args.cy)) if value is None]
    if missing:
        raise ValueError(f"the rig needs --calib FILE or {', '.join(missing)}")
    return RigCalibration(focal_px=args.focal_px, cx_px=args.cx, cy_px=args.cy,
                          baseline_m=args.baseline_m, doffs_px=args.doffs,
                          width_px=size_px[0], height_px=size_px[1])


def cmd_edges(args: argparse.Namespace) -> int:
    left, right = read_grey(args.left), read_grey(args.right)
    calib = rig_of(args, (left.shape[1], left.shape[0]))
    if args.rectify:
        if args.calib is None:
            raise ValueError("--rectify warps raw images with --calib's calibration: name one")
        left, right = rectify_pair(left, right, read_calibration(args.calib))
    params = FrontEndParams(
        segments=SegmentParams(detector=args.detector, lsd_scale=args.lsd_scale),
        disparity=DisparityParams(matcher=args.matcher, num_disparities=args.num_disparities,
                                  pyramid_levels=args.pyramid_levels))
    edges = stereo_edges(left, right, calib, params)
    doc = edges_document(edges, calib, args.command_line)
    args.json.write_text(json.dumps(doc, indent=1))
    long = np.hypot(*(edges.lines_px[:, 2:] - edges.lines_px[:, :2]).T) > 20.0
    print(f"{len(edges.lines_px)} segments, {doc['segments_lifted']} lifted "
          f"({int((edges.lifted & long).sum())} of the {int(long.sum())} longer than 20 px); "
          f"wrote {args.json}")
    return 0


def add_edges_parser(sub: argparse._SubParsersAction) -> None:
    """The `edges` subcommand of `stereonav`."""
    e = sub.add_parser("edges", help="the stereo front end on one rectified pair: segments, "
                       "disparities and 3D endpoints to JSON")
    e.add_argument("--left", type=Path, required=True, help="the rectified left image")
    e.add_argument("--right", type=Path, required=True, help="the rectified right image")
    e.add_argument("--calib", type=Path, default=None, metavar="FILE.yml|FILE.xml",
                   help="the rig from an OpenCV calibration file (stereonav calibrate's), "
                        "instead of the numbers below")
    e.add_argument("--rectify", action="store_true",
                   help="the images are raw: rectify them with --calib's calibration first")
    e.add_argument("--focal-px", type=float, default=None)
    e.add_argument("--baseline-m", type=float, default=None)
    e.add_argument("--cx", type=float, default=None, help="principal point x (px)")
    e.add_argument("--cy", type=float, default=None, help="principal point y (px)")
    e.add_argument("--doffs", type=float, default=0.0,
                   help="the right principal point's x minus the left's (px): Z = f·B/(d+doffs)")
    e.add_argument("--detector", default="lsd", choices=DETECTORS)
    e.add_argument("--matcher", default="sgbm", choices=MATCHERS)
    e.add_argument("--num-disparities", type=int, default=64,
                   help="the disparity search range (px, a multiple of 16)")
    e.add_argument("--lsd-scale", type=float, default=0.8,
                   help="LSD runs on the image scaled by this (0.5: cheaper, fewer segments)")
    e.add_argument("--pyramid-levels", type=int, default=0, choices=(0, 1, 2),
                   help="match the disparity at 1/2**N of the size (1: cheaper, coarser)")
    e.add_argument("--json", type=Path, required=True, help="where the segments are written")
    e.set_defaults(func=cmd_edges)
