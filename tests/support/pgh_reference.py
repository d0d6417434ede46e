"""Plain-Python reference for Pairwise Geometric Histograms (DESIGN §4, PGH) — the test oracle.

Pure Python loops over lines, pairs and bins, written the obvious way so that it can be read
against the definition in :mod:`shared.method.pgh`; no numpy. It follows the same conventions
(canonical direction wrapped at the diagonal, angle bins centred on 0°, distance bins in
bin units ``u = (d + d_max) / w``, near-parallel spans below ``PARALLEL_SPAN_BINS`` put whole,
isolated lines uniform), so agreement with the fast build is a check of the algorithm, not of
the conventions. Also used by the benchmark as the slow peer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: spans (in distance bins) at or below this are treated as exactly parallel.
PARALLEL_SPAN_BINS = 1e-7


def _canonical(x1: float, y1: float, x2: float, y2: float) -> tuple[float, float, float]:
    """Unit direction (ux, uy) wrapped into angle [-45°, 135°), and the line's length."""
    dx, dy = x2 - x1, y2 - y1
    if dx + dy < 0 or (dx + dy == 0 and dx < 0):
        dx, dy = -dx, -dy
    length = math.sqrt(dx * dx + dy * dy)
    if length == 0:
        return 1.0, 0.0, 0.0
    return dx / length, dy / length, length


def _gauss_angle_kernel(n: int, sigma: float) -> list[list[float]]:
    """Circular sampled Gaussian, each column summing to 1; k[p][q] weight from q to p."""
    reach = math.ceil(10 * sigma / n) + 1
    k = [[0.0] * n for _ in range(n)]
    for p in range(n):
        for q in range(n):
            s = 0.0
            for m in range(-reach, reach + 1):
                t = p - q + m * n
                s += math.exp(-t * t / (2 * sigma * sigma))
            k[p][q] = s
    for q in range(n):
        col = sum(k[p][q] for p in range(n))
        for p in range(n):
            k[p][q] /= col
    return k


def _gauss_dist_kernel(n: int, sigma: float) -> list[list[float]]:
    """Sampled Gaussian normalised over the whole integer line: mass beyond the ends is lost."""
    reach = math.ceil(10 * sigma) + 1
    z = sum(math.exp(-t * t / (2 * sigma * sigma)) for t in range(-reach, reach + 1))
    return [
        [math.exp(-((p - q) ** 2) / (2 * sigma * sigma)) / z for q in range(n)] for p in range(n)
    ]


def pairwise_histograms_reference(
    lines: Sequence[Sequence[float]],
    *,
    angle_bins: int = 16,
    dist_bins: int = 32,
    d_max_px: float = 150.0,
    blur: tuple[float, float] | None = None,
    rows: Sequence[int] | None = None,
) -> list[list[list[float]]]:
    """PGHs of `lines` ((N, 4) x1, y1, x2, y2 px) as nested lists [i][angle_bin][dist_bin].

    `rows` restricts the reference lines (all lines still contribute); default all.
    """
    segs = [tuple(float(v) for v in line) for line in lines]
    dirs = [_canonical(*s) for s in segs]
    w = 2.0 * d_max_px / dist_bins
    angle_scale = angle_bins / math.pi
    out = []
    for i in rows if rows is not None else range(len(segs)):
        hist = [[0.0] * dist_bins for _ in range(angle_bins)]
        uxi, uyi, _ = dirs[i]
        nx, ny = -uyi, uxi  # the normal that gives the signed distance
        xi, yi = segs[i][0], segs[i][1]
        theta_i = math.atan2(uyi, uxi)
        for j, (x1, y1, x2, y2) in enumerate(segs):
            if j == i:
                continue
            uxj, uyj, length = dirs[j]
            phi = (math.atan2(uyj, uxj) - theta_i) % math.pi
            ab = math.floor(phi * angle_scale + 0.5) % angle_bins
            u1 = ((x1 - xi) * nx + (y1 - yi) * ny + d_max_px) / w
            u2 = ((x2 - xi) * nx + (y2 - yi) * ny + d_max_px) / w
            lo, hi = min(u1, u2), max(u1, u2)
            if hi - lo <= PARALLEL_SPAN_BINS:
                mid = 0.5 * (lo + hi)
                if 0 <= mid < dist_bins:
                    hist[ab][math.floor(mid)] += length
                continue
            density = length / (hi - lo)  # length of j per distance bin
            for k in range(dist_bins):
                overlap = min(hi, k + 1) - max(lo, k)
                if overlap > 0:
                    hist[ab][k] += overlap * density
        if blur is not None:
            hist = _blur(hist, blur)
        total = sum(sum(row) for row in hist)
        if total > 0:
            hist = [[v / total for v in row] for row in hist]
        else:
            hist = [[1.0 / (angle_bins * dist_bins)] * dist_bins for _ in range(angle_bins)]
        out.append(hist)
    return out


def _blur(hist: list[list[float]], blur: tuple[float, float]) -> list[list[float]]:
    sa, sd = blur
    na, nd = len(hist), len(hist[0])
    if sa > 0:
        ka = _gauss_angle_kernel(na, sa)
        hist = [
            [sum(ka[p][q] * hist[q][c] for q in range(na)) for c in range(nd)] for p in range(na)
        ]
    if sd > 0:
        kd = _gauss_dist_kernel(nd, sd)
        hist = [[sum(kd[p][q] * row[q] for q in range(nd)) for p in range(nd)] for row in hist]
    return hist


def bhattacharyya_reference(h1: Sequence, h2: Sequence) -> list[list[float]]:
    """Bhattacharyya coefficients sum(sqrt(a * b)) for every pair of flattened histograms."""
    f1 = [_flatten(h) for h in h1]
    f2 = [_flatten(h) for h in h2]
    return [[sum(math.sqrt(a * b) for a, b in zip(p, q, strict=True)) for q in f2] for p in f1]


def _flatten(h: Sequence) -> list[float]:
    flat: list[float] = []
    for v in h:
        if hasattr(v, "__iter__"):
            flat.extend(_flatten(v))
        else:
            flat.append(float(v))
    return flat
