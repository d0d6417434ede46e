"""The settings of one recognition job (paper §3.2 steps 1, 3 and 4, and the trust test).

One frozen dataclass for every step's magnitudes, with units, so the position and scale votes
(:mod:`shared.method.recognition.position_hough`, :mod:`shared.method.recognition.scale_hough`) and the job
(:mod:`shared.method.recognition.job`) read the same values.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RecognitionParams:
    """Settings of one recognition job."""

    #: keep only this many of the longest scene lines
    max_scene_lines: int = 300
    #: use the labelled model lines whose label score is in this top fraction
    label_fraction: float = 0.7
    #: circular Gaussian endpoint error of a scene line (Fig. 5) [px]
    endpoint_sigma_px: float = 1.0
    #: pairs of labelled lines voting for the position (sampled when there are more)
    max_pairs: int = 3000
    min_pair_angle_deg: float = 20.0
    #: Hough grid: cell size and margin around the image (fraction of its size)
    hough_cell_px: float = 8.0
    hough_margin_frac: float = 0.5
    hough_radius_cells: int = 3
    #: floor / cap of a position vote's standard deviation [px]
    min_vote_sigma_px: float = 0.5
    max_vote_sigma_px: float = 40.0
    #: lines nearer the position than this carry no scale information [px]
    min_abs_d_px: float = 15.0
    #: scale Hough: log-bin width, window around the initial scale (factor), vote sigma floor
    scale_bin_log: float = 0.002
    scale_window: float = 1.3
    min_scale_sigma_log: float = 0.002
    #: rounds of position/scale again at the jointly refined scale
    refine_rounds: int = 1
    seed: int = 0
    #: Trust. A result is trusted with at least `min_lines` lines agreeing on the scale, a
    #: score margin (score − floor) / (1 − floor) of `min_margin` and a share `min_support`
    #: of the position votes in the peak; `confidence` ramps from the `unrelated_*` levels
    #: (0) to twice the distance to the thresholds (1). Measured on the synthetic views:
    #: unrelated scenes (other seeds, clean or paper noise) reach margins −0.04…0.24 and
    #: supports 0.07…0.39; the model's own scene (paper noise) from 1.2 m behind to 0.6 m
    #: ahead, 0.3 m aside or 10° turned gives margins 0.25…0.6 and supports 0.57…1.
    min_lines: int = 12
    min_margin: float = 0.2
    unrelated_margin: float = 0.1
    min_support: float = 0.45
    unrelated_support: float = 0.3
