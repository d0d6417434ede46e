"""The position Hough as it was before the faster accumulation, kept as the oracle of the new one.

`accumulator_reference` is the accumulation `shared.method.recognition.position_hough` had up to the
float32, padded-grid one: every vote accumulated as its Gaussian on a patch of float64 cells
with bounds tests (its 2×2 inverses now numpy's). `hough_position_reference` seeds the mean
shift at its peak cell and writes the mean shift as its fixed-point equation in matrix form,
x ← (Σ wᵢPᵢ)⁻¹ Σ wᵢPᵢμᵢ with numpy's solve, where the module under test unrolls the 2×2
algebra. `tests/method/test_position_hough.py` checks the new one against it. Nothing here imports the
code under test (only its vote type and settings): an oracle that did would agree with it by
construction.
"""

from __future__ import annotations

import math

import numpy as np

from shared.method.recognition.params import RecognitionParams
from shared.method.recognition.position_hough import PositionVotes


def _mahalanobis2(x: np.ndarray, mu: np.ndarray, inv: np.ndarray) -> np.ndarray:
    """(x − μᵢ)ᵀ Pᵢ (x − μᵢ) of every vote i (means (P, 2), inverse covariances (P, 2, 2))."""
    d = x - mu
    return np.einsum("ni,nij,nj->n", d, inv, d)


def _grid(
    votes: PositionVotes, image_size_px: tuple[int, int], params: RecognitionParams
) -> tuple[float, float, float, int, int, np.ndarray]:
    """Cell size, origin, cells and the mask of votes inside the grid."""
    w, h = image_size_px
    cell = params.hough_cell_px
    x0, y0 = -params.hough_margin_frac * w, -params.hough_margin_frac * h
    nx = int(math.ceil(w * (1 + 2 * params.hough_margin_frac) / cell))
    ny = int(math.ceil(h * (1 + 2 * params.hough_margin_frac) / cell))
    mu = votes.means
    inside = (mu[:, 0] > x0) & (mu[:, 0] < x0 + nx * cell) & (mu[:, 1] > y0) & (
        mu[:, 1] < y0 + ny * cell)
    return cell, x0, y0, nx, ny, inside


def accumulator_reference(
    votes: PositionVotes, image_size_px: tuple[int, int], params: RecognitionParams
) -> np.ndarray:
    """The Hough accumulator (ny, nx) of the votes inside the grid, as it was built."""
    cell, x0, y0, nx, ny, inside = _grid(votes, image_size_px, params)
    mu, cov = votes.means[inside], votes.covs[inside]
    cov_g = cov + (cell * cell / 4.0) * np.eye(2)
    inv_g = np.linalg.inv(cov_g)
    norm_g = 1.0 / (2 * math.pi * np.sqrt(np.linalg.det(cov_g)))
    sig = np.sqrt(np.maximum(cov_g[:, 0, 0], cov_g[:, 1, 1]))
    r = int(np.clip(math.ceil(3.0 * float(np.median(sig)) / cell), 1, params.hough_radius_cells))
    off = np.arange(-r, r + 1)
    grid_x, grid_y = np.meshgrid(off, off, indexing="xy")
    ox, oy = grid_x.ravel(), grid_y.ravel()
    cx = np.floor((mu[:, 0] - x0) / cell).astype(np.intp)
    cy = np.floor((mu[:, 1] - y0) / cell).astype(np.intp)
    gx = cx[:, None] + ox[None, :]
    gy = cy[:, None] + oy[None, :]
    px = x0 + (gx + 0.5) * cell - mu[:, :1]
    py = y0 + (gy + 0.5) * cell - mu[:, 1:]
    m2 = (inv_g[:, 0, 0, None] * px * px + 2 * inv_g[:, 0, 1, None] * px * py
          + inv_g[:, 1, 1, None] * py * py)
    valid = (gx >= 0) & (gx < nx) & (gy >= 0) & (gy < ny) & (m2 < 16.0)
    wts = norm_g[:, None] * np.exp(-0.5 * m2)
    acc = np.bincount((gy * nx + gx)[valid], weights=wts[valid], minlength=nx * ny)
    return acc.reshape(ny, nx)


def mean_shift_reference(
    x: np.ndarray, mu: np.ndarray, inv: np.ndarray, norm: np.ndarray, iterations: int = 30
) -> np.ndarray:
    """The mode (2,) px reached from `x` by mean shift on the mixture of the votes (means μᵢ,
    inverse covariances Pᵢ, normalisers nᵢ): x ← (Σ wᵢPᵢ)⁻¹ Σ wᵢPᵢμᵢ, wᵢ = nᵢ exp(−½ dᵢᵀPᵢdᵢ)
    the density of vote i at x, until a step is under 1e-4 px."""
    for _ in range(iterations):
        w = norm * np.exp(-0.5 * _mahalanobis2(x, mu, inv))
        a = np.einsum("n,nij->ij", w, inv)
        if w.sum() <= 0 or np.linalg.det(a) <= 0:  # no weight at x, or a singular system
            break
        x, x_before = np.linalg.solve(a, np.einsum("n,nij,nj->i", w, inv, mu)), x
        if np.linalg.norm(x - x_before) < 1e-4:
            break
    return x


def hough_position_reference(
    votes: PositionVotes, image_size_px: tuple[int, int], params: RecognitionParams
) -> tuple[np.ndarray, float]:
    """Peak (2,) px and support: the mean shift over the votes within Mahalanobis 6 of the
    accumulator's peak cell, from that cell; the share of all votes within Mahalanobis 3."""
    if len(votes.means) == 0:
        return np.array([np.nan, np.nan]), 0.0
    cell, x0, y0, nx, ny, inside = _grid(votes, image_size_px, params)
    if not inside.any():
        return np.array([np.nan, np.nan]), 0.0
    k = int(np.argmax(accumulator_reference(votes, image_size_px, params)))
    x = np.array([x0 + (k % nx + 0.5) * cell, y0 + (k // nx + 0.5) * cell])
    mu, cov = votes.means[inside], votes.covs[inside]
    inv = np.linalg.inv(cov)
    norm = 1.0 / (2 * math.pi * np.sqrt(np.linalg.det(cov)))
    near = _mahalanobis2(x, mu, inv) < 36.0
    x = mean_shift_reference(x, mu[near], inv[near], norm[near])
    m2 = _mahalanobis2(x, votes.means, np.linalg.inv(votes.covs))
    return x, float(np.mean(m2 < 9.0))
