"""The declared search space of the Monte-Carlo optimisation (docs/tuning.md), in one place.

The paper's future work varies "control parameter settings" over many simulations. Every
parameter a study may vary is declared here once, by the dotted path of its field in the
params objects the evaluation takes (:class:`MethodSetting`), with its range, its scale and
why it is worth varying; :func:`suggest` draws a setting from an Optuna trial and
:func:`method_setting` turns a setting (a trial's params, or any dict) into those objects.
The method's defaults lie inside the space (tested), so a study can start from them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from shared.method.local_navigation import NavigatorParams
from shared.method.navigation import NavigationParams
from shared.method.recognition.model_database import DatabaseParams
from shared.method.recognition.params import RecognitionParams

Scale = Literal["linear", "log", "int"]


@dataclass(frozen=True)
class MethodSetting:
    """The params objects one evaluation task takes: the mission runner's, the local
    navigator's (gains, thresholds, coherence), the recognition job's and the database's."""

    navigation: NavigationParams = field(default_factory=NavigationParams)
    navigator: NavigatorParams = field(default_factory=NavigatorParams)
    recognition: RecognitionParams = field(default_factory=RecognitionParams)
    database: DatabaseParams = field(default_factory=DatabaseParams)


@dataclass(frozen=True)
class Parameter:
    """One dimension of the space: `name` is the field's dotted path in MethodSetting."""

    name: str
    low: float
    high: float
    scale: Scale
    why: str

    def contains(self, value: float) -> bool:
        if self.scale == "int" and value != int(value):
            return False
        return self.low <= value <= self.high


SEARCH_SPACE: tuple[Parameter, ...] = (
    # -- control: the loops' rates (gains are scheduled from the model's depth) ---------------
    Parameter("navigator.rate_x", 0.5, 2.0, "log",
              "forward loop rate [1/s]: faster converges in fewer steps, too fast overshoots "
              "on a noisy scale reading"),
    Parameter("navigator.rate_y", 1.0, 4.0, "log",
              "lateral loop rate [1/s]: twice rate_x by default because the out-of-plane "
              "angle reads about half the orbit angle; how much is measured, not derived"),
    Parameter("navigator.rate_theta", 1.25, 5.0, "log",
              "heading loop rate [1/s]: the loop every other waits for (the gate)"),
    Parameter("navigator.rate_theta_i", 0.4, 6.0, "log",
              "heading integral rate [1/s²]: rate_theta²/4 is critically damped for the "
              "default rate only"),
    Parameter("navigator.heading_gate_px", 5.0, 40.0, "log",
              "the lateral loop waits while the heading error exceeds this [px]: a tight "
              "gate costs steps, a wide one couples heading into the lateral reading"),
    # -- the coarse-to-fine schedule and the smoothing of noisy readings ----------------------
    Parameter("navigator.a_max_deg", 2.0, 6.0, "linear",
              "coarsest out-of-plane view angle [deg]: wider sees larger lateral offsets, "
              "costs levels to come down"),
    Parameter("navigator.regrow_after", 1, 6, "int",
              "steps without the centre score on top before the level widens again"),
    Parameter("navigator.score_smoothing", 0.2, 1.0, "linear",
              "weight of the newest (b−, b0, b+) scores: the curve's top is flat and one "
              "draw of noise can flip it"),
    Parameter("navigator.estimate_smoothing", 0.2, 1.0, "linear",
              "weight of the newest estimate in the reached test: smoother is surer, slower"),
    # -- when a node counts as reached (the residuals' floor) ---------------------------------
    Parameter("navigator.reached_after", 1, 5, "int",
              "consecutive steps every constraint must hold: one noisy draw must not end an "
              "approach, more steps cost time"),
    Parameter("navigator.thresholds.scale", 0.003, 0.012, "log",
              "|a_p − 1| threshold (0.006 is 2.4 cm at 4 m): the ΔX residual's floor"),
    Parameter("navigator.thresholds.out_of_plane_deg", 0.1, 0.4, "log",
              "out-of-plane threshold [deg] (0.2° is 1.5 cm at 4 m): the ΔY residual's floor"),
    Parameter("navigator.thresholds.position_px", 1.0, 4.0, "log",
              "|x_m − x_s| threshold [px] (2 px is 0.23°): the Δθ residual's floor"),
    # -- patience and the forward search after untrusted views --------------------------------
    Parameter("navigator.search_after", 1, 6, "int",
              "untrusted steps in a row before the robot creeps forward searching"),
    Parameter("navigator.search_distance_m", 0.0, 0.6, "linear",
              "how far an approach may creep forward searching [m]; 0: it only holds"),
    Parameter("navigation.view_patience_steps", 100, 400, "int",
              "control steps before a reference view is given up for the node's next best"),
    Parameter("navigation.approach_standoff_m", 0.1, 0.6, "linear",
              "the dead-reckoned hop stops this short of the node [m]: the visual loops' "
              "share of the approach"),
    Parameter("navigation.doubt_short_m", 0.03, 0.2, "linear",
              "a node declared reached with the loops' own travel short of the standoff by "
              "more than this is doubted once [m]"),
    # -- recognition's trust and the temporal coherence ---------------------------------------
    Parameter("recognition.min_margin", 0.15, 0.35, "linear",
              "trusted score margin: unrelated scenes reach 0.24, the model's own 0.25–0.6"),
    Parameter("recognition.min_support", 0.35, 0.6, "linear",
              "trusted share of position votes in the peak: unrelated reach 0.39"),
    Parameter("recognition.min_lines", 6, 24, "int",
              "lines agreeing on the scale for a trusted result"),
    Parameter("navigator.coherence.scale_factor", 1.1, 2.0, "log",
              "the next step searches entries within this factor of the last trusted scale: "
              "narrow is cheap, too narrow misses a jump"),
    # -- the scaled model database ------------------------------------------------------------
    Parameter("database.scale_ratio", 1.05, 1.2, "log",
              "spacing of the database's entries: each entry costs one block of the GEMM, "
              "the joint refinement frees the estimate from the grid"),
    Parameter("database.scale_min", 0.35, 0.7, "linear",
              "smallest entry: how far behind the node a scene is still placed"),
    Parameter("database.scale_max", 1.5, 3.0, "linear",
              "largest entry: how far past the node a scene is still placed"),
)

PARAMETERS: dict[str, Parameter] = {p.name: p for p in SEARCH_SPACE}


class Trial(Protocol):
    """The part of `optuna.trial.Trial` a setting is drawn with."""

    def suggest_float(self, name: str, low: float, high: float, *, log: bool = ...) -> float:
        ...

    def suggest_int(self, name: str, low: int, high: int) -> int:
        ...


def suggest(trial: Trial, space: tuple[Parameter, ...] = SEARCH_SPACE) -> dict[str, float]:
    """One setting of every parameter of `space`, drawn by the trial's sampler."""
    values: dict[str, float] = {}
    for p in space:
        if p.scale == "int":
            values[p.name] = trial.suggest_int(p.name, int(p.low), int(p.high))
        else:
            values[p.name] = trial.suggest_float(p.name, p.low, p.high, log=p.scale == "log")
    return values


def _get(obj: Any, path: list[str]) -> Any:
    for part in path:
        obj = getattr(obj, part)
    return obj


def _replaced(obj: Any, path: list[str], value: Any) -> Any:
    head, rest = path[0], path[1:]
    inner = _replaced(getattr(obj, head), rest, value) if rest else value
    return dataclasses.replace(obj, **{head: inner})


def defaults(space: tuple[Parameter, ...] = SEARCH_SPACE) -> dict[str, float]:
    """The method's default value of every parameter of `space` (from the params objects
    themselves, so a changed default is seen here)."""
    base = MethodSetting()
    return {p.name: _get(base, p.name.split(".")) for p in space}


def method_setting(values: Mapping[str, float], base: MethodSetting | None = None
                   ) -> MethodSetting:
    """`base` (default: the method's defaults) with every named parameter set; ValueError
    for a name outside the space or a value outside its range."""
    setting = base or MethodSetting()
    for name, value in values.items():
        p = PARAMETERS.get(name)
        if p is None:
            raise ValueError(f"{name!r} is not a parameter of the search space")
        if not p.contains(value):
            raise ValueError(f"{name} = {value!r} lies outside its range "
                             f"[{p.low}, {p.high}] ({p.scale})")
        typed = int(value) if p.scale == "int" else float(value)
        setting = _replaced(setting, name.split("."), typed)
    return setting
