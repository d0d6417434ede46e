"""`stereonav edges` on scikit-image's Middlebury motorcycle pair, against its ground truth."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from services.cli.main import main
from services.common.entry import EXIT_CONFIG
from tests.method.stereo_pairs import endpoint_errors, motorcycle_grey

# DESIGN §10: the pair's calibration, quarter size as scikit-image ships it
CALIBRATION = ["--focal-px", "994.978", "--baseline-m", "0.193001", "--cx", "311.193",
               "--cy", "254.877", "--doffs", "31.086"]


@pytest.fixture(scope="module")
def motorcycle_files(tmp_path_factory):
    left, right, truth = motorcycle_grey()
    folder = tmp_path_factory.mktemp("motorcycle")
    cv2.imwrite(str(folder / "left.png"), left)
    cv2.imwrite(str(folder / "right.png"), right)
    return folder, truth


@pytest.mark.parametrize("options", [[], ["--lsd-scale", "0.5", "--pyramid-levels", "1"]])
def test_edges_writes_every_segment_and_meets_the_goals(motorcycle_files, capsys, options):
    folder, truth = motorcycle_files
    out = folder / "edges.json"
    rc = main(["edges", "--left", str(folder / "left.png"), "--right", str(folder / "right.png"),
               *CALIBRATION, *options, "--json", str(out)])
    assert rc == 0
    assert "segments" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["format"] == "stereonav-edges" and doc["calibration"]["width_px"] == 741
    segs = doc["segments"]
    assert len(segs) == doc["segments_total"] and sum(s["lifted"] for s in segs) == \
        doc["segments_lifted"]
    lines = np.array([np.ravel(s["endpoints_px"]) for s in segs])
    disparity = np.array([s["disparity_px"] or [np.nan, np.nan] for s in segs])
    long, err = endpoint_errors(lines, disparity, truth)
    lifted = np.count_nonzero(long & np.all(np.isfinite(disparity), axis=1))
    assert lifted >= 0.8 * long.sum(), f"{lifted} of {long.sum()} segments over 20 px lifted"
    assert np.median(err) <= 0.5, f"median endpoint disparity error {np.median(err):.3f} px"
    # the 3D endpoints are the disparities triangulated: Z = f·B / (d + doffs)
    for s in segs:
        if s["lifted"]:
            z = [p[2] for p in s["endpoints_cam_m"]]
            np.testing.assert_allclose(z, 994.978 * 0.193001 / (np.array(s["disparity_px"])
                                                                + 31.086), rtol=1e-3)
        else:
            assert s["disparity_px"] is None and s["endpoints_cam_m"] is None


def test_edges_refuses_unreadable_images_with_one_line(motorcycle_files, tmp_path, capsys):
    folder, _ = motorcycle_files
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png at all")
    for left, message in ((tmp_path / "missing.png", "no such image file"),
                          (junk, "not an image OpenCV can read")):
        rc = main(["edges", "--left", str(left), "--right", str(folder / "right.png"),
                   *CALIBRATION, "--json", str(tmp_path / "out.json")])
        err = capsys.readouterr().err
        assert rc == EXIT_CONFIG and message in err and "Traceback" not in err
    assert not (tmp_path / "out.json").exists()


def test_edges_refuses_a_pair_of_two_sizes(motorcycle_files, tmp_path, capsys):
    folder, _ = motorcycle_files
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 120), np.uint8))
    rc = main(["edges", "--left", str(folder / "left.png"), "--right", str(small),
               *CALIBRATION, "--json", str(tmp_path / "out.json")])
    assert rc == EXIT_CONFIG and "differ in size" in capsys.readouterr().err


def test_front_end_benchmark_reports_every_step_and_combination():
    """The benchmark's figures (no timing is asserted: speed is for BENCHMARKS.md)."""
    from services.cli.bench.stereo_frontend import pair_figures
    from shared.method.stereo import RigCalibration
    from tests.method.stereo_pairs import rectangle, render_pair

    rig = RigCalibration(focal_px=500.0, cx_px=320.0, cy_px=240.0, baseline_m=0.12)
    quads = [rectangle((0.0, 0.0, 6.0), 12.0, 9.0, 0.0, 100.0),
             rectangle((0.2, 0.1, 2.0), 0.6, 0.8, 0.3, 200.0)]
    pair = render_pair(quads, rig, np.random.default_rng(0))
    figures = pair_figures(pair.left, pair.right, rig, repeats=1, num_disparities=64)
    for detector in ("lsd", "lsd_half", "hough"):
        assert figures[f"detect_{detector}_ms"] > 0 and figures[f"segments_{detector}"] >= 4
        for matcher in ("sgbm", "bm", "sgbm_half", "sgbm_half_match"):
            assert figures[f"front_end_{detector}_{matcher}_ms"] > 0
            assert 0 < figures[f"lifted_{detector}_{matcher}"] <= figures[f"segments_{detector}"]
