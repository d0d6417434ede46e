"""One recognition job (paper §3.2 steps 1, 3 and 4): a scene against one scaled model database.

Step 1 labels the scene lines against every entry of the database at once and takes the best
entry's scale; step 3 votes the position at that scale, step 4 the scale at that position,
then both again at the jointly refined scale. The result says whether to trust it (`trusted`,
`confidence`). The out-of-plane step (2) combines three such jobs, one per model view angle
(:mod:`shared.method.recognition.out_of_plane`).

Conventions. A labelled scene line is oriented along its model line before it is used (the
in-plane rotation between a model view and a scene is small), so no canonical wrap can flip a
sign. ``scale`` is the size of the scene over the size of the model: > 1 when the robot is
nearer than the node. Pure: numpy in, frozen dataclasses out; randomness from
``RecognitionParams.seed``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from shared.method import pgh
from shared.method.recognition.lines import longest_lines, unit_directions
from shared.method.recognition.model_database import PGHParams, ScaledModelDatabase, entry_scores
from shared.method.recognition.params import RecognitionParams
from shared.method.recognition.position_hough import hough_position, position_votes
from shared.method.recognition.scale_hough import hough_scale, refine_position_scale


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
    #: False for a job of a batch whose steps 3-4 were left to a better-scoring angle
    #: (:func:`run_jobs`): scores and labels only, no position, never trusted
    located: bool = True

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
        d["located"] = bool(d.get("located", True))
        return RecognitionResult(**d)



@dataclass(frozen=True)
class Labelling:
    """Step 1 of one job: the entry scores and the best entry's labelled lines.

    `entry_scores` (E,) NaN for the entries outside the searched scale range; `rows` the
    database rows of the best entry; `model_idx`, `scene_idx` (n,) its base-line indices and
    their labels (indices into the prepared scene), `label_scores` (n,).
    """

    entry_scores: np.ndarray
    best_entry: int
    score: float
    model_idx: np.ndarray
    scene_idx: np.ndarray
    label_scores: np.ndarray
    initial_scale: float


def entry_window(
    database: ScaledModelDatabase, scale_range: tuple[float, float] | None
) -> tuple[int, int]:
    """The entries [lo, hi) whose scale lies in `scale_range` (all of them for None, or when
    none does). The database stacks its entries in order, so their rows are one slice."""
    n = database.n_entries
    if scale_range is None:
        return 0, n
    lo = int(np.searchsorted(database.scales, scale_range[0] * (1 - 1e-9), side="left"))
    hi = int(np.searchsorted(database.scales, scale_range[1] * (1 + 1e-9), side="right"))
    return (lo, hi) if hi > lo else (0, n)


def label_scene(
    scene: PreparedScene, database: ScaledModelDatabase,
    scale_range: tuple[float, float] | None = None,
) -> Labelling | None:
    """Step 1: label the scene lines against every entry in `scale_range` at once (one GEMM
    over their stacked rows); the best entry gives the initial scale. None when the scene or
    the searched entries are empty.

    Restricting the entries changes nothing else: each database row's label is its own
    column's argmax, so the best entry inside the range is labelled exactly as by the full
    search, and equals it whenever the full search's best entry lies in the range.
    """
    db = database
    lo, hi = entry_window(db, scale_range)
    if len(scene.lines) == 0 or hi <= lo:
        return None
    r0, r1 = np.searchsorted(db.entry_of, [lo, hi])
    b = pgh.bhattacharyya_from_sqrt(db.sqrt_pgh[r0:r1], scene.sqrt_pgh)  # (M', Ns)
    scores_w, best, labels = entry_scores(b, db.entry_of[r0:r1] - lo, hi - lo)
    scores = np.full(db.n_entries, np.nan)
    scores[lo:hi] = scores_w
    e = lo + int(np.argmax(scores_w))
    rows = np.flatnonzero(db.entry_of[r0:r1] == e)
    return Labelling(
        entry_scores=scores, best_entry=e, score=float(scores[e]),
        model_idx=db.line_of[r0 + rows], scene_idx=labels[rows],
        label_scores=best[rows].astype(np.float64), initial_scale=float(db.scales[e]),
    )


def locate(
    labelling: Labelling, scene: PreparedScene, database: ScaledModelDatabase,
    params: RecognitionParams,
) -> RecognitionResult:
    """Steps 3 and 4 on the labelled lines of the best entry, and the trust test."""
    rng = np.random.default_rng(params.seed)
    db, lab = database, labelling
    s0 = lab.initial_scale
    # the labelled lines used for position and scale: the best-scored share
    k = max(2, int(round(params.label_fraction * len(lab.label_scores))))
    top = np.sort(np.argsort(-lab.label_scores, kind="stable")[:k])
    mdl = db.base_lines[lab.model_idx[top]]
    d_i = db.distances_px[lab.model_idx[top]]
    scn = scene.lines[lab.scene_idx[top]].copy()
    # orient each scene line along its model line
    um, _ = unit_directions(mdl)
    us, _ = unit_directions(scn)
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

    margin = (lab.score - db.floor) / max(1.0 - db.floor, 1e-9)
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
        entry_scores=lab.entry_scores,
        best_entry=lab.best_entry,
        score=lab.score,
        floor=db.floor,
        margin=float(margin),
        model_lines=lab.model_idx,
        scene_lines=scene.index[lab.scene_idx],
        label_scores=lab.label_scores,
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


def as_unlocated(result: RecognitionResult) -> RecognitionResult:
    """`result` as :func:`run_jobs` gives a job whose steps 3-4 were left to a better-scoring
    angle: its scores and labels, no position or scale (for a pool that located an angle
    that turned out not to be the best)."""
    return replace(
        result, scale=result.initial_scale, position_px=np.array([np.nan, np.nan]),
        n_position_votes=0, position_support=0.0, n_scale_votes=0, scale_support=0.0,
        n_lines=0, confidence=0.0, trusted=False, located=False,
    )


def best_scoring(results: Sequence[RecognitionResult]) -> int:
    """The index of the best-scoring result, as :func:`run_jobs` chooses the one it locates
    (an empty scene or range scores below everything)."""
    return int(np.argmax([r.score if len(r.model_lines) else -np.inf for r in results]))


def _unlocated(
    labelling: Labelling, scene: PreparedScene, db: ScaledModelDatabase
) -> RecognitionResult:
    """The result of a job whose steps 3-4 were not run: scores and labels only."""
    lab = labelling
    return RecognitionResult(
        angle_deg=db.angle_deg, entry_scales=db.scales.copy(), entry_scores=lab.entry_scores,
        best_entry=lab.best_entry, score=lab.score, floor=db.floor,
        margin=float((lab.score - db.floor) / max(1.0 - db.floor, 1e-9)),
        model_lines=lab.model_idx, scene_lines=scene.index[lab.scene_idx],
        label_scores=lab.label_scores, initial_scale=lab.initial_scale,
        scale=lab.initial_scale, position_px=np.array([np.nan, np.nan]),
        model_reference_px=db.reference_px.copy(), n_position_votes=0, position_support=0.0,
        n_scale_votes=0, scale_support=0.0, n_lines=0, confidence=0.0, trusted=False,
        located=False,
    )


def _prepared(
    scene: np.ndarray | PreparedScene, database: ScaledModelDatabase, params: RecognitionParams
) -> PreparedScene:
    if not isinstance(scene, PreparedScene):
        return prepare_scene(scene, database.pgh, params.max_scene_lines)
    if scene.pgh != database.pgh:
        raise ValueError("the scene was prepared with other PGH settings than the database")
    return scene


def run_job(
    scene: np.ndarray | PreparedScene,
    database: ScaledModelDatabase,
    params: RecognitionParams | None = None,
    *,
    scale_range: tuple[float, float] | None = None,
) -> RecognitionResult:
    """One recognition job: a scene (lines (N, 4) px, or prepared) vs one scaled model database.

    Steps 1, 3 and 4 of paper §3.2 (labelling, position, scale), step 1 over the entries in
    `scale_range` (all by default); the out-of-plane step combines three such jobs
    (:func:`shared.method.local_navigation.combine`).
    """
    params = params or RecognitionParams()
    scene = _prepared(scene, database, params)
    lab = label_scene(scene, database, scale_range)
    if lab is None:
        return _empty_result(database, scene)
    return locate(lab, scene, database, params)


def run_jobs(
    scene: np.ndarray | PreparedScene,
    databases: Sequence[ScaledModelDatabase],
    params: RecognitionParams | None = None,
    *,
    scale_range: tuple[float, float] | None = None,
    locate_all: bool = False,
    scores_only: bool = False,
) -> list[RecognitionResult]:
    """The jobs of one scene against several databases (view angles), the scene's PGHs built
    once. Every database is labelled (step 1); steps 3-4 run only on the best-scoring one
    (its angle's position and scale are the ones the out-of-plane step uses) unless
    `locate_all`, or on none with `scores_only` (a pool's worker scoring the angles another
    worker does not locate). The best result equals :func:`run_job`'s on its database; the
    others are `located=False` with the same scores and labels.
    """
    params = params or RecognitionParams()
    if not databases:
        return []
    prepared = _prepared(scene, databases[0], params)
    labs = [label_scene(_prepared(prepared, db, params), db, scale_range) for db in databases]
    scored = [lab.score if lab is not None else -np.inf for lab in labs]
    best = int(np.argmax(scored))
    out = []
    for k, (db, lab) in enumerate(zip(databases, labs, strict=True)):
        if lab is None:
            out.append(_empty_result(db, prepared))
        elif not scores_only and (locate_all or k == best):
            out.append(locate(lab, prepared, db, params))
        else:
            out.append(_unlocated(lab, prepared, db))
    return out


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
