"""Step 2 of paper §3.2: the out-of-plane orientation search (Eq. 3/4).

Three jobs (:func:`shared.method.recognition.job.run_job`) match the scene against the model seen
at out-of-plane view angles (−a, 0, +a) (:func:`shared.method.recognition.projection.model_view`),
giving the scores b−, b0, b+. Coarse to fine: while b0 is the largest the level a halves, down
to a_min; at the finest level the estimate is the vertex of the parabola b = f(a) through the
three samples (:func:`parabola_vertex`), elsewhere ∓a. A positive estimate means the robot is
LEFT of the node.

The coarse-to-fine level is carried from step to step by the navigator
(:mod:`shared.method.local_navigation`, which uses this step) as an :class:`OutOfPlaneLevel`;
its settings are whatever has the four fields of :class:`OutOfPlaneSchedule` (the navigator's
`NavigatorParams`). So this package imports nothing of the navigator above it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from shared.method.recognition.job import RecognitionResult


class OutOfPlaneSchedule(Protocol):
    """The coarse-to-fine settings: view angles from `a_max_deg` down to `a_min_deg`, a level
    that misses b0 `regrow_after` steps in a row doubles, scores averaged with
    `score_smoothing` the weight of the newest."""

    @property
    def a_min_deg(self) -> float: ...

    @property
    def a_max_deg(self) -> float: ...

    @property
    def regrow_after(self) -> int: ...

    @property
    def score_smoothing(self) -> float: ...


class _AtLevel(Protocol):
    @property
    def a_deg(self) -> float: ...


@dataclass(frozen=True)
class OutOfPlaneLevel:
    """The coarse-to-fine level carried from step to step."""

    a_deg: float
    #: consecutive steps at this level without b0 the largest
    off_peak_steps: int = 0
    #: the scores (b−, b0, b+) at this level, smoothed over steps (None after a level change)
    scores: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class OutOfPlaneEstimate:
    """The out-of-plane step: scores (b−, b0, b+) at (−a, 0, +a) and the signed estimate."""

    a_deg: float
    scores: tuple[float, float, float]
    #: signed angle of the best-matching model view [deg]; > 0: robot left of the node
    angle_deg: float
    #: True at the finest level with b0 the largest (the parabola vertex was used)
    fine: bool
    #: curvature of the parabola, −b'' [1/deg²] (≤ 0: not a peak; small: a flat top)
    curvature_per_deg2: float
    #: the odd signal b+ − b− (robust under noise)
    odd: float


def job_angles(state: _AtLevel) -> tuple[float, float, float]:
    """The out-of-plane view angles (deg) of this step's three jobs: (−a, 0, +a)."""
    return (-state.a_deg, 0.0, state.a_deg)


def parabola_vertex(a_deg: float, b_minus: float, b0: float, b_plus: float) -> tuple[float, float]:
    """Vertex and curvature of b = f(a) through (−a, b−), (0, b0), (a, b+) (DESIGN §4).

    Returns (vertex a_p [deg], curvature −f'' [1/deg²]); the vertex is NaN when the three
    points do not make a peak (curvature ≤ 0). With b0 the largest, |a_p| ≤ a/2.
    """
    curv = (2.0 * b0 - b_plus - b_minus) / (a_deg * a_deg)
    if curv <= 0.0:
        return math.nan, curv
    return a_deg * (b_plus - b_minus) / (2.0 * (2.0 * b0 - b_plus - b_minus)), curv


def out_of_plane(
    results: Sequence[RecognitionResult], state: OutOfPlaneLevel, params: OutOfPlaneSchedule
) -> tuple[OutOfPlaneEstimate, OutOfPlaneLevel]:
    """Eq. 3/4: the signed out-of-plane estimate and the next coarse-to-fine level.

    Coarse levels (a > a_min): b0 on top → estimate 0 and halve a (not below a_min); b− or
    b+ on top → ∓a. Finest level: b0 on top → the parabola vertex; otherwise ∓a_min.
    A level that keeps missing b0 `regrow_after` steps in a row doubles (up to a_max).
    The decisions use the scores averaged over the steps spent at this level
    (`score_smoothing`, the weight of the newest).
    """
    raw = np.array([float(r.score) for r in results])
    if state.scores is not None:
        w = params.score_smoothing
        raw = w * raw + (1.0 - w) * np.asarray(state.scores)
    bm, b0, bp = (float(v) for v in raw)
    a = state.a_deg
    vertex, curv = parabola_vertex(a, bm, b0, bp)
    at_min = a <= params.a_min_deg + 1e-9
    top = int(np.argmax([bm, b0, bp]))
    if top == 1:
        fine = at_min
        angle = vertex if at_min else 0.0
        next_a = a if at_min else max(0.5 * a, params.a_min_deg)
        off = 0
    else:
        fine = False
        angle = -a if top == 0 else a
        off = state.off_peak_steps + 1
        next_a = a
        if off >= params.regrow_after and a < params.a_max_deg - 1e-9:
            next_a, off = min(2.0 * a, params.a_max_deg), 0
    est = OutOfPlaneEstimate(a, (bm, b0, bp), float(angle), fine, float(curv), bp - bm)
    kept = (bm, b0, bp) if next_a == a else None
    return est, replace(state, a_deg=next_a, off_peak_steps=off, scores=kept)
