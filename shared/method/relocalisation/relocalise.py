"""Relocalisation of a robot whose place is unknown (DESIGN §8; issue 10 "the kidnapped robot").

1. **Turn and capture** (:func:`capture_turn`): the robot turns on the spot by compass in
   `views` steps (24 of 15°: DESIGN §8 measured recall@5 0.80 → 0.95 against 12 of 30°) and
   captures a scene at each, keeping the compass heading of each.
2. **Shortlist** (:mod:`shared.method.relocalisation.shortlist`): every model of the map ranked by
   tf-idf over bags of PGH words; the nodes by voting over the views with one view offset.
3. **Confirm** (:func:`confirm_jobs`, :func:`decide`): the best `shortlist` nodes (3) with the
   full recognition (paper §3.2, ``run_job``) on every model of theirs with at least
   `min_model_lines` lines (or the `confirm_views` the shortlist scored best), each against the turn's view that looked the same way. "Some view
   trusted" is no evidence on its own (DESIGN §8: 14 % of jobs against far-away nodes came back
   trusted), so a candidate scores the sum of its trusted views' margins over the trust
   threshold; the robot's position is estimated from the trusted views' scales (the robot is
   ``depth · (1 − 1/scale)`` ahead of the node along each view direction, least squares), and
   the answer is the node nearest that estimate. Below `lost_margin` the answer is **lost**:
   never a guessed node.
   A position more than `max_offset_m` from its candidate is no answer either. A robot lost
   with a hint (a position) steps `retry_step_m` towards its best candidate and looks again,
   `retries` times (:func:`locate`: steps 1–3 with the second look); given a probe, it servos
   onto that candidate instead, which a candidate put beyond `max_offset_m` is worth too.
4. **Approach** (:mod:`shared.method.relocalisation.approach`): turn to the chosen view of the
   answer, drive open loop to the approach standoff from the estimated position, and servo
   onto the node with the visual loops; a named node not reached is looked for again from
   where the loops left the robot (`looks_after_miss`), and a robot that reaches no node it
   named is lost.

Pure but for the ports: the confirmation runs through a callable (in process:
:class:`InProcessConfirmer`; the controller sends the jobs to its worker pool).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shared.method.camera import StereoRig
from shared.method.local_navigation import DatabaseCache
from shared.method.navigation import (
    Canceled,
    NavigationParams,
    turn_to,
)
from shared.method.ports import Base, Sensor
from shared.method.recognition import (
    DatabaseParams,
    PGHParams,
    PreparedScene,
    RecognitionParams,
    RecognitionResult,
    build_model_database,
    prepare_scene,
    run_job,
)
from shared.method.relocalisation.shortlist import (
    ModelIndex,
    NodeScore,
    matching_views,
    rank_nodes,
    scene_vectors,
    similarities,
)
from shared.method.topomap import Node, TopologicalMap

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RelocalisationParams:
    """DESIGN §8's recipe, in numbers."""

    #: views of the turn on the spot (24: every 15°)
    views: int = 24
    #: nodes of the shortlist confirmed with the full recognition. 3: on worlds 0 and 1
    #: (42 starts, `paper`) the true nearest node was in the shortlist's first 3 in 40, in
    #: its first 6 in 40, and the answers from the first 3 equalled those from the first 5
    #: but for one start named a neighbour 0.6 m off (40 % fewer jobs)
    shortlist: int = 3
    #: view offsets (in turn steps) the shortlist searches: the compass error and the map's
    #: heading drift are a few degrees, under half a step
    offsets: tuple[int, ...] = (-1, 0, 1)
    #: models with fewer lines are neither voted with nor confirmed
    min_model_lines: int = 25
    #: models confirmed per candidate: those the shortlist scored best (a database build and
    #: a job each, ~0.1 s on an idle core). 12, every model of enough lines (DESIGN §8):
    #: measured on world 0 (60 trials, `paper`, load ~12) correct 0.90 / lost 0.10 / wrong 0
    #: in 12.5 s median compute, against 0.85 / 0.15 / 0 in 7.2 s with the best 6
    confirm_views: int = 12
    #: the best candidate's summed trust margins below this: lost
    lost_margin: float = 0.6
    #: a position estimated farther than this from the candidate whose views gave it is no
    #: answer (lost, and no hint): the confirming scale range is a robot within ~1.2 m of a
    #: node. Measured (worlds 0 and 1, 80 trials, `paper`): the answers that stood on their
    #: node came from candidates ≤ 1.21 m from it; the one that did not, 2.98 m
    max_offset_m: float = 2.0
    #: a lost robot with a hint (its best candidate had trusted views, so a position) steps
    #: this far towards that candidate's node and looks again, this many times (`locate`)
    retry_step_m: float = 0.4
    retries: int = 1
    #: a lost robot given a probe (`locate`) servos onto its best candidate instead, on that
    #: candidate's best trusted view, for at most this many control steps, and looks again
    #: from there: the hint's position is a poor guide (world 2, `paper`: the first looks of
    #: the lost robots put them 0.8–1.6 m from where they stood, and the step towards the
    #: node took three of five farther from it), where the visual loops home onto the node,
    #: whose views then match its models as in the exploration
    probe_steps: int = 80
    #: an answer whose summed margin is below this is probed too (given a probe and a retry
    #: left), and the look from where the loops leave the robot decides (the same bar). 1.0:
    #: of the 18 answers under it in 160 starts of worlds 0–3 (`paper`), 2 were wrong (world
    #: 3: 0.80 and 0.77, the true node third in the shortlist); probed, 17 were correct
    #: (margins 0.77–6.7 on the second look) and one of the two wrong became lost, the other
    #: correct (the robot servoed onto the node it named); 0 keeps every answer
    weak_margin: float = 1.0
    #: a candidate whose views put the robot beyond `max_offset_m` is probed too (given a
    #: probe and a retry left), as a lost robot's best candidate is: the second look decides.
    #: Worlds 8 and 9 (`paper`, 40 starts each): one such start each, lost after one look;
    #: probed, both correct. False: lost after the first look
    probe_far: bool = True
    #: a named node the approach does not reach: look again from where the loops left the
    #: robot and approach that look's node, this many times; then lost (see
    #: `approach.reach_named_node`). World 5 (`paper`, 40 starts): 2 approaches missed,
    #: both reached the second look's node. 0: the first miss is lost
    looks_after_miss: int = 1
    #: a trusted view adds its margin over the trust threshold (True) or over the floor
    #: (False: DESIGN §8's wording; more answers, and wrong ones: see `trust_margin`)
    margin_over_trust: bool = True
    #: the scale range searched by the confirming jobs: a robot within ~1.2 m of a node
    #: (scale = scene size / model size)
    scale_range: tuple[float, float] = (0.6, 1.7)
    max_scene_lines: int = 300


@dataclass(frozen=True)
class TurnViews:
    """The turn's scenes (V lines arrays (K, 4) px) and the compass heading of each (V,)."""

    headings_rad: np.ndarray
    scenes_px: tuple[np.ndarray, ...]


def capture_turn(sensor: Sensor, base: Base, params: RelocalisationParams | None = None,
                 nav_params: NavigationParams | None = None,
                 should_cancel: Callable[[], bool] | None = None) -> TurnViews:
    """Turn on the spot by compass through `params.views` even steps from the heading the
    robot has, capturing a scene after each turn (the first where it stands). Raises
    Canceled before a step when `should_cancel` says so."""
    params, nav_params = params or RelocalisationParams(), nav_params or NavigationParams()
    start = base.compass_rad()
    step = math.tau / params.views
    headings, scenes = [], []
    for k in range(params.views):
        _check_cancel(should_cancel)
        if k:
            turn_to(base, start + k * step, nav_params)
        headings.append(base.compass_rad())
        scenes.append(np.asarray(sensor.capture(), dtype=np.float64).reshape(-1, 4))
    return TurnViews(np.array(headings), tuple(scenes))


def _check_cancel(should_cancel: Callable[[], bool] | None) -> None:
    if should_cancel is not None and should_cancel():
        raise Canceled("relocalisation canceled")


def shortlist(turn: TurnViews, index: ModelIndex, pgh: PGHParams,
              params: RelocalisationParams) -> tuple[list[NodeScore], np.ndarray]:
    """The `params.shortlist` best nodes of the tf-idf ranking (DESIGN §8), and the
    similarities (V, M) of every view against every model."""
    sims = similarities(scene_vectors(turn.scenes_px, index, pgh, params.max_scene_lines), index)
    return rank_nodes(sims, turn.headings_rad, index, offsets=params.offsets,
                      min_model_lines=params.min_model_lines)[:params.shortlist], sims


@dataclass(frozen=True)
class ConfirmJob:
    """One confirming recognition: the turn's view `scene` against model (node, view)."""

    node: int
    view: int
    scene: int


def confirm_jobs(candidates: Sequence[NodeScore], turn: TurnViews, index: ModelIndex,
                 params: RelocalisationParams, sims: np.ndarray | None = None) -> list[ConfirmJob]:
    """The models with enough lines of the candidate nodes, each against the turn's view that
    looked its way (shifted by the candidate's view offset): the `confirm_views` of each node
    that scored best in the shortlist (`sims` (V, M); all of them without)."""
    v = len(turn.headings_rad)
    match = matching_views(turn.headings_rad, index.directions_rad)
    jobs = []
    for c in candidates:
        rows = [m for m in np.flatnonzero(index.node_ids == c.node)
                if index.n_lines[m] >= params.min_model_lines]
        scene = {m: int((match[m] + c.offset) % v) for m in rows}
        if sims is not None:
            rows = sorted(rows, key=lambda m: -sims[scene[m], m])[:params.confirm_views]
        jobs += [ConfirmJob(c.node, int(index.views[m]), scene[m]) for m in sorted(rows)]
    return jobs


Confirm = Callable[[TurnViews, Sequence[ConfirmJob]], Sequence[RecognitionResult]]
"""Runs the confirming jobs (in process or on a worker pool), one result per job, in order."""


@dataclass(frozen=True)
class Candidate:
    """A confirmed candidate: its shortlist score, summed trust margins and trusted views."""

    node: int
    shortlist_score: float
    margin_sum: float
    trusted_views: tuple[int, ...]
    #: the trusted view with the largest margin (None without any)
    best_view: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"node": self.node, "shortlist_score": round(self.shortlist_score, 4),
                "margin_sum": round(self.margin_sum, 4), "trusted_views": list(self.trusted_views),
                "best_view": self.best_view}


@dataclass(frozen=True)
class Localisation:
    """Where relocalisation put the robot: `node` and the `view` to approach it on with
    `confidence` ∈ [0, 1]; or `lost` (node and view None) with the reason in `message`.
    `position_m` is the estimated robot position in the map's frame; `candidates` the
    confirmed shortlist, best first."""

    node: int | None
    view: int | None
    confidence: float
    lost: bool
    position_m: tuple[float, float] | None = None
    candidates: tuple[Candidate, ...] = ()
    message: str = ""
    timings_s: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"node": self.node, "view": self.view, "confidence": round(self.confidence, 4),
                "lost": self.lost,
                "position_m": None if self.position_m is None else
                [round(v, 4) for v in self.position_m],
                "candidates": [c.as_dict() for c in self.candidates], "message": self.message}


def trust_margin(result: RecognitionResult, over_trust_threshold: bool = True,
                 min_margin: float = RecognitionParams().min_margin) -> float:
    """What a job adds to its candidate's evidence (DESIGN §8's "summed trust margins"),
    nothing for an untrusted one: a trusted job's score margin over the trust threshold
    `min_margin` (default), or over the floor (`over_trust_threshold` False).

    Measured on world 0 (`paper`, trials with the approach): over the floor, 32 correct, 2
    wrong and 1 lost of 35 trials, the wrong ones at summed margins 0.62 and 0.68, and 2 wrong
    of 10 on the first 24 nodes; over the threshold, 23 correct, 5 lost and none wrong of 28,
    none wrong of 10 on the first 24 nodes. Wrong answers are what must not happen (the
    issue: wrong ≤ 1 %), so the stricter rule is the default."""
    if not result.trusted:
        return 0.0
    return max(0.0, result.margin - (min_margin if over_trust_threshold else 0.0))


def estimate_offset_m(directions_rad: np.ndarray, forward_m: np.ndarray,
                      weights: np.ndarray) -> np.ndarray:
    """The robot's offset (2,) from a node, from how far ahead of it (`forward_m`) each view
    (direction `directions_rad`) puts the robot: weighted least squares, the minimum-norm
    solution when the views span one direction only."""
    a = np.stack([np.cos(directions_rad), np.sin(directions_rad)], axis=1)
    w = np.sqrt(np.maximum(weights, 0.0))
    sol, *_ = np.linalg.lstsq(a * w[:, None], forward_m * w, rcond=1e-3)
    return sol


def decide(tmap: TopologicalMap, index: ModelIndex, candidates: Sequence[NodeScore],
           jobs: Sequence[ConfirmJob], results: Sequence[RecognitionResult],
           params: RelocalisationParams,
           nav_params: NavigationParams | None = None) -> Localisation:
    """The answer from the confirming jobs' results (see the module's step 3)."""
    nav_params = nav_params or NavigationParams()
    def margin(r: RecognitionResult) -> float:
        return trust_margin(r, params.margin_over_trust)

    by_node: dict[int, list[tuple[ConfirmJob, RecognitionResult]]] = {}
    for job, res in zip(jobs, results, strict=True):
        by_node.setdefault(job.node, []).append((job, res))
    confirmed = []
    for c in candidates:
        pairs = by_node.get(c.node, [])
        trusted = [(j, r) for j, r in pairs if margin(r) > 0]
        confirmed.append(Candidate(c.node, c.score,
                                   float(sum(margin(r) for _, r in trusted)),
                                   tuple(j.view for j, _ in trusted),
                                   max(trusted, key=lambda p: margin(p[1]))[0].view
                                   if trusted else None))
    confirmed.sort(key=lambda c: (-c.margin_sum, -c.shortlist_score))
    best = confirmed[0] if confirmed else None
    position = None
    if best is not None and best.trusted_views:
        # the robot's position from the best candidate's trusted views: the answer's, or a
        # lost robot's hint of where to step to look again (`locate`)
        pairs = [(j, r) for j, r in by_node[best.node] if margin(r) > 0]
        m_rows = [index.row(best.node, j.view) for j, _ in pairs]
        forward = np.array([index.depth_m[m] * (1.0 - 1.0 / r.scale) for m, (_, r) in
                            zip(m_rows, pairs, strict=True)])
        offset = estimate_offset_m(index.directions_rad[m_rows], forward,
                                   np.array([margin(r) for _, r in pairs]))
        node = tmap.node(best.node)
        position = np.array([node.pose.x_m, node.pose.y_m]) + offset
        if float(np.hypot(*offset)) > params.max_offset_m:
            return Localisation(None, None, _confidence(best.margin_sum, params), True, None,
                                tuple(confirmed),
                                f"lost: the views of candidate {best.node} put the robot "
                                f"{float(np.hypot(*offset)):.2f} m from it, beyond "
                                f"{params.max_offset_m:g} m: not credible")
    if best is None or position is None or best.margin_sum < params.lost_margin:
        score = best.margin_sum if best is not None else 0.0
        return Localisation(None, None, _confidence(score, params), True,
                            None if position is None else (float(position[0]),
                                                           float(position[1])),
                            tuple(confirmed),
                            f"lost: the best candidate's summed trust margin {score:.2f} is "
                            f"below {params.lost_margin:g}")
    answer = tmap.node(nearest_node_id(tmap, position))
    best_view_dir = node.view_direction_rad(max(pairs, key=lambda p: p[1].margin)[0].view)
    view = approach_view(answer, position, best_view_dir, index, nav_params)
    return Localisation(answer.id, view, _confidence(best.margin_sum, params), False,
                        (float(position[0]), float(position[1])), tuple(confirmed),
                        f"node {answer.id} (candidate {best.node}, summed trust margin "
                        f"{best.margin_sum:.2f})")


def _confidence(margin_sum: float, params: RelocalisationParams) -> float:
    """Summed margin → [0, 1], 0.5 at the lost threshold."""
    return float(np.clip(margin_sum / (2.0 * params.lost_margin), 0.0, 1.0))


def nearest_node_id(tmap: TopologicalMap, xy_m: np.ndarray) -> int:
    xy = np.array([[n.pose.x_m, n.pose.y_m] for n in tmap.nodes])
    return int(tmap.nodes[int(np.argmin(np.hypot(*(xy - np.asarray(xy_m)).T)))].id)


def approach_view(node: Node, position_m: np.ndarray, fallback_rad: float, index: ModelIndex,
                  nav_params: NavigationParams) -> int:
    """The model of `node` to approach it on: best aligned with the way from the estimated
    position to the node (the robot comes from behind it, as between nodes), or with
    `fallback_rad` when the robot is about on it; among the models rich and deep enough to
    servo on (`NavigationParams.min_model_segments`, `min_model_depth_m`)."""
    d = np.array([node.pose.x_m, node.pose.y_m]) - np.asarray(position_m)
    standoff = nav_params.approach_standoff_m or 0.0
    direction = math.atan2(d[1], d[0]) if np.hypot(*d) > max(standoff, 0.15) else fallback_rad
    rows = np.flatnonzero(index.node_ids == node.id)
    ok = [m for m in rows if index.n_lines[m] >= nav_params.min_model_segments
          and index.depth_m[m] >= nav_params.min_model_depth_m] or list(rows)
    diff = [abs(math.remainder(index.directions_rad[m] - direction, math.tau)) for m in ok]
    return int(index.views[ok[int(np.argmin(diff))]])


def relocalise(turn: TurnViews, tmap: TopologicalMap, index: ModelIndex, confirm: Confirm,
               params: RelocalisationParams | None = None, *, pgh: PGHParams | None = None,
               nav_params: NavigationParams | None = None,
               clock: Callable[[], float] | None = None) -> Localisation:
    """Steps 2 and 3 of the module: shortlist, confirm, decide."""
    import time

    clock = clock or time.perf_counter
    params = params or RelocalisationParams()
    t0 = clock()
    cands, sims = shortlist(turn, index, pgh or PGHParams(), params)
    t1 = clock()
    jobs = confirm_jobs(cands, turn, index, params, sims)
    results = list(confirm(turn, jobs))
    t2 = clock()
    loc = decide(tmap, index, cands, jobs, results, params, nav_params)
    timings = {"shortlist_s": t1 - t0, "confirm_s": t2 - t1, "jobs": float(len(jobs))}
    return Localisation(loc.node, loc.view, loc.confidence, loc.lost, loc.position_m,
                        loc.candidates, loc.message, timings)


def step_towards(base: Base, from_xy_m: Sequence[float], to_xy_m: Sequence[float],
                 max_m: float, nav_params: NavigationParams) -> float:
    """Drive open loop (holonomic, heading kept) from `from_xy_m` towards `to_xy_m` in the
    map's frame, at most `max_m`, the compass giving the robot's heading in that frame as in
    the turn; returns the distance driven [m]."""
    d = np.asarray(to_xy_m, float) - np.asarray(from_xy_m, float)
    dist = float(np.hypot(*d))
    if dist < 1e-3 or max_m <= 0:
        return 0.0
    d *= min(1.0, max_m / dist)
    theta = base.compass_rad()
    c, s = math.cos(theta), math.sin(theta)
    fwd, left = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    steps = math.ceil(min(dist, max_m) / (nav_params.approach_speed_mps * nav_params.period_s))
    for _ in range(steps):
        base.command(fwd / (steps * nav_params.period_s), left / (steps * nav_params.period_s),
                     0.0)
    return min(dist, max_m)


Probe = Callable[[int, int], bool]
"""probe(node, view): bring the robot onto `node` by its model `view` with the visual loops
(:func:`servo_probe`); whether it got there. Raises Canceled."""


def locate(sensor: Sensor, base: Base, tmap: TopologicalMap, index: ModelIndex,
           confirm: Confirm, params: RelocalisationParams | None = None, *,
           pgh: PGHParams | None = None, nav_params: NavigationParams | None = None,
           clock: Callable[[], float] | None = None,
           should_cancel: Callable[[], bool] | None = None,
           probe: Probe | None = None) -> Localisation:
    """Steps 1–3 with a second look: turn and capture, then :func:`relocalise`; a robot that
    comes out lost but with a hint — its best candidate's trusted views put it somewhere, or
    (given a probe, `probe_far`) beyond `max_offset_m` — or, given a probe, with an answer
    under `weak_margin`, moves and tries again, `retries` times: with a `probe`, it servos
    onto that candidate on
    its best trusted view (`RelocalisationParams.probe_steps`); without, it steps
    `retry_step_m` towards the candidate's node from the estimated position. The threshold
    is the same each time: a second look never lowers the bar, and the answer is the node
    the last look's evidence names wherever the robot went. Timings add up over the attempts
    (and count them, and the probes that reached their node). Raises Canceled between steps
    when `should_cancel` says so."""
    params, nav_params = params or RelocalisationParams(), nav_params or NavigationParams()
    total: dict[str, float] = {}
    for attempt in range(params.retries + 1):
        turn = capture_turn(sensor, base, params, nav_params, should_cancel)
        loc = relocalise(turn, tmap, index, confirm, params, pgh=pgh, nav_params=nav_params,
                         clock=clock)
        for k, v in loc.timings_s.items():
            total[k] = total.get(k, 0.0) + v
        total["attempts"] = attempt + 1.0
        weak = (not loc.lost and probe is not None and bool(loc.candidates)
                and loc.candidates[0].margin_sum < params.weak_margin)
        best = loc.candidates[0] if loc.candidates else None
        # a hint: a position to step from or probe from; a candidate whose views put the
        # robot beyond `max_offset_m` gives none, but (`probe_far`) a trusted view to probe
        far_probe = params.probe_far and probe is not None and best is not None and \
            best.best_view is not None
        if (not loc.lost and not weak) or attempt == params.retries or (
                loc.position_m is None and not far_probe):
            break
        _check_cancel(should_cancel)
        assert best is not None  # (a hint comes from the best candidate)
        if probe is not None and best.best_view is not None:
            reached = probe(best.node, best.best_view)
            total["probes_reached"] = total.get("probes_reached", 0.0) + float(reached)
            log.info("lost (%s): servoed towards node %d on view %d (%s) to look again",
                     loc.message, best.node, best.best_view,
                     "reached" if reached else "not reached")
            continue
        assert loc.position_m is not None  # (without a probe, only a position is a hint)
        target = tmap.node(best.node).pose
        moved = step_towards(base, loc.position_m, (target.x_m, target.y_m),
                             params.retry_step_m, nav_params)
        log.info("lost (%s): stepped %.2f m towards node %d to look again", loc.message, moved,
                 best.node)
    return replace(loc, timings_s=total)


class InProcessConfirmer:
    """:data:`Confirm` in this process: ``run_job`` at view angle 0 on each model's scaled
    database, cached. A database holds the entries of the confirming scale range only
    (`RelocalisationParams.scale_range`; the job labels against those and no others, so the
    results equal those on the full database of the recognition workers: tested), and each
    turn's view is prepared (its PGHs) once for every job on it."""

    def __init__(self, tmap: TopologicalMap, *, rig: StereoRig | None = None,
                 database_params: DatabaseParams | None = None,
                 recognition: RecognitionParams | None = None,
                 params: RelocalisationParams | None = None, cache_size: int = 96) -> None:
        self.map, self.rig = tmap, rig or StereoRig()
        self.params = params or RelocalisationParams()
        lo, hi = self.params.scale_range
        base = database_params or DatabaseParams()
        self.database_params = replace(base, scale_min=max(base.scale_min, lo),
                                       scale_max=min(base.scale_max, hi))
        self.recognition = recognition or RecognitionParams()
        self.cache = DatabaseCache(cache_size)

    def database(self, node: int, view: int):
        seg = self.map.node(node).models[view].segments_cam_m
        return self.cache.get((node, view), 0.0, lambda: build_model_database(
            seg, 0.0, self.database_params, rig=self.rig))

    def __call__(self, turn: TurnViews, jobs: Sequence[ConfirmJob]) -> list[RecognitionResult]:
        prepared: dict[int, PreparedScene] = {}
        out = []
        for j in jobs:
            if j.scene not in prepared:
                prepared[j.scene] = prepare_scene(turn.scenes_px[j.scene],
                                                  self.database_params.pgh,
                                                  self.recognition.max_scene_lines)
            out.append(run_job(prepared[j.scene], self.database(j.node, j.view),
                               self.recognition, scale_range=self.params.scale_range))
        return out
