"""One recognition job: a sampled scene against one scaled model database (paper §3.2).

Paper steps, as DESIGN §4 mends them:

1. **Scene line labelling** against a *scaled model database* (Fig. 2): the 2D model lines
   scaled about the model's reference point over a scale range, consecutive entries spaced
   geometrically where their mutual score falls to a border. Every entry's sqrt-PGHs are
   stacked, so one GEMM scores every scene line against every model line of every entry. The
   score of an entry is the mean over its model lines of the best Bhattacharyya coefficient
   over the scene lines; each model line is labelled with that best scene line. The best entry
   gives the initial scale.
2. (Out-of-plane orientation: three jobs at three model view angles; see
   :mod:`shared.local_navigation`. A database is built per model view angle.)
3. **Model position**: the model's *reference point* is the robust centroid of the model
   lines' pairwise intersections; each model line keeps its signed perpendicular distance
   d_i to it. For pairs of labelled, non-parallel scene lines, each is shifted by s·d_i and the
   two intersect: a vote for the reference point with a covariance propagated from circular
   Gaussian endpoint errors (Fig. 5). The votes are Gaussian ellipses in a 2D Hough space;
   its peak, refined by mean shift on the Gaussian mixture, is the model position x_s.
4. **Model scale**: p_i, the signed distance from x_s to the scene line labelled by model
   line i, over d_i gives a per-line scale s_i = p_i / d_i (the paper's a_i = d_i / p_i is
   1 / s_i); log s_i are Gaussian votes in a 1D Hough space; the refined peak is the scale.
   Position and scale are iterated once more with the refined scale (the entry scale is
   quantised to the database spacing, and a wrong s shifts the shifted-line intersections).

Conventions. Lines are ``(N, 4)`` x1, y1, x2, y2 px; d_i is measured along the left normal
``n = (-u_y, u_x)`` of the model line's *stored* direction u (endpoint 1 → 2). A labelled
scene line is oriented along its model line before it is used (the in-plane rotation between
a model view and a scene is small), so no canonical wrap can flip a sign. ``scale`` is the
size of the scene over the size of the model: > 1 when the robot is nearer than the node.

Everything here is pure: numpy in, frozen dataclasses out; randomness comes in as a Generator
or from ``RecognitionParams.seed``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from shared import pgh
from shared.camera import StereoRig, project_points
from shared.perturbation import PerturbationProfile, perturb_lines

# ------------------------------------------------------------------------------------------
# Geometry helpers: projection with clipping, model rotation, line utilities
# ------------------------------------------------------------------------------------------


def clip_to_view(segments_cam: np.ndarray, rig: StereoRig) -> tuple[np.ndarray, np.ndarray]:
    """Clip camera-frame segments (N, 2, 3) m to the view frustum of the rig.

    Exact Liang–Barsky in 3D against the near plane and the four planes through the camera
    centre and the image border (each a half-space linear in the point, so linear along a
    segment). Returns the clipped segments (K, 2, 3) and their indices (K,) into the input.
    """
    seg = np.asarray(segments_cam, dtype=np.float64).reshape(-1, 2, 3)
    p0, p1 = seg[:, 0], seg[:, 1]
    w, h = float(rig.width_px), float(rig.height_px)
    # half-spaces g(p) = c · p + c0 >= 0 in camera coordinates
    planes = np.array(
        [
            [0.0, 0.0, 1.0, -rig.near_m],
            [rig.fx_px, 0.0, rig.cx_px, 0.0],  # u >= 0
            [-rig.fx_px, 0.0, w - rig.cx_px, 0.0],  # u <= W
            [0.0, rig.fy_px, rig.cy_px, 0.0],  # v >= 0
            [0.0, -rig.fy_px, h - rig.cy_px, 0.0],  # v <= H
        ]
    )
    g0 = p0 @ planes[:, :3].T + planes[:, 3]  # (N, 5)
    dg = p1 @ planes[:, :3].T + planes[:, 3] - g0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -g0 / dg
    t_lo = np.max(np.where(dg > 0, t, 0.0), axis=1, initial=0.0)
    t_hi = np.min(np.where(dg < 0, t, 1.0), axis=1, initial=1.0)
    ok = (t_hi > t_lo) & ~np.any((dg == 0) & (g0 < 0), axis=1)
    idx = np.flatnonzero(ok)
    d = p1[idx] - p0[idx]
    out = np.stack([p0[idx] + t_lo[idx, None] * d, p0[idx] + t_hi[idx, None] * d], axis=1)
    return out, idx


def project_segments(
    segments_cam: np.ndarray, rig: StereoRig, min_length_px: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Clip camera-frame segments (N, 2, 3) m to the view (:func:`clip_to_view`) and project.

    Returns lines (K, 4) px and index (K,) into the input; lines shorter than `min_length_px`
    (default: the rig's) are dropped.
    """
    min_len = rig.min_length_px if min_length_px is None else min_length_px
    clipped, idx = clip_to_view(segments_cam, rig)
    if idx.size == 0:
        return np.zeros((0, 4)), idx
    uv = project_points(clipped, rig).reshape(-1, 4)
    keep = np.hypot(uv[:, 2] - uv[:, 0], uv[:, 3] - uv[:, 1]) >= min_len
    return uv[keep], idx[keep]


def rotate_model(segments_cam: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotate a 3D model (N, 2, 3) about the vertical axis through its 3D centroid.

    The vertical axis is camera −y (world z, up); a positive angle turns the model
    counter-clockwise seen from above (its forward side towards camera −x). Seeing the model
    so rotated is (to first order) seeing the scene from a camera orbited clockwise about the
    centroid: displaced to the robot's LEFT by ≈ depth·angle and turned right to face it.
    """
    seg = np.asarray(segments_cam, dtype=np.float64)
    if seg.size == 0:
        return seg.reshape(0, 2, 3)
    centre = seg.reshape(-1, 3).mean(axis=0)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    # rotation about -y by +angle: x' = x c - z s, z' = x s + z c
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    return (seg - centre) @ rot.T + centre


def model_view(
    segments_cam: np.ndarray, angle_deg: float, rig: StereoRig | None = None
) -> np.ndarray:
    """The 2D lines (K, 4) px of a 3D model rotated out of plane by `angle_deg`, reprojected
    with the nominal rig, clipped to the image and the near plane, short lines dropped."""
    rig = rig or StereoRig()
    lines, _ = project_segments(rotate_model(segments_cam, math.radians(angle_deg)), rig)
    return lines


def longest_lines(lines: np.ndarray, k: int) -> np.ndarray:
    """Indices (≤ k,) of the k longest lines, in their original order."""
    lines = np.asarray(lines, dtype=np.float64)
    if len(lines) <= k:
        return np.arange(len(lines))
    length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
    return np.sort(np.argpartition(-length, k - 1)[:k])


def _directions(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = lines[:, 2:] - lines[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    return d / np.maximum(length, 1e-12)[:, None], length


def signed_distances(lines: np.ndarray, point: np.ndarray) -> np.ndarray:
    """d_i = n_i · (point − p1_i), n_i the left normal of each line's stored direction (px)."""
    lines = np.asarray(lines, dtype=np.float64)
    u, _ = _directions(lines)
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
    _, length = _directions(lines)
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
    u1, _ = _directions(l1)
    u2, _ = _directions(l2)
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
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -g0 / dg
    t_lo = np.max(np.where(dg > 0, t, 0.0), axis=1, initial=0.0)
    t_hi = np.min(np.where(dg < 0, t, 1.0), axis=1, initial=1.0)
    ok = (t_hi > t_lo) & ~np.any((dg == 0) & (g0 < 0), axis=1)
    out = np.concatenate([p0 + t_lo[:, None] * d, p0 + t_hi[:, None] * d], axis=1)
    ok &= np.hypot(out[:, 2] - out[:, 0], out[:, 3] - out[:, 1]) >= min_length_px
    idx = np.flatnonzero(ok)
    return out[idx], idx


# ------------------------------------------------------------------------------------------
# Step 1: the scaled model database
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PGHParams:
    """PGH settings shared by a database and the scenes matched against it (DESIGN §4)."""

    angle_bins: int = 16
    dist_bins: int = 32
    d_max_px: float = 150.0
    blur: tuple[float, float] | None = None

    def sqrt_pgh(self, lines: np.ndarray) -> np.ndarray:
        """sqrt-PGHs (N, A·D) float32 of a line set (N, 4) px."""
        if len(lines) == 0:
            return np.zeros((0, self.angle_bins * self.dist_bins), np.float32)
        h = pgh.pairwise_histograms(
            lines, angle_bins=self.angle_bins, dist_bins=self.dist_bins,
            d_max_px=self.d_max_px, blur=self.blur,
        )
        return pgh.sqrt_histograms(h)


@dataclass(frozen=True)
class DatabaseParams:
    """How a scaled model database is built (paper Fig. 2)."""

    pgh: PGHParams = field(default_factory=PGHParams)
    scale_min: float = 0.5
    scale_max: float = 2.0
    #: ratio between consecutive entries; None: measured where the mutual score meets
    #: `border`. 1.10 measured: the floor-relative half-way border gives 1.05–1.18 (median
    #: ≈ 1.10) on views of the generated world, the paper's 0.9 gives 1.05–1.14; the scale at
    #: the node (s ≈ 1) came out with σ 0.1–0.3 % and no bias beyond 0.1 % for any spacing
    #: 1.06–1.2 (the joint refinement frees the estimate from the grid), and each entry costs
    #: one block of the GEMM
    scale_ratio: float | None = 1.10
    #: absolute mutual-score border (the paper's 0.9); None: floor + border_frac·(1 − floor)
    border: float | None = None
    border_frac: float = 0.5
    #: keep only this many of the longest model lines (bounds the GEMM). Measured on views of
    #: the generated world (paper noise): 300 → σ of the out-of-plane vertex 0.05°, 200 →
    #: 0.16°, 150 → 1.3°; the job time hardly changes (23 → 19 ms), so keep 300
    max_lines: int = 300
    min_length_px: float = 10.0
    #: unrelated-scene draws used to measure the score floor
    floor_draws: int = 2
    #: noise-matched histograms: average over this many perturbed renders (0: clean). Off by
    #: default: the model is itself a noisy capture, and averaging more noise into it flattened
    #: the out-of-plane curve (vertex σ 0.2 → 0.4–0.5° on the synthetic views)
    noise_renders: int = 0


@dataclass(frozen=True)
class ScaledModelDatabase:
    """The stacked sqrt-PGHs of every scale entry of one model view (one out-of-plane angle).

    base_lines (N, 4) px: the model view's lines (the K longest); reference_px (2,);
    distances_px (N,): d_i of each base line. Entry e holds base lines `line_of[entry_of == e]`
    scaled by `scales[e]` about the reference point and clipped to the image;
    sqrt_pgh (M, A·D) float32 stacks every entry's rows. `floor` is the best-entry score of
    unrelated scenes (the model's lines displaced at random), the level a match must beat.
    """

    angle_deg: float
    image_size_px: tuple[int, int]
    pgh: PGHParams
    base_lines: np.ndarray
    reference_px: np.ndarray
    distances_px: np.ndarray
    scales: np.ndarray
    sqrt_pgh: np.ndarray
    entry_of: np.ndarray
    line_of: np.ndarray
    entry_lines: np.ndarray  # (M, 4) the scaled, clipped lines of every entry, stacked
    floor: float

    @property
    def n_entries(self) -> int:
        return int(len(self.scales))

    def as_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["pgh"] = asdict(self.pgh)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ScaledModelDatabase:
        d = dict(d)
        p = dict(d["pgh"])
        if p.get("blur") is not None:
            p["blur"] = tuple(p["blur"])
        d["pgh"] = PGHParams(**p)
        d["image_size_px"] = tuple(d["image_size_px"])
        for k in ("base_lines", "reference_px", "distances_px", "scales", "entry_lines"):
            d[k] = np.asarray(d[k], dtype=np.float64)
        d["sqrt_pgh"] = np.asarray(d["sqrt_pgh"], dtype=np.float32)
        d["entry_of"] = np.asarray(d["entry_of"], dtype=np.intp)
        d["line_of"] = np.asarray(d["line_of"], dtype=np.intp)
        return ScaledModelDatabase(**d)


def _entry_scores(
    b: np.ndarray, entry_of: np.ndarray, n_entries: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From the (Ns, M) score matrix: per-entry mean best score (E,), best score (M,) and label
    (M,) of every database row."""
    labels = b.argmax(axis=0)
    best = b[labels, np.arange(b.shape[1])]
    counts = np.bincount(entry_of, minlength=n_entries)
    sums = np.bincount(entry_of, weights=best, minlength=n_entries)
    return sums / np.maximum(counts, 1), best, labels


def _mean_best(scene_sqrt: np.ndarray, model_sqrt: np.ndarray) -> float:
    """Mean over model rows of the best score over the scene rows."""
    if len(scene_sqrt) == 0 or len(model_sqrt) == 0:
        return 0.0
    return float(pgh.bhattacharyya_from_sqrt(scene_sqrt, model_sqrt).max(axis=0).mean())


def _noise_matched_sqrt(
    lines: np.ndarray, p: PGHParams, profile: PerturbationProfile, renders: int,
    rng: np.random.Generator, min_length_px: float,
) -> np.ndarray:
    """sqrt of each line's histogram averaged over `renders` perturbed renders of the set.

    The pieces of a perturbed line (fragments, split halves) each give a histogram of the
    perturbed set; their mean is the line's histogram in that render. A line lost in every
    render keeps its clean histogram.
    """
    n = len(lines)
    a, d = p.angle_bins, p.dist_bins
    acc = np.zeros((n, a * d))
    cnt = np.zeros(n)
    for _ in range(renders):
        pert = perturb_lines(lines, profile, rng)
        seg = pert.lines_px
        keep = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) >= min_length_px
        seg, src = seg[keep], pert.source_index[keep]
        if len(seg) == 0:
            continue
        h = pgh.pairwise_histograms(
            seg, angle_bins=a, dist_bins=d, d_max_px=p.d_max_px, blur=p.blur
        ).reshape(len(seg), -1)
        per = np.zeros((n, a * d))
        np.add.at(per, src, h)
        k = np.bincount(src, minlength=n)
        has = k > 0
        acc[has] += per[has] / k[has, None]
        cnt[has] += 1
    clean = pgh.pairwise_histograms(
        lines, angle_bins=a, dist_bins=d, d_max_px=p.d_max_px, blur=p.blur
    ).reshape(n, -1)
    hist = np.where(cnt[:, None] > 0, acc / np.maximum(cnt, 1)[:, None], clean)
    return pgh.sqrt_histograms(hist)


def unrelated_lines(
    lines: np.ndarray, image_size_px: tuple[int, int], rng: np.random.Generator
) -> np.ndarray:
    """An unrelated scene of the same kind: every line keeps its length and direction but is
    moved to a random place in the image (the structure between lines is destroyed)."""
    lines = np.asarray(lines, dtype=np.float64)
    w, h = image_size_px
    d = lines[:, 2:] - lines[:, :2]
    lo = np.maximum(-np.minimum(d, 0), 0)
    hi = np.maximum(np.array([w, h]) - np.maximum(d, 0), lo + 1)
    p = rng.uniform(lo, hi)
    return np.concatenate([p, p + d], axis=1)


def measure_scale_ratio(
    lines: np.ndarray, reference_px: np.ndarray, border: float, p: PGHParams,
    image_size_px: tuple[int, int], min_length_px: float = 10.0, iterations: int = 8,
) -> float:
    """The entry spacing r (> 1) at which the mutual score of the model at scale 1 and at
    scale r falls to `border` (bisection in log r over [1.005, 2]). Measured once at scale 1
    and applied geometrically over the range (the score decay depends mostly on the ratio)."""
    ref_sqrt = p.sqrt_pgh(lines)

    def score(r: float) -> float:
        scaled, _ = clip_lines(scale_lines(lines, reference_px, r), image_size_px, min_length_px)
        return _mean_best(p.sqrt_pgh(scaled), ref_sqrt)

    lo, hi = math.log(1.005), math.log(2.0)
    if score(math.exp(hi)) >= border:
        return 2.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if score(math.exp(mid)) >= border:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def build_database(
    model_lines_px: np.ndarray,
    params: DatabaseParams | None = None,
    *,
    angle_deg: float = 0.0,
    image_size_px: tuple[int, int] = (640, 480),
    rng: np.random.Generator | None = None,
    profile: PerturbationProfile | None = None,
) -> ScaledModelDatabase:
    """The scaled model database of one 2D model view (paper Fig. 2).

    model_lines_px: (N, 4) px. `rng` draws the floor's unrelated scenes and, with
    `params.noise_renders` > 0 and a `profile`, the noise-matched renders (default: a fixed
    seed, so a database is reproducible). Entry scales are geometric, s_k = r^k with 1 among
    them, over [scale_min, scale_max].
    """
    params = params or DatabaseParams()
    rng = rng if rng is not None else np.random.default_rng(0)
    p = params.pgh
    lines = np.asarray(model_lines_px, dtype=np.float64)
    lines = lines[longest_lines(lines, params.max_lines)]
    ref = reference_point(lines, image_size_px)
    dist = signed_distances(lines, ref)

    def entry_sqrt(entry: np.ndarray) -> np.ndarray:
        if params.noise_renders > 0 and profile is not None:
            return _noise_matched_sqrt(
                entry, p, profile, params.noise_renders, rng, params.min_length_px
            )
        return p.sqrt_pgh(entry)

    # the floor: unrelated scenes matched against the unscaled model
    base_sqrt = p.sqrt_pgh(lines)
    floors = [
        _mean_best(p.sqrt_pgh(unrelated_lines(lines, image_size_px, rng)), base_sqrt)
        for _ in range(params.floor_draws)
    ]
    floor = float(np.mean(floors)) if floors else 0.0

    # entry spacing: fixed, or where neighbours' mutual score meets the border
    ratio = params.scale_ratio
    if ratio is None:
        border = params.border if params.border is not None else (
            floor + params.border_frac * (1.0 - floor)
        )
        ratio = measure_scale_ratio(lines, ref, border, p, image_size_px, params.min_length_px)
    k_lo = math.ceil(math.log(params.scale_min) / math.log(ratio) - 1e-9)
    k_hi = math.floor(math.log(params.scale_max) / math.log(ratio) + 1e-9)
    scales = ratio ** np.arange(k_lo, k_hi + 1, dtype=np.float64)

    sq: list[np.ndarray] = []
    entry_of: list[np.ndarray] = []
    line_of: list[np.ndarray] = []
    entry_lines: list[np.ndarray] = []
    kept_scales: list[float] = []
    for s in scales:
        scaled, idx = clip_lines(scale_lines(lines, ref, s), image_size_px, params.min_length_px)
        if len(idx) < 2:
            continue
        e = len(kept_scales)
        kept_scales.append(s)
        sq.append(base_sqrt if (s == 1.0 and len(idx) == len(lines) and
                                not (params.noise_renders and profile)) else entry_sqrt(scaled))
        entry_of.append(np.full(len(idx), e, dtype=np.intp))
        line_of.append(idx)
        entry_lines.append(scaled)
    a_d = p.angle_bins * p.dist_bins
    return ScaledModelDatabase(
        angle_deg=float(angle_deg),
        image_size_px=(int(image_size_px[0]), int(image_size_px[1])),
        pgh=p,
        base_lines=lines,
        reference_px=ref,
        distances_px=dist,
        scales=np.asarray(kept_scales, dtype=np.float64),
        sqrt_pgh=np.concatenate(sq) if sq else np.zeros((0, a_d), np.float32),
        entry_of=np.concatenate(entry_of) if entry_of else np.zeros(0, np.intp),
        line_of=np.concatenate(line_of) if line_of else np.zeros(0, np.intp),
        entry_lines=np.concatenate(entry_lines) if entry_lines else np.zeros((0, 4)),
        floor=floor,
    )


def build_model_database(
    segments_cam: np.ndarray,
    angle_deg: float,
    params: DatabaseParams | None = None,
    *,
    rig: StereoRig | None = None,
    rng: np.random.Generator | None = None,
    profile: PerturbationProfile | None = None,
) -> ScaledModelDatabase:
    """The database of a 3D stereo edge model (N, 2, 3) seen at out-of-plane `angle_deg`."""
    rig = rig or StereoRig()
    return build_database(
        model_view(segments_cam, angle_deg, rig), params, angle_deg=angle_deg,
        image_size_px=(rig.width_px, rig.height_px), rng=rng, profile=profile,
    )


# ------------------------------------------------------------------------------------------
# Steps 3-4: position (2D Hough of error ellipses) and scale (1D Hough)
# ------------------------------------------------------------------------------------------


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


@dataclass(frozen=True)
class PreparedScene:
    """A scene ready to match: its K longest lines (with indices into the full scene) and their
    sqrt-PGHs. Prepare once, run the three angle jobs on it."""

    lines: np.ndarray  # (K, 4) px
    index: np.ndarray  # (K,) into the scene given
    sqrt_pgh: np.ndarray  # (K, A·D) float32
    pgh: PGHParams


def prepare_scene(
    scene_lines_px: np.ndarray, pgh_params: PGHParams, max_lines: int = 300
) -> PreparedScene:
    lines = np.asarray(scene_lines_px, dtype=np.float64).reshape(-1, 4)
    idx = longest_lines(lines, max_lines)
    kept = lines[idx]
    return PreparedScene(kept, idx, pgh_params.sqrt_pgh(kept), pgh_params)


@dataclass(frozen=True)
class RecognitionResult:
    """What one job (one scene vs one model database at one angle) found.

    Scores: `entry_scores` (E,) over `entry_scales` (E,); `score` the best (the b of the
    out-of-plane step). Labels: `model_lines` (n,) base-line indices of the best entry,
    `scene_lines` (n,) their labels as indices into the scene given, `label_scores` (n,).
    `position_px` x_s and `model_reference_px` x_m (image px); `scale` scene/model size
    (1 / the paper's a_p), `initial_scale` the best entry's. `n_lines` labelled lines whose
    scale vote agrees with the peak; `position_support` / `scale_support` shares of votes in
    the peaks; `margin` (score − floor) / (1 − floor). `confidence` ∈ [0, 1] and `trusted`
    say whether to act on it.
    """

    angle_deg: float
    entry_scales: np.ndarray
    entry_scores: np.ndarray
    best_entry: int
    score: float
    floor: float
    margin: float
    model_lines: np.ndarray
    scene_lines: np.ndarray
    label_scores: np.ndarray
    initial_scale: float
    scale: float
    position_px: np.ndarray
    model_reference_px: np.ndarray
    n_position_votes: int
    position_support: float
    n_scale_votes: int
    scale_support: float
    n_lines: int
    confidence: float
    trusted: bool

    @property
    def dx_px(self) -> float:
        """x_m − x_s: image offset of the model reference point from where the scene has it."""
        return float(self.model_reference_px[0] - self.position_px[0])

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (numpy arrays kept) for a message codec."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> RecognitionResult:
        d = dict(d)
        for k in ("entry_scales", "entry_scores", "label_scores", "position_px",
                  "model_reference_px"):
            d[k] = np.asarray(d[k], dtype=np.float64)
        for k in ("model_lines", "scene_lines"):
            d[k] = np.asarray(d[k], dtype=np.intp)
        for k in ("angle_deg", "score", "floor", "margin", "initial_scale", "scale",
                  "position_support", "scale_support", "confidence"):
            d[k] = float(d[k])
        for k in ("best_entry", "n_position_votes", "n_scale_votes", "n_lines"):
            d[k] = int(d[k])
        d["trusted"] = bool(d["trusted"])
        return RecognitionResult(**d)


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
    u, length = _directions(scene_lines)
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


def hough_position(
    votes: PositionVotes, image_size_px: tuple[int, int], params: RecognitionParams
) -> tuple[np.ndarray, float]:
    """Peak (2,) px of the Gaussian-ellipse Hough space, sub-cell refined, and its support
    (share of votes within Mahalanobis 3 of it).

    Each vote is accumulated as its Gaussian (widened by the cell size, truncated to a patch
    of ±`hough_radius_cells` and Mahalanobis 4); the peak cell seeds a mean shift on the exact
    Gaussian mixture, whose fixed point is the mixture's mode.
    """
    w, h = image_size_px
    if len(votes.means) == 0:
        return np.array([np.nan, np.nan]), 0.0
    cell = params.hough_cell_px
    x0, y0 = -params.hough_margin_frac * w, -params.hough_margin_frac * h
    nx = int(math.ceil(w * (1 + 2 * params.hough_margin_frac) / cell))
    ny = int(math.ceil(h * (1 + 2 * params.hough_margin_frac) / cell))
    mu = votes.means
    inside = (mu[:, 0] > x0) & (mu[:, 0] < x0 + nx * cell) & (mu[:, 1] > y0) & (
        mu[:, 1] < y0 + ny * cell)
    if not inside.any():
        return np.array([np.nan, np.nan]), 0.0
    mu, cov = mu[inside], votes.covs[inside]
    # step 1: accumulate every vote as a Gaussian ellipse on a patch of cells
    cov_g = cov + (cell * cell / 4.0) * np.eye(2)
    inv_g, det_g = _inv2(cov_g)
    norm_g = 1.0 / (2 * math.pi * np.sqrt(det_g))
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
    k = int(np.argmax(acc))
    x = np.array([x0 + (k % nx + 0.5) * cell, y0 + (k // nx + 0.5) * cell])
    # step 2: mean shift on the exact mixture from the peak cell (its fixed point is the mode)
    inv, det = _inv2(cov)
    ia, ib, ic = inv[:, 0, 0], inv[:, 0, 1], inv[:, 1, 1]
    norm = 1.0 / (2 * math.pi * np.sqrt(det))

    def mahalanobis2(x: np.ndarray, sel: np.ndarray | slice = slice(None)) -> np.ndarray:
        dx, dy = x[0] - mu[sel, 0], x[1] - mu[sel, 1]
        return ia[sel] * dx * dx + 2.0 * ib[sel] * dx * dy + ic[sel] * dy * dy

    near = np.flatnonzero(mahalanobis2(x) < 36.0)
    na, nb, nc, nn = ia[near], ib[near], ic[near], norm[near]
    mx, my = mu[near, 0], mu[near, 1]
    pmx, pmy = na * mx + nb * my, nb * mx + nc * my  # P μ per vote
    for _ in range(30):
        wv = nn * np.exp(-0.5 * mahalanobis2(x, near))
        total = wv.sum()
        if total <= 0:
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
    # support: the share of ALL votes (outside the grid too) within Mahalanobis 3
    inv_all, _ = _inv2(votes.covs)
    d = x - votes.means
    m2 = (inv_all[:, 0, 0] * d[:, 0] ** 2 + 2.0 * inv_all[:, 0, 1] * d[:, 0] * d[:, 1]
          + inv_all[:, 1, 1] * d[:, 1] ** 2)
    return x, float(np.mean(m2 < 9.0))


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
    u, length = _directions(scene_lines)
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
    u, length = _directions(scene_lines)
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


# ------------------------------------------------------------------------------------------
# The job
# ------------------------------------------------------------------------------------------


def run_job(
    scene: np.ndarray | PreparedScene,
    database: ScaledModelDatabase,
    params: RecognitionParams | None = None,
) -> RecognitionResult:
    """One recognition job: a scene (lines (N, 4) px, or prepared) vs one scaled model database.

    Steps 1, 3 and 4 of paper §3.2 (labelling, position, scale); the out-of-plane step
    combines three such jobs (:func:`shared.local_navigation.combine`).
    """
    params = params or RecognitionParams()
    if not isinstance(scene, PreparedScene):
        scene = prepare_scene(scene, database.pgh, params.max_scene_lines)
    elif scene.pgh != database.pgh:
        raise ValueError("the scene was prepared with other PGH settings than the database")
    rng = np.random.default_rng(params.seed)
    db = database

    # step 1: scene line labelling against every entry at once (one GEMM)
    if len(scene.lines) == 0 or db.n_entries == 0:
        return _empty_result(db, scene)
    b = pgh.bhattacharyya_from_sqrt(scene.sqrt_pgh, db.sqrt_pgh)  # (Ns, M)
    scores, best, labels = _entry_scores(b, db.entry_of, db.n_entries)
    e = int(np.argmax(scores))
    rows = np.flatnonzero(db.entry_of == e)
    model_idx = db.line_of[rows]
    scene_idx = labels[rows]
    label_scores = best[rows].astype(np.float64)
    s0 = float(db.scales[e])

    # the labelled lines used for position and scale: the best-scored share
    k = max(2, int(round(params.label_fraction * len(rows))))
    top = np.sort(np.argsort(-label_scores, kind="stable")[:k])
    mdl = db.base_lines[model_idx[top]]
    d_i = db.distances_px[model_idx[top]]
    scn = scene.lines[scene_idx[top]].copy()
    # orient each scene line along its model line
    um, _ = _directions(mdl)
    us, _ = _directions(scn)
    flip = np.einsum("ij,ij->i", um, us) < 0
    scn[flip] = scn[flip][:, [2, 3, 0, 1]]

    # step 3: position from pair votes at the entry scale; step 4: scale at that position
    votes = position_votes(scn, s0 * d_i, params, rng)
    pos, support = hough_position(votes, db.image_size_px, params)
    s, n_sv, s_support, agree = hough_scale(pos, scn, d_i, s0, params)
    # then again with the scale freed from the entry grid (joint robust refinement first)
    for _ in range(params.refine_rounds):
        _, s_ref, _ = refine_position_scale(pos, s, scn, d_i, params)
        votes = position_votes(scn, s_ref * d_i, params, rng)
        pos, support = hough_position(votes, db.image_size_px, params)
        s, n_sv, s_support, agree = hough_scale(pos, scn, d_i, s_ref, params)
    n_votes = len(votes.means)

    score = float(scores[e])
    margin = (score - db.floor) / max(1.0 - db.floor, 1e-9)
    n_lines = int(agree.sum())
    ok_pos = bool(np.all(np.isfinite(pos)))
    confidence = float(np.clip(min(
        (margin - params.unrelated_margin)
        / (2 * max(params.min_margin - params.unrelated_margin, 1e-9)),
        n_lines / (2 * params.min_lines),
        (support - params.unrelated_support)
        / (2 * max(params.min_support - params.unrelated_support, 1e-9)) if ok_pos else 0.0,
    ), 0.0, 1.0))
    trusted = bool(ok_pos and margin >= params.min_margin and n_lines >= params.min_lines
                   and support >= params.min_support)
    return RecognitionResult(
        angle_deg=db.angle_deg,
        entry_scales=db.scales.copy(),
        entry_scores=scores,
        best_entry=e,
        score=score,
        floor=db.floor,
        margin=float(margin),
        model_lines=model_idx,
        scene_lines=scene.index[scene_idx],
        label_scores=label_scores,
        initial_scale=s0,
        scale=float(s),
        position_px=pos,
        model_reference_px=db.reference_px.copy(),
        n_position_votes=n_votes,
        position_support=support,
        n_scale_votes=n_sv,
        scale_support=s_support,
        n_lines=n_lines,
        confidence=confidence,
        trusted=trusted,
    )


def _empty_result(db: ScaledModelDatabase, scene: PreparedScene) -> RecognitionResult:
    e = np.zeros(0, dtype=np.intp)
    return RecognitionResult(
        angle_deg=db.angle_deg, entry_scales=db.scales.copy(),
        entry_scores=np.zeros(db.n_entries), best_entry=0, score=0.0, floor=db.floor,
        margin=-db.floor / max(1 - db.floor, 1e-9), model_lines=e, scene_lines=e,
        label_scores=np.zeros(0), initial_scale=1.0, scale=1.0,
        position_px=np.array([np.nan, np.nan]), model_reference_px=db.reference_px.copy(),
        n_position_votes=0, position_support=0.0, n_scale_votes=0, scale_support=0.0,
        n_lines=0, confidence=0.0, trusted=False,
    )
