"""Step 3 of paper §3.2: the model position x_s by a 2D Hough of error ellipses (Fig. 5).

For pairs of labelled, non-parallel scene lines, each is shifted by s·d_i (its model line's
signed distance to the reference point, at the scale s) and the two intersect: a vote for the
reference point, with a covariance propagated from circular Gaussian endpoint errors
(N⁻¹ diag(σ²((1 − t_k)² + t_k²)) N⁻ᵀ, :func:`position_votes`). The votes are Gaussian ellipses
in a 2D Hough space; its peak, refined by mean shift on the Gaussian mixture, is the model
position x_s (:func:`hough_position`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.method.recognition.lines import unit_directions
from shared.method.recognition.params import RecognitionParams


@dataclass(frozen=True)
class PositionVotes:
    """Position votes: means (P, 2) px and covariances (P, 2, 2) px²."""

    means: np.ndarray
    covs: np.ndarray


def position_votes(
    scene_lines: np.ndarray,
    offsets_px: np.ndarray,
    params: RecognitionParams,
    rng: np.random.Generator,
) -> PositionVotes:
    """Votes for the reference point from pairs of labelled scene lines (paper Fig. 5).

    scene_lines (n, 4): labelled scene lines oriented along their model lines; offsets_px (n,):
    s·d_i. Each sampled non-parallel pair is shifted by its offsets and intersected. Error
    propagation, exact to first order for circular Gaussian endpoint errors σ: moving the
    endpoints a, b of a line moves its normal equation n·x = c by (1 − t) n·da + t n·db at the
    intersection's foot t along the line, so with N = [n1; n2] the covariance is
    N⁻¹ diag(σ²((1 − t_k)² + t_k²)) N⁻ᵀ, floored at `min_vote_sigma_px`.
    """
    n = len(scene_lines)
    if n < 2:
        return PositionVotes(np.zeros((0, 2)), np.zeros((0, 2, 2)))
    n_all = n * (n - 1) // 2
    if n_all <= params.max_pairs:
        i, j = np.triu_indices(n, 1)
    else:
        draw = min(3 * params.max_pairs, n_all)
        i = rng.integers(0, n, draw)
        j = rng.integers(0, n - 1, draw)
        j = np.where(j >= i, j + 1, j)
    u, length = unit_directions(scene_lines)
    nrm = np.stack([-u[:, 1], u[:, 0]], axis=1)
    c = np.einsum("ij,ij->i", nrm, scene_lines[:, :2]) + offsets_px
    n1, n2 = nrm[i], nrm[j]
    det = n1[:, 0] * n2[:, 1] - n1[:, 1] * n2[:, 0]  # sin of the angle between the lines
    ok = np.abs(det) >= math.sin(math.radians(params.min_pair_angle_deg))
    i, j, n1, n2, det = i[ok], j[ok], n1[ok], n2[ok], det[ok]
    i, j, n1, n2, det = (v[: params.max_pairs] for v in (i, j, n1, n2, det))
    c1, c2 = c[i], c[j]
    x = np.stack([(c1 * n2[:, 1] - c2 * n1[:, 1]) / det,
                  (n1[:, 0] * c2 - n2[:, 0] * c1) / det], axis=1)
    # step: error ellipse of the intersection (Fig. 5)
    t1 = np.einsum("ij,ij->i", u[i], x - scene_lines[i, :2]) / length[i]
    t2 = np.einsum("ij,ij->i", u[j], x - scene_lines[j, :2]) / length[j]
    s2 = params.endpoint_sigma_px**2
    v1 = s2 * ((1 - t1) ** 2 + t1**2)
    v2 = s2 * ((1 - t2) ** 2 + t2**2)
    # N^-1 = [[n2y, -n1y], [-n2x, n1x]] / det
    inv = np.empty((len(x), 2, 2))
    inv[:, 0, 0], inv[:, 0, 1] = n2[:, 1] / det, -n1[:, 1] / det
    inv[:, 1, 0], inv[:, 1, 1] = -n2[:, 0] / det, n1[:, 0] / det
    cov = np.einsum("pik,pk,pjk->pij", inv, np.stack([v1, v2], axis=1), inv)
    cov += params.min_vote_sigma_px**2 * np.eye(2)
    tr, dt = cov[:, 0, 0] + cov[:, 1, 1], cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] ** 2
    major = 0.5 * tr + np.sqrt(np.maximum(0.25 * tr * tr - dt, 0.0))
    keep = major <= params.max_vote_sigma_px**2
    return PositionVotes(x[keep], cov[keep])


def _inv2(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses (P, 2, 2) and determinants (P,) of 2x2 covariances."""
    det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
    inv = np.empty_like(cov)
    inv[:, 0, 0], inv[:, 1, 1] = cov[:, 1, 1] / det, cov[:, 0, 0] / det
    inv[:, 0, 1], inv[:, 1, 0] = -cov[:, 0, 1] / det, -cov[:, 1, 0] / det
    return inv, det


def hough_grid(
    image_size_px: tuple[int, int], params: RecognitionParams
) -> tuple[float, float, float, int, int]:
    """The Hough grid: cell size, origin x0, y0 [px] and cells nx, ny (the image grown by the
    margin on every side)."""
    w, h = image_size_px
    cell = params.hough_cell_px
    x0, y0 = -params.hough_margin_frac * w, -params.hough_margin_frac * h
    nx = int(math.ceil(w * (1 + 2 * params.hough_margin_frac) / cell))
    ny = int(math.ceil(h * (1 + 2 * params.hough_margin_frac) / cell))
    return cell, x0, y0, nx, ny


def accumulate(
    means: np.ndarray, covs: np.ndarray, image_size_px: tuple[int, int],
    params: RecognitionParams,
) -> np.ndarray:
    """The Hough accumulator (ny, nx) float64 of votes whose means lie inside the grid.

    Each vote adds its Gaussian, widened by the cell size, at the centres of a patch of
    ±r cells round its own cell (r from the median vote width, at most
    `hough_radius_cells`), truncated at Mahalanobis 4. Computed in float32 from separable
    pieces — the x and y offsets of the patch columns and rows (P, 2r+1) combine into the
    quadratic form by broadcasting — on a grid padded by r cells, so no cell needs a bounds
    test; the padding is cut off at the end. Same cells, same weights as the float64 loop it
    replaced (tests/support/position_hough_reference.py) to float32 rounding: on recorded scenes of
    world 0 the peak cell is the same, 2.3× faster.
    """
    cell, x0, y0, nx, ny = hough_grid(image_size_px, params)
    f = np.float32
    cov_g = covs + (cell * cell / 4.0) * np.eye(2)
    inv_g, det_g = _inv2(cov_g)
    norm_g = (1.0 / (2 * math.pi * np.sqrt(det_g))).astype(f)
    sig = np.sqrt(np.maximum(cov_g[:, 0, 0], cov_g[:, 1, 1]))
    r = int(np.clip(math.ceil(3.0 * float(np.median(sig)) / cell), 1, params.hough_radius_cells))
    cx = np.floor((means[:, 0] - x0) / cell).astype(np.intp)
    cy = np.floor((means[:, 1] - y0) / cell).astype(np.intp)
    off = np.arange(-r, r + 1)
    px = (x0 + (cx[:, None] + off + 0.5) * cell - means[:, :1]).astype(f)  # (P, K) columns
    py = (y0 + (cy[:, None] + off + 0.5) * cell - means[:, 1:]).astype(f)  # (P, K) rows
    qx = inv_g[:, 0, 0, None].astype(f) * px * px
    qy = inv_g[:, 1, 1, None].astype(f) * py * py
    bxy = (2.0 * inv_g[:, 0, 1, None]).astype(f) * py
    m2 = qy[:, :, None] + qx[:, None, :] + bxy[:, :, None] * px[:, None, :]  # (P, K, K)
    wts = np.exp(f(-0.5) * m2)
    wts *= norm_g[:, None, None]
    wts[m2 >= 16.0] = 0.0
    pnx = nx + 2 * r
    patch = (off[:, None] * pnx + off[None, :]).ravel()
    idx = ((cy + r) * pnx + cx + r)[:, None] + patch[None, :]
    acc = np.bincount(idx.ravel(), weights=wts.ravel(), minlength=(ny + 2 * r) * pnx)
    return acc.reshape(ny + 2 * r, pnx)[r:r + ny, r:r + nx]


def mean_shift(
    x: np.ndarray, means: np.ndarray, inv: np.ndarray, norm: np.ndarray,
    iterations: int = 30,
) -> np.ndarray:
    """The mode (2,) px of the Gaussian mixture (means, inverse covariances, normalisers)
    reached by mean shift from `x`, over the votes within Mahalanobis 6 of `x`."""
    ia, ib, ic = inv[:, 0, 0], inv[:, 0, 1], inv[:, 1, 1]
    dx, dy = x[0] - means[:, 0], x[1] - means[:, 1]
    near = np.flatnonzero(ia * dx * dx + 2.0 * ib * dx * dy + ic * dy * dy < 36.0)
    na, nb, nc, nn = ia[near], ib[near], ic[near], norm[near]
    mx, my = means[near, 0], means[near, 1]
    pmx, pmy = na * mx + nb * my, nb * mx + nc * my  # P μ per vote
    for _ in range(iterations):
        dx, dy = x[0] - mx, x[1] - my
        wv = nn * np.exp(-0.5 * (na * dx * dx + 2.0 * nb * dx * dy + nc * dy * dy))
        if wv.sum() <= 0:
            break
        a11, a12, a22 = wv @ na, wv @ nb, wv @ nc
        r1, r2 = wv @ pmx, wv @ pmy
        den = a11 * a22 - a12 * a12
        if den <= 0:
            break
        x_new = np.array([(a22 * r1 - a12 * r2) / den, (a11 * r2 - a12 * r1) / den])
        step = float(np.hypot(*(x_new - x)))
        x = x_new
        if step < 1e-4:
            break
    return x


def hough_position(
    votes: PositionVotes, image_size_px: tuple[int, int], params: RecognitionParams
) -> tuple[np.ndarray, float]:
    """Peak (2,) px of the Gaussian-ellipse Hough space, sub-cell refined, and its support
    (share of votes within Mahalanobis 3 of it).

    The peak cell of the accumulator (:func:`accumulate`) seeds a mean shift on the exact
    Gaussian mixture, whose fixed point is the mixture's mode. (Seeding the job's second
    round with the first round's peak instead, to skip its accumulator, was measured and
    dropped: on recorded scenes of world 0 a third of the second rounds move to another
    mode, up to 15 px away, when the refined scale sharpens the votes.)
    """
    if len(votes.means) == 0:
        return np.array([np.nan, np.nan]), 0.0
    cell, x0, y0, nx, ny = hough_grid(image_size_px, params)
    mu_all = votes.means
    inside = (mu_all[:, 0] > x0) & (mu_all[:, 0] < x0 + nx * cell) & (mu_all[:, 1] > y0) & (
        mu_all[:, 1] < y0 + ny * cell)
    if not inside.any():
        return np.array([np.nan, np.nan]), 0.0
    mu = mu_all[inside]
    inv_all, det_all = _inv2(votes.covs)
    # step 1: accumulate every vote as a Gaussian ellipse on a patch of cells
    k = int(np.argmax(accumulate(mu, votes.covs[inside], image_size_px, params)))
    x = np.array([x0 + (k % nx + 0.5) * cell, y0 + (k // nx + 0.5) * cell])
    # step 2: mean shift on the exact mixture from the peak cell (its fixed point is the mode)
    norm = 1.0 / (2 * math.pi * np.sqrt(det_all[inside]))
    x = mean_shift(x, mu, inv_all[inside], norm)
    # support: the share of ALL votes (outside the grid too) within Mahalanobis 3
    d = x - mu_all
    m2 = (inv_all[:, 0, 0] * d[:, 0] ** 2 + 2.0 * inv_all[:, 0, 1] * d[:, 0] * d[:, 1]
          + inv_all[:, 1, 1] * d[:, 1] ** 2)
    return x, float(np.mean(m2 < 9.0))
