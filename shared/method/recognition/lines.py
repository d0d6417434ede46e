"""Line geometry of the recognition (paper §3.2, step 3's model side; Fig. 4).

The model's *reference point* x_m is the robust centroid of its lines' pairwise
intersections; each model line keeps its signed perpendicular distance d_i to it (measured
along the left normal n = (−u_y, u_x) of the line's stored direction u, endpoint 1 → 2).
Also the line utilities the database and the votes share: directions, the K longest lines,
scaling about a centre (the scaled model database, Fig. 2) and clipping to the image.

Lines are ``(N, 4)`` x1, y1, x2, y2 px.
"""

from __future__ import annotations

import math

import numpy as np

from shared.method.geometry import clip_interval


def longest_lines(lines: np.ndarray, k: int) -> np.ndarray:
    """Indices (≤ k,) of the k longest lines, in their original order."""
    lines = np.asarray(lines, dtype=np.float64)
    if len(lines) <= k:
        return np.arange(len(lines))
    length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
    return np.sort(np.argpartition(-length, k - 1)[:k])


def unit_directions(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = lines[:, 2:] - lines[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    return d / np.maximum(length, 1e-12)[:, None], length


def signed_distances(lines: np.ndarray, point: np.ndarray) -> np.ndarray:
    """d_i = n_i · (point − p1_i), n_i the left normal of each line's stored direction (px)."""
    lines = np.asarray(lines, dtype=np.float64)
    u, _ = unit_directions(lines)
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)
    return np.einsum("ij,ij->i", n, np.asarray(point, dtype=np.float64) - lines[:, :2])


def _trimmed_mean(x: np.ndarray, w: np.ndarray, trim: float) -> float:
    """Weighted mean of x over its central weighted quantiles [trim, 1 − trim]."""
    order = np.argsort(x, kind="stable")
    xs, ws = x[order], w[order] / w.sum()
    hi = np.cumsum(ws)
    # each sample's weight inside the central window, fractional at its two ends (continuous)
    inside = np.clip(np.minimum(hi, 1.0 - trim) - np.maximum(hi - ws, trim), 0.0, None)
    return float(np.sum(xs * inside) / max(np.sum(inside), 1e-300))


def reference_point(
    lines: np.ndarray,
    image_size_px: tuple[int, int] = (640, 480),
    *,
    min_angle_deg: float = 20.0,
    margin_frac: float = 0.25,
    max_pairs: int = 20000,
    trim: float = 0.25,
) -> np.ndarray:
    """The model's reference point (2,) px: robust centroid of its lines' pairwise intersections.

    Only well-conditioned intersections count: the two lines at least `min_angle_deg` apart
    and the intersection inside the image grown by `margin_frac` on every side. The centroid
    is a coordinate-wise trimmed mean (the central 1 − 2·`trim` of the weight), weighted by the
    product of the two lines' lengths: robust to the far intersections of short lines, a line
    broken into fragments weighs what the whole line weighs (edge fragmentation is why the
    paper takes intersections at all), and, unlike a median, it does not jump between clusters
    of corners when a few lines change.
    Deterministic: with more pairs than `max_pairs` a fixed evenly spaced subset is used.
    Falls back to the length-weighted mean of midpoints when no pair qualifies.
    """
    lines = np.asarray(lines, dtype=np.float64)
    n = len(lines)
    if n == 0:
        return np.array([image_size_px[0] / 2.0, image_size_px[1] / 2.0])
    _, length = unit_directions(lines)
    i, j = np.triu_indices(n, 1)
    if i.size > max_pairs:
        pick = np.linspace(0, i.size - 1, max_pairs).astype(np.intp)
        i, j = i[pick], j[pick]
    x, ok = _intersect(lines[i], lines[j], 0.0, 0.0, math.sin(math.radians(min_angle_deg)))
    w, h = image_size_px
    mx, my = margin_frac * w, margin_frac * h
    ok &= (x[:, 0] > -mx) & (x[:, 0] < w + mx) & (x[:, 1] > -my) & (x[:, 1] < h + my)
    if not ok.any():
        mid = 0.5 * (lines[:, :2] + lines[:, 2:])
        return (mid * length[:, None]).sum(axis=0) / max(length.sum(), 1e-12)
    wt = length[i[ok]] * length[j[ok]]
    return np.array([_trimmed_mean(x[ok, 0], wt, trim), _trimmed_mean(x[ok, 1], wt, trim)])


def _intersect(
    l1: np.ndarray, l2: np.ndarray, off1: np.ndarray | float, off2: np.ndarray | float,
    min_sin: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Intersections (P, 2) of line pairs (P, 4) each shifted by off along its left normal;
    `ok` (P,) where |sin| of the angle between them is at least `min_sin`."""
    u1, _ = unit_directions(l1)
    u2, _ = unit_directions(l2)
    n1 = np.stack([-u1[:, 1], u1[:, 0]], axis=1)
    n2 = np.stack([-u2[:, 1], u2[:, 0]], axis=1)
    c1 = np.einsum("ij,ij->i", n1, l1[:, :2]) + off1
    c2 = np.einsum("ij,ij->i", n2, l2[:, :2]) + off2
    det = n1[:, 0] * n2[:, 1] - n1[:, 1] * n2[:, 0]  # = sin of the angle between them
    ok = np.abs(det) >= min_sin
    safe = np.where(ok, det, 1.0)
    x = (c1 * n2[:, 1] - c2 * n1[:, 1]) / safe
    y = (n1[:, 0] * c2 - n2[:, 0] * c1) / safe
    return np.stack([x, y], axis=1), ok


def scale_lines(lines: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """Lines (N, 4) scaled by `scale` about `centre` (2,)."""
    c = np.tile(np.asarray(centre, dtype=np.float64), 2)
    return c + scale * (np.asarray(lines, dtype=np.float64) - c)


def clip_lines(
    lines: np.ndarray, image_size_px: tuple[int, int], min_length_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Clip 2D lines (N, 4) to the image rectangle (Liang–Barsky); drop short ones.

    Returns the clipped lines (K, 4) (directions kept) and their indices (K,) into the input.
    """
    lines = np.asarray(lines, dtype=np.float64)
    w, h = image_size_px
    p0, d = lines[:, :2], lines[:, 2:] - lines[:, :2]
    # constraints: x >= 0, x <= w, y >= 0, y <= h as g0 + t dg >= 0
    g0 = np.stack([p0[:, 0], w - p0[:, 0], p0[:, 1], h - p0[:, 1]], axis=1)
    dg = np.stack([d[:, 0], -d[:, 0], d[:, 1], -d[:, 1]], axis=1)
    t_lo, t_hi = clip_interval(g0, dg)
    ok = t_hi > t_lo
    out = np.concatenate([p0 + t_lo[:, None] * d, p0 + t_hi[:, None] * d], axis=1)
    ok &= np.hypot(out[:, 2] - out[:, 0], out[:, 3] - out[:, 1]) >= min_length_px
    idx = np.flatnonzero(ok)
    return out[idx], idx
