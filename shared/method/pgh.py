"""Pairwise Geometric Histograms and their Bhattacharyya matching (DESIGN §4, PGH; paper Eq. 1).

A PGH describes one *reference line* i of a 2D line set by how every other line j sits
relative to it: j adds its length at its relative angle φ ∈ [0, π) and spread over the
perpendicular-distance bins its two endpoints' signed distances to the infinite line through i
span, each bin getting the length of j that falls in it. Matching two sets is the Bhattacharyya
coefficient Σ √a √b between every pair of histograms: one float32 GEMM of square roots.

Conventions (the definition; `tests/support/pgh_reference.py` is the plain-Python oracle of it):

- Lines are ``(N, 4)`` x1, y1, x2, y2 in px. Each line gets a canonical direction with angle in
  [-45°, 135°) — wrapped at the diagonal, so near-horizontal and near-vertical lines never flip
  on jitter — and the signed distance of a point p is ``n_i · (p - (x1_i, y1_i))`` with
  ``n_i = (-u_y, u_x)`` the canonical direction turned by +90°.
- Angle bins are centred on 0° and 90° (bin k covers φ ∈ [(k-½)π/A, (k+½)π/A), bin 0 wraps
  across 0 / π), so parallel lines do not split between the first and last bins on float jitter.
- Distance bins tile [-d_max, d_max] evenly (width w = 2 d_max / D); the part of j beyond
  ±d_max is clipped out. Weights are length along j (a line split into collinear touching
  fragments adds exactly what the whole line adds). A span narrower than 1e-7 bins counts as
  exactly parallel: the whole length goes to the bin holding its mid-point.
- Optional blur ``(sigma_angle_bins, sigma_dist_bins)``: separable sampled Gaussians applied
  before normalisation, circular along angle (each column of the kernel sums to 1), zero-padded
  along distance (the kernel is normalised over the whole integer line, so mass blurred past
  ±d_max is lost, as if it had been clipped). A sigma of 0 leaves that axis alone.
- Each histogram is normalised to sum 1. A line that nothing contributes to (alone, or every
  other line beyond ±d_max) gets the **uniform** histogram 1/(A·D): it stays a distribution,
  it scores exactly 1 against itself and against another isolated line, and against a real
  histogram it scores Σ√h / √(A·D) — low for peaked histograms — rather than the 0 an all-zero
  row would give even to an identical set.
- Histograms are float64 (the exact object; they agree with the oracle to ~1e-15). Matching
  works on float32 square roots: :func:`sqrt_histograms` once per set (precompute the model
  side), then :func:`bhattacharyya_from_sqrt` — one GEMM.

Speed (see `services/cli/bench/pgh.py`): the build never materialises a span. Per pair it computes
the clipped span ``[a, b)`` in bin units and scatters four numbers with one ``np.bincount``:
the exact fractional amounts of the first and last bins into a direct array, and the constant
length density of the interior bins as +ρ at ``ka + 1`` and -ρ at ``kb`` into a difference
array that a cumulative sum along the distance axis turns into runs. All magnitudes stay
bounded by the line's length (a span inside one bin goes in whole), so the cumulative sum
cancels to rounding noise only. Reference lines go in blocks of ~8k pairs so that every
temporary stays in cache; the angle bin's "mod A" is deferred to a fold of 2A + 1 slots.

Parameter choices
-----------------
Defaults 16 angle bins x 32 distance bins, d_max = 150 px (DESIGN §4's start), kept after a
small study (``tests/support/pgh_study.py``; 220-line indoor-like 640 x 480 views, 8 draws; score = mean
over model lines of the best Bhattacharyya over the scene lines)::

    setting            self, 0.5 px noise   self, 1.0 px     unrelated view   separation
    16x32 d150         0.982 ± 0.004        0.965 ± 0.004    0.814 ± 0.011    20σ
    16x33 d150         0.982 ± 0.004        0.964 ± 0.004    0.812 ± 0.011    20σ
    8x16  d150         0.995 ± 0.001        0.991 ± 0.002    0.903 ± 0.009    14σ
    32x64 d150         0.940 ± 0.007        0.891 ± 0.009    0.707 ± 0.012    24σ
    16x32 d100         0.971 ± 0.005        0.947 ± 0.004    0.798 ± 0.010    22σ
    16x32 d250         0.990 ± 0.003        0.977 ± 0.004    0.834 ± 0.013    16σ
    16x32 blur (.5,.5) 0.994 ± 0.001        0.989 ± 0.001    0.902 ± 0.008    17σ
    16x32 blur (1,1)   0.999 ± 0.000        0.998 ± 0.000    0.962 ± 0.005    11σ

(separation = gap over the pooled std). Finer bins or a smaller d_max separate a little more but
make the self-score fall faster with noise (32x64 loses 0.05 between 0.5 and 1 px); coarser bins
or blur lift the unrelated floor towards 1 and shrink the separation, so blur is off by default
(it remains useful for noise-matched databases). Labelling accuracy (best scene line is the
true one) is 0.75-0.80 for every setting at 0.5 px. An even D puts a bin edge at d = 0, where
collinear pieces of one edge land; with 1e-9 px jitter on views with 30 % collinear pairs the
self-score was 0.9998 (D = 32) against 1.0000 (D = 33): a small trap, unlike the angle-bin edge
at 0°, which moves whole families of parallel lines and is avoided by centring.
"""

from __future__ import annotations

import math

import numpy as np

#: spans (in distance bins) at or below this count as exactly parallel: length put whole.
PARALLEL_SPAN_BINS = 1e-7
#: reference-line pairs handled per vectorised block (keeps the temporaries in cache).
_BLOCK_PAIRS = 8192


def _canonical(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit direction (ux, uy) with angle in [-45°, 135°) and length of each (N, 4) line."""
    dx = seg[:, 2] - seg[:, 0]
    dy = seg[:, 3] - seg[:, 1]
    s = dx + dy
    flip = (s < 0) | ((s == 0) & (dx < 0))
    dx = np.where(flip, -dx, dx)
    dy = np.where(flip, -dy, dy)
    length = np.sqrt(dx * dx + dy * dy)
    degenerate = length == 0
    safe = np.where(degenerate, 1.0, length)
    ux = np.where(degenerate, 1.0, dx / safe)  # a zero-length line points along +x
    uy = np.where(degenerate, 0.0, dy / safe)
    return ux, uy, length


def _angle_kernel(n: int, sigma: float) -> np.ndarray:
    """(n, n) circular sampled Gaussian; k[p, q] is the weight moved from bin q to bin p."""
    reach = math.ceil(10 * sigma / n) + 1
    t = (np.arange(n)[:, None] - np.arange(n)[None, :])[..., None] + n * np.arange(
        -reach, reach + 1
    )
    k = np.exp(-(t.astype(np.float64) ** 2) / (2 * sigma * sigma)).sum(axis=2)
    return k / k.sum(axis=0, keepdims=True)


def _dist_kernel(n: int, sigma: float) -> np.ndarray:
    """(n, n) sampled Gaussian normalised over the whole integer line (zero padding)."""
    reach = math.ceil(10 * sigma) + 1
    z = np.exp(-(np.arange(-reach, reach + 1, dtype=np.float64) ** 2) / (2 * sigma * sigma)).sum()
    t = (np.arange(n)[:, None] - np.arange(n)[None, :]).astype(np.float64)
    return np.exp(-(t**2) / (2 * sigma * sigma)) / z


def pairwise_histograms(
    lines: np.ndarray,
    *,
    angle_bins: int = 16,
    dist_bins: int = 32,
    d_max_px: float = 150.0,
    blur: tuple[float, float] | None = None,
) -> np.ndarray:
    """PGH of every line of a set: ``(N, angle_bins, dist_bins)`` float64, each row summing to 1.

    lines: ``(N, 4)`` x1, y1, x2, y2 (px). blur: ``(sigma_angle_bins, sigma_dist_bins)`` or None.
    See the module docstring for the exact definition.
    """
    seg = np.asarray(lines, dtype=np.float64)
    if seg.ndim != 2 or seg.shape[1] != 4:
        raise ValueError(f"lines must be (N, 4), got {seg.shape}")
    if not np.isfinite(seg).all():
        raise ValueError("lines must be finite")
    if angle_bins < 1 or dist_bins < 1 or not d_max_px > 0:
        raise ValueError("angle_bins, dist_bins and d_max_px must be positive")
    n, na, nd = seg.shape[0], angle_bins, dist_bins
    if n == 0:
        return np.zeros((0, na, nd))
    ux, uy, length = _canonical(seg)
    w = 2.0 * d_max_px / nd

    # Signed distances in bin units u = (d + d_max) / w, as a GEMM per block of reference lines:
    # [nx/w, ny/w, D/2 - n.p1/w] @ [[x1 x2], [y1 y2], [1 1]] gives both endpoints of every j.
    coef = np.empty((n, 3))
    coef[:, 0] = -uy / w
    coef[:, 1] = ux / w
    coef[:, 2] = 0.5 * nd - (coef[:, 0] * seg[:, 0] + coef[:, 1] * seg[:, 1])
    pts = np.empty((3, 2 * n))
    pts[0, :n], pts[0, n:] = seg[:, 0], seg[:, 2]
    pts[1, :n], pts[1, n:] = seg[:, 1], seg[:, 3]
    pts[2] = 1.0
    # Relative angle bin = floor(q_j - q_i + 1/2) mod A with q = angle * A / pi. The floor is
    # taken of q_j - q_i + A + 1/2, in [0, 2A], so it stays positive (truncation is floor) and
    # the "mod A" is left to the end: each reference line gets 2A + 1 angle slots, folded then.
    # Offsetting q_i by the slot block of line i, (i - i0)(2A + 1), makes the floor the row
    # index (the offset costs ~1e-13 bin of rounding, far below anything physical).
    slots = 2 * na + 1
    rows = max(1, _BLOCK_PAIRS // n)  # small blocks keep the temporaries in cache (and off mmap)
    q = np.arctan2(uy, ux) * (na / math.pi)
    q_shift = q + (na + 0.5)
    q_ref = q - slots * (np.arange(n) % rows)

    # Difference arrays of all histograms, distance-major: acc[k, i * (2A + 1) + angle slot].
    # Blocks of reference lines fill their columns; one running sum down k resolves them all.
    stride = nd + 2  # D bins plus two spill cells, as indices k + 1 reach D + 1
    acc = np.empty((stride, n * slots))
    length_tile = np.tile(length, min(rows, n))
    for i0 in range(0, n, rows):
        i1 = min(n, i0 + rows)
        block = _block_differences(
            coef[i0:i1], pts, q_ref[i0:i1], q_shift, length_tile, i0, slots, nd
        )
        acc[:, i0 * slots : i1 * slots] = block.reshape(-1, stride).T
    for k in range(1, nd):
        acc[k] += acc[k - 1]
    by_slot = acc[:nd].reshape(nd, n, slots)
    folded = by_slot[:, :, :na] + by_slot[:, :, na : 2 * na]  # slot s is angle bin s mod A
    folded[:, :, 0] += by_slot[:, :, 2 * na]
    hist = np.ascontiguousarray(folded.transpose(1, 2, 0))
    np.maximum(hist, 0.0, out=hist)  # rounding noise of the running sum

    # step 4: optional blur by the expected angle and distance errors, then normalise.
    if blur is not None:
        hist = _blur(hist, blur)
    total = hist.sum(axis=(1, 2))
    isolated = total <= 0
    hist /= np.where(isolated, 1.0, total)[:, None, None]
    hist[isolated] = 1.0 / (na * nd)
    return hist


def _block_differences(
    coef: np.ndarray,
    pts: np.ndarray,
    q_ref: np.ndarray,
    q_shift: np.ndarray,
    length_tile: np.ndarray,
    i0: int,
    slots: int,
    nd: int,
) -> np.ndarray:
    """Difference arrays ``(c * (2A + 1) * (D + 2),)`` of reference lines i0 .. i0 + c - 1.

    Layout ``[(i - i0) * (2A + 1) + angle slot, k]``; a running sum over k of each row gives
    the un-normalised histogram row of that slot (its first D cells).
    """
    c, n = coef.shape[0], pts.shape[1] // 2
    stride = nd + 2
    u = coef @ pts  # (c, 2n): u of the first endpoints of every j, then of the second ones
    lh = np.empty((2, c, n))
    np.minimum(u[:, :n], u[:, n:], out=lh[0])
    np.maximum(u[:, :n], u[:, n:], out=lh[1])
    span = lh[1] - lh[0]
    span.ravel()[i0 :: n + 1] = np.inf  # a line does not describe itself: density 0

    # step 1: the scatter row of each pair, (i - i0) * (2A + 1) + angle slot, before its floor.
    row = (q_shift[None, :] - q_ref[:, None]).ravel()

    # step 2: (near-)parallel pairs put their whole length at the bin of their mid-point.
    parallel = span <= PARALLEL_SPAN_BINS
    whole = np.flatnonzero(parallel) if parallel.any() else None
    if whole is not None:
        mid = 0.5 * (lh[0].ravel()[whole] + lh[1].ravel()[whole])
        span.ravel()[whole] = np.inf  # and nothing through the spread path below
        keep = (mid >= 0) & (mid < nd)
        whole, mid = whole[keep], mid[keep]
        iw = mid.astype(np.intp) + row[whole].astype(np.intp) * stride
        lw = length_tile[whole]

    # step 3: spans clipped to [0, D) as [a, b); per pair the exact amounts of its first bin ka
    # and last bin kb and the constant density of the interior bins, written as differences:
    # +first at ka, inner - first at ka + 1, last - inner at kb, -last at kb + 1.
    np.maximum(lh[0], 0.0, out=lh[0])
    np.minimum(lh[1], float(nd), out=lh[1])
    sel = np.flatnonzero(lh[1] > lh[0])
    m = sel.size
    ab = np.empty((2, m))
    np.take(lh[0].ravel(), sel, out=ab[0])
    np.take(lh[1].ravel(), sel, out=ab[1])
    rho = length_tile[sel]
    rho /= span.ravel()[sel]  # length of j per distance bin
    k = np.floor(ab)
    ka1 = k[0] + 1.0
    wts = np.empty((2, 2, m))
    first, last = wts[0, 0], wts[0, 1]
    np.minimum(ab[1], ka1, out=first)
    first -= ab[0]
    first *= rho
    np.maximum(k[1], ka1, out=last)
    np.subtract(ab[1], last, out=last)
    np.maximum(last, 0.0, out=last)  # 0 when the span lies in one bin
    last *= rho
    inner = np.where(k[1] > ka1, rho, 0.0)  # density of the interior bins ka + 1 .. kb - 1, if any
    np.subtract(inner, first, out=wts[1, 0])
    np.negative(last, out=wts[1, 1])
    last -= inner
    idx = np.empty((2, 2, m), dtype=np.intp)
    ik = idx[0]
    ik[...] = k
    ik += row[sel].astype(np.intp) * stride
    np.add(ik, 1, out=idx[1])
    flat_idx, flat_wts = idx.ravel(), wts.ravel()
    if whole is not None and whole.size:
        flat_idx = np.concatenate((flat_idx, iw, iw + 1))
        flat_wts = np.concatenate((flat_wts, lw, -lw))
    acc = np.bincount(flat_idx, weights=flat_wts, minlength=c * slots * stride)
    return acc.astype(np.float64, copy=False)


def _blur(hist: np.ndarray, blur: tuple[float, float]) -> np.ndarray:
    sa, sd = (float(s) for s in blur)
    if sa < 0 or sd < 0:
        raise ValueError(f"blur sigmas must be >= 0, got {blur}")
    if sa > 0:
        hist = _angle_kernel(hist.shape[1], sa) @ hist
    if sd > 0:
        hist = hist @ _dist_kernel(hist.shape[2], sd).T
    return hist


def sqrt_histograms(h: np.ndarray) -> np.ndarray:
    """Square roots of histograms ``(N, A, D)`` or ``(N, A·D)`` as ``(N, A·D)`` float32, C-contiguous.

    Tiny negative values (rounding) are clipped to 0 first. Precompute this once per model.
    """
    h = np.asarray(h)
    if h.ndim not in (2, 3):
        raise ValueError(f"histograms must be (N, A, D) or (N, A*D), got {h.shape}")
    s = np.array(h.reshape(h.shape[0], -1), dtype=np.float32, order="C", copy=True)
    np.maximum(s, 0.0, out=s)
    np.sqrt(s, out=s)
    return s


def bhattacharyya_from_sqrt(s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """Bhattacharyya coefficients ``(N1, N2)`` from square-rooted histograms: ``s1 @ s2.T``."""
    s1 = np.asarray(s1, dtype=np.float32)
    s2 = np.asarray(s2, dtype=np.float32)
    if s1.ndim != 2 or s2.ndim != 2 or s1.shape[1] != s2.shape[1]:
        raise ValueError(f"need (N1, M) and (N2, M) square roots, got {s1.shape} and {s2.shape}")
    return s1 @ s2.T


def bhattacharyya_matrix(h1: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """Bhattacharyya coefficients Σ √a √b ``(N1, N2)`` float32 of two sets of normalised histograms.

    Accepts ``(N, A, D)`` or ``(N, A·D)``; 1 for identical histograms, 0 for disjoint ones.
    """
    return bhattacharyya_from_sqrt(sqrt_histograms(h1), sqrt_histograms(h2))


def label_model_lines(
    sqrt_model: np.ndarray, sqrt_scene: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Scene line labelling: for each model line the scene line of largest score, and that score.

    sqrt_model ``(Nm, M)``, sqrt_scene ``(Ns, M)`` from :func:`sqrt_histograms`.
    Returns labels ``(Nm,)`` intp and scores ``(Nm,)`` float32.
    """
    scores = bhattacharyya_from_sqrt(sqrt_model, sqrt_scene)  # (Nm, Ns): argmax along rows
    labels = scores.argmax(axis=1)
    return labels, scores[np.arange(scores.shape[0]), labels]
