"""Step 4 of paper §3.2: the model scale by a 1D Hough of per-line scales.

p_i, the signed distance from x_s to the scene line labelled by model line i, over d_i gives
a per-line scale s_i = p_i / d_i (the paper's a_i = d_i / p_i is 1 / s_i); log s_i are
Gaussian votes in a 1D Hough space and the refined peak is the scale (:func:`hough_scale`).
The entry scale is quantised to the database spacing and a wrong s shifts the shifted-line
intersections of step 3, so position and scale are refined jointly by robust least squares
(n_k · x − s d_k = n_k · a_k, :func:`refine_position_scale`) before one more round.
"""

from __future__ import annotations

import math

import numpy as np

from shared.method.recognition.lines import unit_directions
from shared.method.recognition.params import RecognitionParams


def hough_scale(
    position_px: np.ndarray,
    scene_lines: np.ndarray,
    distances_px: np.ndarray,
    initial_scale: float,
    params: RecognitionParams,
) -> tuple[float, int, float, np.ndarray]:
    """The scale peak of the 1D Hough space of per-line scales s_i = p_i / d_i (log bins).

    scene_lines (n, 4) oriented along their model lines; distances_px (n,) the model's d_i.
    Each vote is a Gaussian in log s with σ = σ_p / |p_i|, σ_p the perpendicular error of the
    line at the foot of the position (endpoint σ interpolated along the line), floored.
    Returns (scale, votes used, share of them within 3σ of the peak, agreeing mask (n,)).
    """
    n = len(scene_lines)
    agree = np.zeros(n, dtype=bool)
    if n == 0 or not np.all(np.isfinite(position_px)):
        return initial_scale, 0, 0.0, agree
    u, length = unit_directions(scene_lines)
    nrm = np.stack([-u[:, 1], u[:, 0]], axis=1)
    rel = position_px - scene_lines[:, :2]
    p = np.einsum("ij,ij->i", nrm, rel)
    t = np.einsum("ij,ij->i", u, rel) / np.maximum(length, 1e-9)
    sigma_p = params.endpoint_sigma_px * np.sqrt((1 - t) ** 2 + t**2)
    use = (np.abs(distances_px) * initial_scale >= params.min_abs_d_px) & (
        p * distances_px > 0)
    log_s = np.full(n, np.nan)
    log_s[use] = np.log(p[use] / distances_px[use])
    half = math.log(params.scale_window)
    centre = math.log(initial_scale)
    use &= np.abs(np.nan_to_num(log_s, nan=1e9) - centre) <= half
    if not use.any():
        return initial_scale, 0, 0.0, agree
    v = log_s[use]
    sig = np.maximum(sigma_p[use] / np.abs(p[use]), params.min_scale_sigma_log)
    # step 1: Gaussian votes on log-scale bins
    nb = int(math.ceil(2 * half / params.scale_bin_log)) + 1
    bins = centre - half + params.scale_bin_log * np.arange(nb)
    sig_g = np.sqrt(sig**2 + params.scale_bin_log**2 / 4)
    dens = (np.exp(-0.5 * ((bins[:, None] - v[None, :]) / sig_g) ** 2) / sig_g).sum(axis=1)
    x = float(bins[int(np.argmax(dens))])
    # step 2: mean shift to the mixture's mode
    for _ in range(50):
        wv = np.exp(-0.5 * ((x - v) / sig) ** 2) / sig
        if wv.sum() <= 0:
            break
        x_new = float(np.sum(wv * v / sig**2) / np.sum(wv / sig**2))
        if abs(x_new - x) < 1e-7:
            x = x_new
            break
        x = x_new
    inlier = np.abs(v - x) < 3 * sig
    agree[np.flatnonzero(use)[inlier]] = True
    return math.exp(x), int(use.sum()), float(inlier.mean()), agree


def refine_position_scale(
    position_px: np.ndarray,
    scale: float,
    scene_lines: np.ndarray,
    distances_px: np.ndarray,
    params: RecognitionParams,
    iterations: int = 6,
) -> tuple[np.ndarray, float, np.ndarray]:
    """Joint robust least squares of position and scale from the Hough estimates.

    Each labelled line k gives one equation linear in (x, s): n_k · x − s d_k = n_k · a_k
    (the reference point lies s·d_k off the scene line). Solved by iteratively reweighted
    least squares with Tukey weights at 4σ_k, σ_k the line's perpendicular error at the foot of
    the position (as in :func:`hough_scale`). This removes the quantisation of the initial
    (entry) scale, which otherwise biases the pair intersections. Returns (position (2,),
    scale, inlier mask (n,)); the input unchanged when fewer than 3 lines are consistent.
    """
    n = len(scene_lines)
    if n < 3 or not np.all(np.isfinite(position_px)):
        return position_px, scale, np.zeros(n, dtype=bool)
    u, length = unit_directions(scene_lines)
    nrm = np.stack([-u[:, 1], u[:, 0]], axis=1)
    rhs = np.einsum("ij,ij->i", nrm, scene_lines[:, :2])
    a = np.concatenate([nrm, -distances_px[:, None]], axis=1)  # (n, 3)
    theta = np.array([position_px[0], position_px[1], scale])
    inl = np.zeros(n, dtype=bool)
    for _ in range(iterations):
        t = np.einsum("ij,ij->i", u, theta[:2] - scene_lines[:, :2]) / np.maximum(length, 1e-9)
        sig = params.endpoint_sigma_px * np.sqrt((1 - t) ** 2 + t**2) + params.min_vote_sigma_px
        res = (a @ theta - rhs) / sig
        wts = np.where(np.abs(res) < 4.0, (1 - (res / 4.0) ** 2) ** 2, 0.0) / sig**2
        inl = wts > 0
        if inl.sum() < 3:
            return position_px, scale, np.zeros(n, dtype=bool)
        aw = a * wts[:, None]
        m = a.T @ aw
        if np.linalg.cond(m) > 1e12:
            return position_px, scale, np.zeros(n, dtype=bool)
        new = np.linalg.solve(m, aw.T @ rhs)
        done = np.max(np.abs(new - theta) * np.array([1.0, 1.0, 1e3])) < 1e-6
        theta = new
        if done:
            break
    if not theta[2] > 0:
        return position_px, scale, np.zeros(n, dtype=bool)
    return theta[:2], float(theta[2]), inl
