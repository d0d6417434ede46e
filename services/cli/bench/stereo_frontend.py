"""Benchmark of the stereo front end: its cost per 640 × 480 pair on one core, by step.

``python -m services.cli.bench.stereo_frontend [--repeats N] [--json FILE]``

Two real 640 × 480 pairs nobody here made: the Middlebury motorcycle pair (scikit-image's,
741 × 500, cropped at its centre; heavily textured, ~1000 segments) and the first of Debian
opencv-doc's chessboard pairs rectified with their own calibration (sparser); beside them a
simulated pair of world 0's corridor, with the cost of rendering it. Each step is
timed alone (median of the repeats) with OpenCV held to one thread, the detectors (LSD at
OpenCV's scale 0.8 and at 0.5, Canny + Hough) and dense matchers (SGBM at full and half size,
BM; the half-size SGBM refined by a match at the fit's samples) side by side, then the whole
front end for each combination. Absolute times move
with the load of the machine: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from services.cli.bench import emit
from services.cli.edges import read_grey
from shared.method.stereo import (
    DisparityParams,
    FrontEndParams,
    RigCalibration,
    SegmentDisparityParams,
    SegmentMatchParams,
    SegmentParams,
    dense_disparity,
    detect_segments,
    fit_segment_disparity,
    match_at_points,
    stereo_edges,
)
from shared.method.stereo.segment_disparity import sample_dense, sample_points

OPENCV_DOC = Path("/usr/share/doc/opencv-doc/examples/data")


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def motorcycle_640() -> tuple[np.ndarray, np.ndarray, RigCalibration] | None:
    try:
        from skimage import data
    except ImportError:
        return None
    left, right, _ = data.stereo_motorcycle()
    x0, y0 = (left.shape[1] - 640) // 2, (left.shape[0] - 480) // 2
    crop = (slice(y0, y0 + 480), slice(x0, x0 + 640))
    grey = [cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)[crop] for im in (left, right)]
    rig = RigCalibration(994.978, 311.193 - x0, 254.877 - y0, 0.193001, 31.086)
    return grey[0], grey[1], rig


def chessboard_640() -> tuple[np.ndarray, np.ndarray, RigCalibration] | None:
    from shared.method.stereo.calibration import calibrate_chessboard_pairs, rectify_pair

    lefts = sorted(OPENCV_DOC.glob("left[0-9]*.jpg"))
    rights = sorted(OPENCV_DOC.glob("right[0-9]*.jpg"))
    if not lefts or len(lefts) != len(rights):
        return None
    pairs = [(read_grey(a), read_grey(b)) for a, b in zip(lefts, rights, strict=True)]
    calib = calibrate_chessboard_pairs(pairs).calibration
    left, right = rectify_pair(*pairs[0], calib)
    return left, right, calib.rectified_rig()


def simulated_640(figures: dict, repeats: int) -> tuple[np.ndarray, np.ndarray, RigCalibration]:
    """World 0's corridor from the start of its exploration path, rendered by
    :mod:`shared.sim.stereo_images`; the rendering's own cost per pair goes into `figures`."""
    from shared.method.camera import StereoRig
    from shared.method.geometry import Pose2D
    from shared.sim.exploration import exploration_path
    from shared.sim.stereo_images import render_stereo_pair
    from shared.sim.world import generate_world

    world = generate_world(0)
    x, y = exploration_path(world)[0]
    robot, rig = Pose2D(float(x), float(y), 0.0), StereoRig()
    render = partial(render_stereo_pair, world, rig, robot, 0.0, np.random.default_rng(0))
    figures["render_pair_ms"] = _median_ms(render, repeats)
    left, right = render()
    return left, right, RigCalibration(rig.fx_px, rig.cx_px, rig.cy_px, rig.baseline_m)


def pair_figures(left: np.ndarray, right: np.ndarray, rig: RigCalibration, repeats: int,
                 num_disparities: int) -> dict:
    """Per step and per combination, ms on one core; segment counts."""
    out: dict = {}
    lines = {}
    detectors = {"lsd": SegmentParams("lsd"), "lsd_half": SegmentParams("lsd", lsd_scale=0.5),
                 "hough": SegmentParams("hough")}
    for detector, sp in detectors.items():
        out[f"detect_{detector}_ms"] = _median_ms(partial(detect_segments, left, sp), repeats)
        lines[detector] = detect_segments(left, sp)
        out[f"segments_{detector}"] = len(lines[detector])
    matchers = {"sgbm": DisparityParams("sgbm", num_disparities=num_disparities),
                "bm": DisparityParams("bm", num_disparities=num_disparities),
                "sgbm_half": DisparityParams("sgbm", num_disparities=num_disparities,
                                             pyramid_levels=1)}
    disparity = {}
    for name, dp in matchers.items():
        out[f"disparity_{name}_ms"] = _median_ms(partial(dense_disparity, left, right, dp),
                                                 repeats)
        disparity[name] = dense_disparity(left, right, dp)
    out["fit_lsd_segments_ms"] = _median_ms(
        lambda: fit_segment_disparity(lines["lsd"], disparity["sgbm"]), repeats)
    _, points = sample_points(lines["lsd"], SegmentDisparityParams().samples)
    prior = sample_dense(disparity["sgbm_half"], points)
    out["match_at_lsd_samples_ms"] = _median_ms(
        partial(match_at_points, left, right, points, prior), repeats)
    # the half-size SGBM as a prior, matched again at full size at the fit's samples
    combinations: dict[str, tuple[DisparityParams, SegmentMatchParams | None]] = {
        name: (dp, None) for name, dp in matchers.items()}
    combinations["sgbm_half_match"] = (matchers["sgbm_half"], SegmentMatchParams())
    for detector, sp in detectors.items():
        for name, (dp, match) in combinations.items():
            params = FrontEndParams(segments=sp, disparity=dp, match=match)
            out[f"front_end_{detector}_{name}_ms"] = _median_ms(
                partial(stereo_edges, left, right, rig, params), repeats)
            out[f"lifted_{detector}_{name}"] = int(
                stereo_edges(left, right, rig, params).lifted.sum())
    return out


def run(repeats: int) -> dict:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        figures: dict = {"load_avg_before": list(os.getloadavg()), "opencv": cv2.__version__,
                         "opencv_threads": 1, "repeats": repeats}
        simulated: dict = {}
        for name, pair, ndisp in (("motorcycle_640x480", motorcycle_640(), 64),
                                  ("chessboard_640x480", chessboard_640(), 128),
                                  ("simulated_640x480", simulated_640(simulated, repeats), 96)):
            if pair is None:
                figures[name] = "skipped: its data is not installed"
                continue
            figures[name] = {"num_disparities": ndisp, **pair_figures(*pair, repeats, ndisp)}
        figures["simulated_640x480"].update(simulated)
        figures["load_avg_after"] = list(os.getloadavg())
        return figures
    finally:
        cv2.setNumThreads(threads)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    emit(run(args.repeats), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
