"""Step 1 of paper §3.2: the *scaled model database* (Fig. 2) and the scene line labelling.

The 2D model lines are scaled about the model's reference point over a scale range,
consecutive entries spaced geometrically where their mutual score falls to a border (the
paper's 0.9; DESIGN §4 mends it, see `DatabaseParams`). Every entry's sqrt-PGHs are stacked,
so one GEMM scores every scene line against every model line of every entry
(:func:`entry_scores`): the score of an entry is the mean over its model lines of the best
Bhattacharyya coefficient over the scene lines, each model line labelled with that best scene
line. The best entry gives the initial scale. A database is built per out-of-plane model view
angle (:func:`build_model_database`). `floor` is the score unrelated scenes reach.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from shared.method import pgh
from shared.method.camera import StereoRig
from shared.method.ports import LineNoise
from shared.method.recognition.lines import (
    clip_lines,
    longest_lines,
    reference_point,
    scale_lines,
    signed_distances,
)
from shared.method.recognition.projection import model_view


@dataclass(frozen=True)
class PGHParams:
    """PGH settings shared by a database and the scenes matched against it (DESIGN §4)."""

    angle_bins: int = 16
    dist_bins: int = 32
    d_max_px: float = 150.0
    blur: tuple[float, float] | None = None

    def histograms(self, lines: np.ndarray) -> np.ndarray:
        """PGHs (N, A, D) float64 of a line set (N, 4) px, with these bins, range and blur."""
        return pgh.pairwise_histograms(
            lines, angle_bins=self.angle_bins, dist_bins=self.dist_bins,
            d_max_px=self.d_max_px, blur=self.blur,
        )

    def sqrt_pgh(self, lines: np.ndarray) -> np.ndarray:
        """sqrt-PGHs (N, A·D) float32 of a line set (N, 4) px."""
        if len(lines) == 0:
            return np.zeros((0, self.angle_bins * self.dist_bins), np.float32)
        return pgh.sqrt_histograms(self.histograms(lines))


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


def entry_scores(
    b: np.ndarray, entry_of: np.ndarray, n_entries: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From the (M, Ns) score matrix (a row per database row, a column per scene line):
    per-entry mean best score (E,), best score (M,) and label (M,) of every database row.
    Rows, not columns, so that each label is a contiguous argmax."""
    labels = b.argmax(axis=1)
    best = b[np.arange(b.shape[0]), labels]
    counts = np.bincount(entry_of, minlength=n_entries)
    sums = np.bincount(entry_of, weights=best, minlength=n_entries)
    return sums / np.maximum(counts, 1), best, labels


def _mean_best(scene_sqrt: np.ndarray, model_sqrt: np.ndarray) -> float:
    """Mean over model rows of the best score over the scene rows."""
    if len(scene_sqrt) == 0 or len(model_sqrt) == 0:
        return 0.0
    return float(pgh.bhattacharyya_from_sqrt(scene_sqrt, model_sqrt).max(axis=0).mean())


def _noise_matched_sqrt(
    lines: np.ndarray, p: PGHParams, noise: LineNoise, renders: int,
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
        pert = noise(lines, rng)
        seg = pert.lines_px
        keep = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) >= min_length_px
        seg, src = seg[keep], pert.source_index[keep]
        if len(seg) == 0:
            continue
        h = p.histograms(seg).reshape(len(seg), -1)
        per = np.zeros((n, a * d))
        np.add.at(per, src, h)
        k = np.bincount(src, minlength=n)
        has = k > 0
        acc[has] += per[has] / k[has, None]
        cnt[has] += 1
    clean = p.histograms(lines).reshape(n, -1)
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
    line_noise: LineNoise | None = None,
) -> ScaledModelDatabase:
    """The scaled model database of one 2D model view (paper Fig. 2).

    model_lines_px: (N, 4) px. `rng` draws the floor's unrelated scenes and, with
    `params.noise_renders` > 0 and a `line_noise` (the detector's noise, from the
    simulator's perturbation profile: `shared.sim.perturbation.DetectorNoise`), the
    noise-matched renders (default: a fixed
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
        if params.noise_renders > 0 and line_noise is not None:
            return _noise_matched_sqrt(
                entry, p, line_noise, params.noise_renders, rng, params.min_length_px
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
                                not (params.noise_renders and line_noise is not None)) else entry_sqrt(scaled))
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
    line_noise: LineNoise | None = None,
) -> ScaledModelDatabase:
    """The database of a 3D stereo edge model (N, 2, 3) seen at out-of-plane `angle_deg`."""
    rig = rig or StereoRig()
    return build_database(
        model_view(segments_cam, angle_deg, rig), params, angle_deg=angle_deg,
        image_size_px=(rig.width_px, rig.height_px), rng=rng, line_noise=line_noise,
    )
