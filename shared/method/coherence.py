"""Temporal coherence of an approach: search the scale entries near the last trusted estimate.

Between two control steps the robot moves at most 4 cm (0.4 m/s over 0.1 s), and the scene's
scale against a model 2–5 m deep changes by 1–2 %, a fifth of the database's ×1.10 entry
spacing. So once a step of a node's approach is trusted, the next step's labelling (the GEMM
of the scene against the stacked entries, :func:`shared.method.recognition.job.label_scene`) needs
only the entries within a factor `scale_factor` of its scale: 5 of the 15 entries of the
default 0.5–2 database, a third of the GEMM. Each untrusted step in a row squares the factor
(1.25, 1.56, 2.44, 5.96: the whole range by the third), and a new approach starts with the
full search. Whenever the full search's best entry lies in the range, the narrow search
gives exactly its result (a row's label is its own column's argmax).

The other half of the coherence, that only the best-scoring view angle runs the position and
scale Houghs, is :func:`shared.method.recognition.job.run_jobs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CoherenceParams:
    """How far round the last trusted scale the next step searches."""

    enabled: bool = True
    #: entries within this factor of the last trusted scale (×1.25 ≈ ±2 entries at ×1.10)
    scale_factor: float = 1.25
    #: widest factor worth narrowing to; beyond it the search is the full database
    max_factor: float = 4.0


@dataclass(frozen=True)
class CoherenceState:
    """The last trusted scale of this approach (None before the first) and the untrusted
    steps since."""

    scale: float | None = None
    untrusted_steps: int = 0


def scale_range(state: CoherenceState, params: CoherenceParams) -> tuple[float, float] | None:
    """The scale range (lo, hi) the next step searches; None for the full database."""
    if not params.enabled or state.scale is None or not state.scale > 0:
        return None
    log_factor = math.log(params.scale_factor) * 2.0 ** min(state.untrusted_steps, 64)
    if log_factor > math.log(params.max_factor):
        return None
    factor = math.exp(log_factor)
    return state.scale / factor, state.scale * factor


def advance(state: CoherenceState, trusted: bool, scale: float) -> CoherenceState:
    """The state after a step: a trusted one re-centres on its scale, an untrusted one
    widens the range."""
    if trusted and scale > 0:
        return CoherenceState(scale=float(scale), untrusted_steps=0)
    return CoherenceState(scale=state.scale, untrusted_steps=state.untrusted_steps + 1)
