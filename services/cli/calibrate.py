"""`stereonav calibrate`: a stereo rig calibrated and rectified from chessboard image pairs.

Pairs the sorted ``--left`` and ``--right`` files in order, runs
:func:`shared.method.stereo.calibration.calibrate_chessboard_pairs` and writes the
calibration as OpenCV YAML or XML (by the name of ``--out``); ``--rectified-dir`` also writes
every pair rectified, ready for `stereonav edges --calib`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2

from services.cli.edges import read_grey
from shared.method.stereo.calibration import calibrate_chessboard_pairs, rectify_pair
from shared.method.stereo.calibration_file import write_calibration


def parse_board(text: str) -> tuple[int, int]:
    """"9x6" -> (9, 6): the chessboard's inner corners, columns by rows."""
    try:
        cols, rows = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a board is COLSxROWS inner corners, e.g. 9x6, "
                                         f"not {text!r}") from None
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"a board needs at least 2 x 2 inner corners: {text}")
    return cols, rows


def cmd_calibrate(args: argparse.Namespace) -> int:
    lefts, rights = sorted(args.left), sorted(args.right)
    if len(lefts) != len(rights):
        raise ValueError(f"{len(lefts)} left images but {len(rights)} right ones: they pair "
                         "in sorted order")
    pairs = [(read_grey(a), read_grey(b)) for a, b in zip(lefts, rights, strict=True)]
    result = calibrate_chessboard_pairs(pairs, args.board, args.square_m)
    calib = result.calibration
    write_calibration(args.out, calib)
    rig = calib.rectified_rig()
    skipped = sorted(set(range(len(pairs))) - set(result.pairs_used))
    print(f"board found in both images of {len(result.pairs_used)} of {len(pairs)} pairs"
          + (f" (not in {', '.join(lefts[i].name for i in skipped)})" if skipped else ""))
    print(f"RMS reprojection error: stereo {calib.rms_px:.3f} px (left {result.left_rms_px:.3f}"
          f" px, right {result.right_rms_px:.3f} px)")
    print(f"rectified rig: focal {rig.focal_px:.2f} px, principal point ({rig.cx_px:.2f}, "
          f"{rig.cy_px:.2f}) px, baseline {rig.baseline_m * 1e3:.2f} mm, doffs "
          f"{rig.doffs_px:.2f} px, {math.degrees(float(cv2.norm(cv2.Rodrigues(calib.R)[0]))):.2f}"
          f" deg between the cameras")
    if args.rectified_dir:
        args.rectified_dir.mkdir(parents=True, exist_ok=True)
        for (left, right), a, b in zip(pairs, lefts, rights, strict=True):
            rl, rr = rectify_pair(left, right, calib)
            cv2.imwrite(str(args.rectified_dir / f"{a.stem}.png"), rl)
            cv2.imwrite(str(args.rectified_dir / f"{b.stem}.png"), rr)
        print(f"wrote {len(pairs)} rectified pairs into {args.rectified_dir}")
    print(f"wrote {args.out}")
    return 0


def add_calibrate_parser(sub: argparse._SubParsersAction) -> None:
    """The `calibrate` subcommand of `stereonav`."""
    c = sub.add_parser("calibrate", help="calibrate and rectify a stereo rig from chessboard "
                       "pairs (OpenCV YAML/XML out)")
    c.add_argument("--left", type=Path, nargs="+", required=True,
                   help="the left images (paired with --right in sorted order)")
    c.add_argument("--right", type=Path, nargs="+", required=True)
    c.add_argument("--board", type=parse_board, default=(9, 6), metavar="COLSxROWS",
                   help="inner corners of the chessboard (default 9x6)")
    c.add_argument("--square-m", type=float, default=0.025,
                   help="the side of a square (m, default 0.025)")
    c.add_argument("--out", type=Path, required=True, metavar="FILE.yml|FILE.xml")
    c.add_argument("--rectified-dir", type=Path, default=None, metavar="DIR",
                   help="also write every pair rectified (PNG) into DIR")
    c.set_defaults(func=cmd_calibrate)
