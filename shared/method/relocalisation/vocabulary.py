"""The bag of PGH words of a map (DESIGN §8, "Relocalisation"): k-means over its model lines.

Every model line of the map has a PGH (paper §3.2, :mod:`shared.method.pgh`); as a sqrt-histogram it
is a unit vector (Σ (√h)² = Σ h = 1), so the Euclidean distance between two of them is the
Hellinger distance and k-means in that space clusters lines by their Bhattacharyya score. The
centres are the *words*; a line set becomes a histogram of words, which
:mod:`shared.method.relocalisation.shortlist` weights by tf-idf. The vocabulary is built once per map
(~128 words over a sample of ~40k lines) and cached beside the map cache under the map's
fingerprint (written atomically: a temporary file renamed into place).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

import numpy as np

from shared.method.camera import StereoRig
from shared.method.recognition import DatabaseParams, PGHParams, model_view
from shared.method.recognition.lines import clip_lines, longest_lines, reference_point, scale_lines

log = logging.getLogger(__name__)

#: the cache file format of an index (vocabulary and model word counts); bump on any change
INDEX_FORMAT_VERSION = 1


@dataclass(frozen=True)
class VocabularyParams:
    """How the words are drawn (DESIGN §8: 128 words, k-means on a ~40k-line sample)."""

    n_words: int = 128
    sample_lines: int = 40_000
    iterations: int = 12
    seed: int = 0
    #: the model lines described: the K longest of each model view, kept (and clipped after
    #: scaling) as the recognition's model database keeps them
    max_model_lines: int = DatabaseParams.max_lines
    min_length_px: float = DatabaseParams.min_length_px


def model_lines_px(segments_cam_m: np.ndarray, rig: StereoRig, params: VocabularyParams,
                   scales: tuple[float, ...] = (1.0,)) -> list[np.ndarray]:
    """The 2D lines (K, 4) px of a 3D stereo model seen from its capture pose, at each of
    `scales` about its reference point (paper Fig. 2), clipped to the image."""
    lines = model_view(np.asarray(segments_cam_m, dtype=np.float64), 0.0, rig)
    lines = lines[longest_lines(lines, params.max_model_lines)]
    if len(lines) == 0 or all(s == 1.0 for s in scales):
        return [lines for _ in scales]
    size = (rig.width_px, rig.height_px)
    ref = reference_point(lines, size)
    return [lines if s == 1.0 else
            clip_lines(scale_lines(lines, ref, s), size, params.min_length_px)[0]
            for s in scales]


def kmeans(x: np.ndarray, k: int, iterations: int, rng: np.random.Generator,
           seeding_rows: int = 4000) -> np.ndarray:
    """Lloyd's k-means: the centres (k, D) float32 of rows `x` (N, D).

    Seeded by k-means++ on a random subset of `seeding_rows` (over all rows it is k passes
    over the data, slower than the rounds themselves); each round is one GEMM for the
    distances (|x|² − 2 x·c + |c|²) and one for the clusters' sums (a one-hot matrix; np.add.at
    is far slower). An empty cluster is re-seeded at the row worst served, so every word stays
    in use.
    """
    x = np.asarray(x, dtype=np.float32)
    n = len(x)
    if n < k:
        raise ValueError(f"k-means needs at least {k} rows, got {n}")
    seed_rows = x[rng.choice(n, min(n, max(seeding_rows, k)), replace=False)]
    s_sq = np.einsum("ij,ij->i", seed_rows, seed_rows)
    centres = np.empty((k, x.shape[1]), np.float32)
    centres[0] = seed_rows[rng.integers(len(seed_rows))]
    d2 = np.maximum(s_sq - 2 * seed_rows @ centres[0] + centres[0] @ centres[0], 0)
    for j in range(1, k):
        total = float(d2.sum())
        pick = int(rng.choice(len(seed_rows), p=d2 / total) if total > 0
                   else rng.integers(len(d2)))
        centres[j] = seed_rows[pick]
        d2 = np.minimum(d2, np.maximum(s_sq - 2 * seed_rows @ centres[j]
                                       + centres[j] @ centres[j], 0))
    x_sq = np.einsum("ij,ij->i", x, x)
    rows = np.arange(n)
    for _ in range(iterations):
        dist = x_sq[:, None] - 2 * (x @ centres.T) + np.einsum("ij,ij->i", centres, centres)
        label = dist.argmin(axis=1)
        worst = dist[rows, label]
        counts = np.bincount(label, minlength=k)
        for empty in np.flatnonzero(counts == 0):  # an empty word takes the worst-served row
            far = int(np.argmax(worst))
            label[far], worst[far] = empty, -np.inf
        counts = np.bincount(label, minlength=k)
        onehot = np.zeros((k, n), np.float32)
        onehot[label, rows] = 1.0
        moved = (onehot @ x) / counts[:, None].astype(np.float32)
        done = np.allclose(moved, centres, atol=1e-6)
        centres = moved.astype(np.float32)
        if done:
            break
    return centres


def assign_words(sqrt_pgh: np.ndarray, words: np.ndarray) -> np.ndarray:
    """The nearest word (N,) of each sqrt-PGH row (N, D): argmax of x·c − |c|²/2."""
    if len(sqrt_pgh) == 0:
        return np.zeros(0, np.intp)
    half_sq = 0.5 * np.einsum("ij,ij->i", words, words)
    return np.asarray(np.argmax(np.asarray(sqrt_pgh, np.float32) @ words.T - half_sq, axis=1),
                      dtype=np.intp)


def build_words(sqrt_pghs: list[np.ndarray], params: VocabularyParams) -> np.ndarray:
    """The words (K, D) of a map from the sqrt-PGHs of its model views (a list of (N_i, D)):
    k-means on an even random sample of `sample_lines` of their rows."""
    rows = np.concatenate([h for h in sqrt_pghs if len(h)])
    rng = np.random.default_rng(params.seed)
    if len(rows) > params.sample_lines:
        rows = rows[np.sort(rng.choice(len(rows), params.sample_lines, replace=False))]
    return kmeans(rows, params.n_words, params.iterations, rng)


def params_digest(*parts: object) -> str:
    """A short digest of settings (dataclasses or plain values) that name a cache file."""
    text = json.dumps([asdict(p) if is_dataclass(p) and not isinstance(p, type) else p
                       for p in parts],
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def index_path(cache_dir: Path, map_fingerprint: str, digest: str) -> Path:
    return Path(cache_dir) / f"reloc-{map_fingerprint}-{digest}-v{INDEX_FORMAT_VERSION}.npz"


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays atomically (a temporary file renamed into place: the cache is shared)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    tmp = path.with_name(f"{path.name}.{np.random.default_rng().integers(1 << 62):x}.tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)


def load_arrays(path: Path) -> dict[str, np.ndarray] | None:
    """The arrays of a cache file; None when it is missing or unreadable (then rebuilt)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        return None
    except Exception as e:  # a truncated or foreign file is rebuilt, never trusted
        log.warning("ignoring unreadable relocalisation cache %s: %s", path, e)
        return None


def sqrt_pgh_of(lines_px: np.ndarray, pgh: PGHParams) -> np.ndarray:
    return pgh.sqrt_pgh(np.asarray(lines_px, dtype=np.float64).reshape(-1, 4))
