"""PGH benchmarks for ``stereonav bench`` (DESIGN §6): figures measured side by side in one run.

Each ``bench_*`` function returns a dict of plain floats/ints (JSON-ready); none prints. The
peers are numpy's own float32 GEMM (the rate the matcher should approach), a per-pair loop
over ``cv2.compareHist(..., HISTCMP_BHATTACHARYYA)`` (what a user would write) and the
plain-Python oracle in ``tests/support/pgh_reference.py``. Slow peers are timed on a subset and
extrapolated by the number of pairs (both are O(pairs) with no set-up worth counting).

The job shape is DESIGN's: a 300-line scene (``16 x 32 = 512`` bins) against 7200 model rows
(e.g. 24 scaled/rotated model variants of 300 lines), the model side square-rooted once.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from shared.method.pgh import label_model_lines, pairwise_histograms, sqrt_histograms

#: the default job shape: scene lines, model rows (all variants stacked), image size.
SCENE_LINES = 300
MODEL_ROWS = 7200
IMAGE_SIZE_PX = (640, 480)


def indoor_like_lines(
    n: int, rng: np.random.Generator, size_px: tuple[int, int] = IMAGE_SIZE_PX
) -> np.ndarray:
    """``(n, 4)`` synthetic 2D lines that look like an indoor view from a level camera.

    Mostly vertical (door frames, furniture and wall corners) and near-horizontal (fronto-
    parallel edges, slightly tilted by oblique walls) lines, a share of axis-aligned rectangles
    (posters, windows, cabinet fronts), lines receding to a vanishing point near the image
    centre (floor, ceiling and wall edges) and some short clutter at any angle. Every line lies
    inside the image and is at least 10 px long.
    """
    width, height = size_px
    vp = np.array([width / 2, height / 2]) + rng.normal(0.0, [30.0, 20.0])
    out: list[np.ndarray] = []
    count = 0
    while count < n:
        kind = rng.choice(5, p=[0.25, 0.2, 0.25, 0.2, 0.1])
        if kind == 0:  # vertical edge
            x, y = rng.uniform(0, width), rng.uniform(0, height)
            length = rng.uniform(20, 250)
            tilt = np.radians(rng.normal(0, 0.3))
            segs = [[x, y, x + length * math.sin(tilt), y + length * math.cos(tilt)]]
        elif kind == 1:  # near-horizontal edge
            x, y = rng.uniform(0, width), rng.uniform(0, height)
            length = rng.uniform(20, 250)
            tilt = np.radians(rng.normal(0, 2.0))
            segs = [[x, y, x + length * math.cos(tilt), y + length * math.sin(tilt)]]
        elif kind == 2:  # rectangle: poster, window, cabinet front
            x, y = rng.uniform(0, width - 20), rng.uniform(0, height - 20)
            w, h = rng.uniform(15, 160), rng.uniform(15, 160)
            segs = [[x, y, x + w, y], [x, y + h, x + w, y + h], [x, y, x, y + h],
                    [x + w, y, x + w, y + h]]  # fmt: skip
        elif kind == 3:  # receding edge towards the vanishing point
            p = rng.uniform([0, 0], [width, height])
            d = vp - p
            d /= np.linalg.norm(d) + 1e-12
            length = rng.uniform(20, 200)
            segs = [[p[0], p[1], p[0] + length * d[0], p[1] + length * d[1]]]
        else:  # clutter
            x, y = rng.uniform(0, width), rng.uniform(0, height)
            a, length = rng.uniform(0, math.pi), rng.uniform(10, 60)
            segs = [[x, y, x + length * math.cos(a), y + length * math.sin(a)]]
        for s in np.asarray(segs, dtype=np.float64):
            s = _clip_to_image(s, width, height)
            if s is not None and math.hypot(s[2] - s[0], s[3] - s[1]) >= 10.0:
                out.append(s)
                count += 1
    return np.asarray(out[:n])


def _clip_to_image(seg: np.ndarray, width: float, height: float) -> np.ndarray | None:
    """Liang-Barsky clip of one segment to [0, width] x [0, height]."""
    x1, y1, x2, y2 = seg
    dx, dy = x2 - x1, y2 - y1
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, x1), (dx, width - x1), (-dy, y1), (dy, height - y1)):
        if p == 0:
            if q < 0:
                return None
            continue
        t = q / p
        if p < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
    if t0 >= t1:
        return None
    return np.array([x1 + t0 * dx, y1 + t0 * dy, x1 + t1 * dx, y1 + t1 * dy])


def _median_s(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _job(
    rng: np.random.Generator, scene_lines: int, model_rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """A scene line set and model histograms (rows of independent indoor-like views)."""
    scene = indoor_like_lines(scene_lines, rng)
    views = [pairwise_histograms(indoor_like_lines(scene_lines, rng)) for _ in range(4)]
    model = np.concatenate(views)
    model = model[rng.integers(0, model.shape[0], model_rows)]  # rows of real PGHs, resampled
    return scene, model


def match_scores(sqrt_scene: np.ndarray, sqrt_model: np.ndarray) -> tuple[np.ndarray, float]:
    """The all-pairs matcher: best score of each model row over the scene, and their mean.

    The product is laid out ``(scene, model)`` so that the max over the scene runs down rows
    of a C-contiguous array, which numpy vectorises across the model axis.
    """
    scores = sqrt_scene @ sqrt_model.T
    best = scores.max(axis=0)
    return best, float(best.mean())


def bench_pgh_build(
    rng: np.random.Generator, *, scene_lines: int = SCENE_LINES, repeats: int = 30
) -> dict[str, float]:
    """Median wall time of :func:`pairwise_histograms` on a realistic 300-line set."""
    lines = indoor_like_lines(scene_lines, rng)
    pairwise_histograms(lines)  # warm-up
    return {
        "pgh_lines": scene_lines,
        "pgh_build_ms": 1e3 * _median_s(lambda: pairwise_histograms(lines), repeats),
    }


def bench_match(
    rng: np.random.Generator,
    *,
    scene_lines: int = SCENE_LINES,
    model_rows: int = MODEL_ROWS,
    repeats: int = 15,
    compare_hist_rows: int = 10,
) -> dict[str, float]:
    """Matcher GFLOP/s against numpy's GEMM and against a ``cv2.compareHist`` per-pair loop.

    GFLOP counts ``2 * scene * model * bins`` for both, so the ratio is the share of the GEMM
    rate the matcher keeps after its square roots, max and mean. ``label_ms`` times
    :func:`shared.method.pgh.label_model_lines` (labels and scores) on the same job, for reference.
    """
    import cv2

    scene, model = _job(rng, scene_lines, model_rows)
    h_scene = pairwise_histograms(scene)
    s_model = sqrt_histograms(model)  # precomputed once per model database
    bins = s_model.shape[1]
    flop = 2.0 * scene_lines * model_rows * bins

    def matcher() -> float:
        return match_scores(sqrt_histograms(h_scene), s_model)[1]

    a = np.ascontiguousarray(sqrt_histograms(h_scene))
    b_t = s_model.T

    def gemm() -> np.ndarray:
        return a @ b_t

    def labeller() -> object:
        return label_model_lines(s_model, sqrt_histograms(h_scene))

    matcher(), gemm(), labeller()  # warm-up
    t_match, t_gemm, t_label = [], [], []
    for _ in range(repeats):  # interleaved, so that all see the same machine load
        t_match.append(_median_s(matcher, 1))
        t_gemm.append(_median_s(gemm, 1))
        t_label.append(_median_s(labeller, 1))
    t_match_s, t_gemm_s = float(np.median(t_match)), float(np.median(t_gemm))

    # The per-pair loop a user would write, on the first rows of the scene, all model rows.
    h32_scene = h_scene.reshape(scene_lines, -1).astype(np.float32)
    h32_model = model.reshape(model_rows, -1).astype(np.float32)
    rows = min(compare_hist_rows, scene_lines)

    def compare_loop() -> np.ndarray:
        out = np.empty((rows, model_rows), dtype=np.float64)
        for i in range(rows):
            hi = h32_scene[i]
            for j in range(model_rows):
                d = cv2.compareHist(hi, h32_model[j], cv2.HISTCMP_BHATTACHARYYA)
                out[i, j] = 1.0 - d * d
        return out

    loop = compare_loop()
    agree = float(np.abs(loop - match_scores_full(h_scene[:rows], s_model)).max())
    t_loop_s = _median_s(compare_loop, 1) * scene_lines / rows
    return {
        "match_scene_lines": scene_lines,
        "match_model_rows": model_rows,
        "match_bins": bins,
        "match_ms": 1e3 * t_match_s,
        "gemm_ms": 1e3 * t_gemm_s,
        "match_gflops": flop / t_match_s / 1e9,
        "gemm_gflops": flop / t_gemm_s / 1e9,
        "match_share_of_gemm": t_gemm_s / t_match_s,
        "label_ms": 1e3 * float(np.median(t_label)),
        "compareHist_loop_ms": 1e3 * t_loop_s,
        "speedup_vs_compareHist": t_loop_s / t_match_s,
        "compareHist_max_abs_diff": agree,
    }


def match_scores_full(h_scene: np.ndarray, sqrt_model: np.ndarray) -> np.ndarray:
    """``(scene, model)`` Bhattacharyya matrix from scene histograms and model square roots."""
    return sqrt_histograms(h_scene) @ sqrt_model.T


def _oracle():
    """The plain-Python oracle lives with the tests; the benchmark runs from a checkout."""
    try:
        from tests.support import pgh_reference
    except ModuleNotFoundError:
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the checkout
        from tests.support import pgh_reference
    return pgh_reference.bhattacharyya_reference, pgh_reference.pairwise_histograms_reference


def bench_vs_reference(
    rng: np.random.Generator,
    *,
    scene_lines: int = SCENE_LINES,
    model_rows: int = MODEL_ROWS,
    reference_rows: int = 6,
    reference_pairs: int = 3000,
    repeats: int = 5,
) -> dict[str, float]:
    """The full PGH step (scene build + all-pairs match + max/mean) against the Python oracle.

    The oracle builds ``reference_rows`` reference lines (each against all scene lines) and
    scores ``reference_pairs`` histogram pairs; both are scaled up to the full job.
    """
    bhattacharyya_reference, pairwise_histograms_reference = _oracle()

    scene, model = _job(rng, scene_lines, model_rows)
    s_model = sqrt_histograms(model)

    def fast() -> float:
        return match_scores(sqrt_histograms(pairwise_histograms(scene)), s_model)[1]

    fast()
    t_fast_s = _median_s(fast, repeats)

    rows = list(range(min(reference_rows, scene_lines)))
    scene_list = scene.tolist()
    t0 = time.perf_counter()
    ref_h = pairwise_histograms_reference(scene_list, rows=rows)
    t_build_s = (time.perf_counter() - t0) * scene_lines / len(rows)
    n_model = max(1, reference_pairs // len(rows))
    model_sub = model[:n_model].tolist()
    t0 = time.perf_counter()
    ref_b = bhattacharyya_reference(ref_h, model_sub)
    t_match_s = (time.perf_counter() - t0) * (scene_lines * model_rows) / (len(rows) * n_model)
    t0 = time.perf_counter()
    best = [max(ref_b[i][j] for i in range(len(rows))) for j in range(n_model)]
    _ = sum(best) / len(best)
    t_max_s = (time.perf_counter() - t0) * (scene_lines * model_rows) / (len(rows) * n_model)
    t_ref_s = t_build_s + t_match_s + t_max_s
    fast_h = pairwise_histograms(scene)[rows]
    return {
        "reference_build_s": t_build_s,
        "reference_match_s": t_match_s + t_max_s,
        "fast_step_ms": 1e3 * t_fast_s,
        "speedup_vs_reference": t_ref_s / t_fast_s,
        "reference_max_abs_diff": float(np.abs(np.asarray(ref_h) - fast_h).max()),
    }


def run_all(seed: int = 0) -> dict[str, float]:
    """Every PGH figure, one run, one seed."""
    rng = np.random.default_rng(seed)
    out: dict[str, float] = {}
    out.update(bench_pgh_build(rng))
    out.update(bench_match(rng))
    out.update(bench_vs_reference(rng))
    return out
