"""The fast global shortlist of relocalisation (DESIGN §8): every model of the map ranked by
tf-idf over bags of PGH words, nodes ranked by voting over the turn's views.

Each model view (node, view) is described at a few scales about its reference point (a robot
up to 1 m off the node sees its structure up to ~25 % larger or smaller: DESIGN §8 uses 5 scales
0.75–1.25) by the counts of the words its lines' PGHs fall in
(:mod:`shared.method.relocalisation.vocabulary`). Counts are weighted by tf-idf (a word every model
holds says nothing) and L2-normalised; a scene view is scored against a model by the cosine of
their vectors, the best over the model's scales. A node's score is the sum over its views of
the score of the turn's view that looked the same way — the compass gives every captured view
its heading, so the view offset between the turn and the node's models is one and the same
for all of them (searched over a step either side, for the compass error and the map's drift).

:func:`rank_nodes` is the vectorised ranking; :func:`rank_nodes_reference` the same in plain
loops, its test oracle.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from shared.method.camera import StereoRig
from shared.method.recognition import PGHParams
from shared.method.recognition.lines import longest_lines
from shared.method.relocalisation.vocabulary import (
    VocabularyParams,
    assign_words,
    build_words,
    model_lines_px,
)
from shared.method.topomap import TopologicalMap

#: scales at which each model is described (DESIGN §8: 5 over 0.75–1.25)
DEFAULT_SCALES = (0.75, 0.875, 1.0, 1.125, 1.25)


@dataclass(frozen=True)
class ModelIndex:
    """The shortlist's view of a map: one row per model (node, view).

    `words` (K, D) the vocabulary; `counts` (M, S, K) word counts of each model at each of
    `scales`; `idf` (K,); `tfidf` (M, S, K) float32, L2-normalised rows; `node_ids`,
    `views` (M,); `directions_rad` (M,) each model's view direction in the map's frame;
    `n_lines` (M,) its lines at scale 1; `depth_m` (M,) the mean depth of its segments.
    """

    words: np.ndarray
    scales: np.ndarray
    counts: np.ndarray
    idf: np.ndarray
    tfidf: np.ndarray
    node_ids: np.ndarray
    views: np.ndarray
    directions_rad: np.ndarray
    n_lines: np.ndarray
    depth_m: np.ndarray

    @property
    def n_words(self) -> int:
        return int(len(self.words))

    def arrays(self) -> dict[str, np.ndarray]:
        """What the cache keeps (tfidf and idf are recomputed from the counts)."""
        return {"words": self.words, "scales": self.scales, "counts": self.counts,
                "node_ids": self.node_ids, "views": self.views,
                "directions_rad": self.directions_rad, "n_lines": self.n_lines,
                "depth_m": self.depth_m}

    @staticmethod
    def from_arrays(a: dict[str, np.ndarray]) -> ModelIndex:
        counts = np.asarray(a["counts"], np.float32)
        idf, tfidf = tfidf_vectors(counts)
        return ModelIndex(
            words=np.asarray(a["words"], np.float32), scales=np.asarray(a["scales"], float),
            counts=counts, idf=idf, tfidf=tfidf,
            node_ids=np.asarray(a["node_ids"], np.intp), views=np.asarray(a["views"], np.intp),
            directions_rad=np.asarray(a["directions_rad"], float),
            n_lines=np.asarray(a["n_lines"], np.intp), depth_m=np.asarray(a["depth_m"], float))

    def row(self, node_id: int, view: int) -> int:
        hit = np.flatnonzero((self.node_ids == node_id) & (self.views == view))
        if len(hit) == 0:
            raise KeyError(f"no model ({node_id}, {view}) in the index")
        return int(hit[0])


def tfidf_vectors(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """idf (K,) over the models (a word's document frequency at any scale) and the
    L2-normalised tf-idf vectors (M, S, K) of word counts (M, S, K)."""
    m = max(len(counts), 1)
    df = np.count_nonzero(counts.sum(axis=1), axis=0)
    idf = np.log((1.0 + m) / (1.0 + df)).astype(np.float32) + np.float32(1.0)
    tf = counts / np.maximum(counts.sum(axis=-1, keepdims=True), 1.0)
    return idf, _normalised(tf * idf)


def _normalised(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return (v / np.maximum(norm, 1e-12)).astype(np.float32)


def word_counts(lines_px: np.ndarray, words: np.ndarray, pgh: PGHParams,
                max_lines: int = 300) -> np.ndarray:
    """Word counts (K,) of a line set's K longest lines."""
    lines = np.asarray(lines_px, dtype=np.float64).reshape(-1, 4)
    lines = lines[longest_lines(lines, max_lines)]
    return np.bincount(assign_words(pgh.sqrt_pgh(lines), words),
                       minlength=len(words)).astype(np.float32)


ModelSegments = Callable[[int, int], np.ndarray]
"""(node id, view) -> the model's 3D segments (N, 2, 3) m."""


def build_index(tmap: TopologicalMap, segments: ModelSegments, *, rig: StereoRig | None = None,
                pgh: PGHParams | None = None, params: VocabularyParams | None = None,
                scales: Sequence[float] = DEFAULT_SCALES) -> ModelIndex:
    """The words of the map (k-means over its models' lines at scale 1) and every model's
    word counts at each scale. Seconds for a 72 × 12 map (one PGH per model and scale)."""
    rig, pgh, params = rig or StereoRig(), pgh or PGHParams(), params or VocabularyParams()
    keys = [(n.id, v) for n in tmap.nodes for v in range(len(n.models))]
    segs = {k: np.asarray(segments(*k), dtype=np.float64).reshape(-1, 2, 3) for k in keys}
    scales = tuple(float(s) for s in scales)
    if 1.0 not in scales:
        raise ValueError("the scales must hold 1 (the words are drawn at the model's own)")
    unit = scales.index(1.0)
    lines = {k: model_lines_px(segs[k], rig, params, scales) for k in keys}
    sqrt = {k: [pgh.sqrt_pgh(x) for x in lines[k]] for k in keys}
    words = build_words([sqrt[k][unit] for k in keys], params)
    counts = np.zeros((len(keys), len(scales), len(words)), np.float32)
    for i, k in enumerate(keys):
        for j in range(len(scales)):
            counts[i, j] = np.bincount(assign_words(sqrt[k][j], words), minlength=len(words))
    idf, tfidf = tfidf_vectors(counts)
    return ModelIndex(
        words=words, scales=np.asarray(scales, float), counts=counts, idf=idf, tfidf=tfidf,
        node_ids=np.array([k[0] for k in keys], np.intp),
        views=np.array([k[1] for k in keys], np.intp),
        directions_rad=np.array([tmap.node(k[0]).view_direction_rad(k[1]) for k in keys]),
        n_lines=np.array([len(lines[k][unit]) for k in keys], np.intp),
        depth_m=np.array([float(segs[k][..., 2].mean()) if len(segs[k]) else 0.0
                          for k in keys]))


def scene_vectors(scenes_px: Sequence[np.ndarray], index: ModelIndex, pgh: PGHParams,
                  max_lines: int = 300) -> np.ndarray:
    """The L2-normalised tf-idf vectors (V, K) of the turn's scenes."""
    counts = np.stack([word_counts(s, index.words, pgh, max_lines) for s in scenes_px])
    tf = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0)
    return _normalised(tf * index.idf)


def similarities(vectors: np.ndarray, index: ModelIndex) -> np.ndarray:
    """Cosine (V, M) of every scene view against every model, the best over its scales."""
    return np.einsum("vk,msk->vms", vectors, index.tfidf).max(axis=2)


def matching_views(headings_rad: np.ndarray, directions_rad: np.ndarray) -> np.ndarray:
    """For each model direction (M,), the turn's view (index into `headings_rad`) that
    looked nearest that way."""
    diff = np.angle(np.exp(1j * (directions_rad[:, None] - headings_rad[None, :])))
    return np.abs(diff).argmin(axis=1)


@dataclass(frozen=True)
class NodeScore:
    node: int
    score: float
    #: the view offset (in steps of the turn) that scored best
    offset: int


def rank_nodes(sims: np.ndarray, headings_rad: np.ndarray, index: ModelIndex, *,
               offsets: Sequence[int] = (-1, 0, 1), min_model_lines: int = 25) -> list[NodeScore]:
    """Every node of the index, best first: the sum over its models (with at least
    `min_model_lines` lines) of the similarity of the turn's view that looked the same way,
    shifted by a view offset common to all of them (the best of `offsets`).

    `headings_rad` (V,) must be the turn's evenly spaced headings in capture order."""
    v = len(headings_rad)
    base = matching_views(headings_rad, index.directions_rad)  # (M,)
    usable = index.n_lines >= min_model_lines
    rows = np.arange(len(base))
    nodes, inverse = np.unique(index.node_ids, return_inverse=True)
    per_offset = []
    for off in offsets:
        s = np.where(usable, sims[(base + off) % v, rows], 0.0)
        per_offset.append(np.bincount(inverse, weights=s, minlength=len(nodes)))
    table = np.stack(per_offset)  # (O, N)
    best = table.argmax(axis=0)
    score = table[best, np.arange(len(nodes))]
    order = np.lexsort((nodes, -score))
    return [NodeScore(int(nodes[i]), float(score[i]), int(offsets[best[i]])) for i in order]


def rank_nodes_reference(sims: np.ndarray, headings_rad: Sequence[float], index: ModelIndex, *,
                         offsets: Sequence[int] = (-1, 0, 1),
                         min_model_lines: int = 25) -> list[NodeScore]:
    """:func:`rank_nodes` in plain loops (the oracle of its tests)."""
    v = len(headings_rad)
    totals: dict[int, dict[int, float]] = {}
    for m in range(len(index.node_ids)):
        node = int(index.node_ids[m])
        per = totals.setdefault(node, {off: 0.0 for off in offsets})
        if index.n_lines[m] < min_model_lines:
            continue
        d = float(index.directions_rad[m])
        k = min(range(v), key=lambda j: abs(math.remainder(d - headings_rad[j], math.tau)))
        for off in offsets:
            per[off] += float(sims[(k + off) % v, m])
    out = []
    for node, per in totals.items():
        off = max(offsets, key=lambda o: (per[o], -list(offsets).index(o)))
        out.append(NodeScore(node, per[off], off))
    out.sort(key=lambda s: (-s.score, s.node))
    return out
