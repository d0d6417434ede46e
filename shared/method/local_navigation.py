"""Local navigation (paper §3.2): three recognition jobs → three control signals → node reached.

One control step:

1. :func:`shared.method.recognition.out_of_plane.job_angles` — the out-of-plane view angles of this
   step, (−a, 0, +a) with a from the coarse-to-fine state.
2. Three :func:`shared.method.recognition.job.run_job` calls, one per angle, each on the model database
   of that angle (separable: a worker pool runs them on other processes).
3. :func:`combine` — out-of-plane orientation from the three scores b−, b0, b+ (Eq. 3/4 with
   the parabola b = f(a) through the three samples,
   :func:`shared.method.recognition.out_of_plane.out_of_plane`), then position and scale from the best-
   scoring job, giving the signals

       U_X = λ · (a_p − 1)        a_p = 1 / scale, the paper's d/p scale (forward when behind)
       U_Y = −μ · a_est           a_est > 0 when the robot is LEFT of the node (move right)
       U_θ = ν · (x_m − x_s) + I  scene right of the model → the robot turned left → turn right

   in robot-frame velocity units (vx, vy in m/s, ω in rad/s; robot x forward, y left).
   I is the heading loop's integral action (below, "Heading drift").
4. :func:`node_reached` — all three below their thresholds, at the finest view angle;
   :func:`advance_reached` applies it over steps to the smoothed errors, `reached_after`
   steps in a row (one noisy draw must not end the approach).

Signs, checked against renders: a model rotated by +a about the vertical (counter-clockwise
from above, :func:`shared.method.recognition.projection.rotate_model`) is what a camera displaced to
the left, facing the model's centroid, sees; the scene is then best matched at +a. A robot behind the
node sees the scene smaller (scale < 1, a_p > 1).

Gains. λ = k_x·Z and μ = k_y·Z turn normalised errors into metres per second with Z the depth
of the model's 3D centroid (the stereo model knows it; the control law itself never measures
the distance to the scene): 1/scale − 1 ≈ ΔX / Z and the out-of-plane angle ≈ ΔY / Z, so the
rates k are in 1/s. ν = k_θ / f.

Coupling (DESIGN §4 study). Heading leaks into the out-of-plane scores and a pure sideways
offset reads 20–45 % small. The loops are arranged so that they agree: the heading loop turns
the robot to face the model (x_s → x_m), which is exactly the "orbit" pose the rotated models
depict, so the out-of-plane reading is cleanest once the heading loop has settled. The lateral
loop is therefore gated — U_Y is held at zero and the coarse-to-fine level frozen while
|x_m − x_s| exceeds `heading_gate_px` (heading first) — and a reading that is small only slows
the lateral loop, it does not move its fixed point. At the node all three errors vanish
together.

Heading drift. The base turns by its own heading drift whenever it moves (DESIGN §3: a
per-robot bias N(0, 0.002 rad/s) plus a random walk of 0.0005 rad/s per √s, twice that under
`double`), and the drift is a bias, not white noise: a proportional heading loop holds the
robot at the error where its command cancels the drift, (x_m − x_s) = −drift / ν. At
ν = 0.005 rad/s per px that is 2 px (the reached threshold) for a drift of 0.01 rad/s, which
the random walk alone reaches within a few minutes of a mission, and a robot held there a few
pixels out is never reached. So the heading loop has integral action, I_k+1 = I_k + ν_i · (x_m − x_s) · T, an estimate of the
drift (rad/s) the command cancels. Its gain is chosen from the loop, not tuned: with the
heading error's dynamics θ' = ω + drift the PI loop's characteristic polynomial is
s² + k_θ s + k_i, critically damped at k_i = k_θ² / 4 (1.56 /s² for k_θ = 2.5 /s: a double
pole at 1.25 /s; sampled at T = 0.1 s the loop's poles are 0.82 and 0.91 per step, the drift
learnt in ~10 control periods of the 16–116 an approach takes). Anti-windup: I
integrates only on trusted steps inside the heading gate (outside it the error is the
approach's, not the drift's), is held over untrusted steps (the drift it estimates does not
change while the robot cannot see; a held robot is at rest, and a zero command has no drift),
is clamped to `heading_integral_max_radps`, and starts from zero with every new reference
(node or view: `set_model`), so neither the compass turn nor the dead-reckoned hop, both open
loop, ever reaches it.

Measured (this module's defaults; start 0.3 m behind, 0.1 m left, 2° turned; a plain
integrator, no base noise): on 48 views of generated worlds 0 and 1 with occlusion, the paper
noise and the calibration error, 44 reached the node in 16–116 steps (mean ≈ 32) with mean
residuals |ΔX| 1.1–1.5 cm, |ΔY| 1.3 cm, |Δθ| 0.2–0.3°; the 4 others were views of under 25
lines, never trusted, so the robot stood still. One sparse view (45 lines) was "reached"
8.7 cm / 2.3° off: the out-of-plane signal of a sparse view is weak.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shared.method import coherence
from shared.method.camera import StereoRig
from shared.method.coherence import CoherenceParams, CoherenceState
from shared.method.ports import LineNoise
from shared.method.recognition import (
    DatabaseParams,
    RecognitionParams,
    RecognitionResult,
    ScaledModelDatabase,
    build_model_database,
    prepare_scene,
    run_jobs,
)
from shared.method.recognition.out_of_plane import (
    OutOfPlaneEstimate,
    OutOfPlaneLevel,
    job_angles,
    out_of_plane,
)

# ------------------------------------------------------------------------------------------
# Parameters, state, outputs
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControlGains:
    """Proportional gains of the three loops and the command limits (DESIGN §3 base)."""

    #: U_X = lambda_mps · (a_p − 1) [m/s per unit of relative scale error]
    lambda_mps: float = 4.0
    #: U_Y = −mu_mps_per_rad · a_est [m/s per rad of out-of-plane angle]
    mu_mps_per_rad: float = 4.0
    #: U_θ = nu_radps_per_px · (x_m − x_s) + I [rad/s per px]
    nu_radps_per_px: float = 0.005
    max_speed_mps: float = 0.4
    max_omega_radps: float = 0.5
    #: the heading loop's integral action: I grows by nu_i · (x_m − x_s) per second
    #: [rad/s per px per s]; 0: proportional only. Default: critically damped with
    #: nu_radps_per_px at f = 500 px (k_i = k_θ² / 4, see the module docstring)
    nu_i_radps_per_px_s: float = 2.5**2 / 4.0 / 500.0

    @staticmethod
    def for_depth(
        depth_m: float, *, rate_x: float = 1.0, rate_y: float = 1.0, rate_theta: float = 2.5,
        focal_px: float = 500.0, max_speed_mps: float = 0.4, max_omega_radps: float = 0.5,
        rate_theta_i: float = 2.5**2 / 4.0,
    ) -> ControlGains:
        """Gains giving the loops the rates (1/s; the heading integral 1/s²) for a model whose
        centroid is `depth_m` deep."""
        return ControlGains(rate_x * depth_m, rate_y * depth_m, rate_theta / focal_px,
                            max_speed_mps, max_omega_radps, rate_theta_i / focal_px)


@dataclass(frozen=True)
class Thresholds:
    """Node reached when every estimate is within these (paper: all constraints below)."""

    #: |a_p − 1| (≈ |ΔX| / Z: 0.006 is 2.4 cm at 4 m)
    scale: float = 0.006
    #: |out-of-plane angle| at the finest level [deg] (0.2° is 1.5 cm at 4 m, read small)
    out_of_plane_deg: float = 0.2
    #: |x_m − x_s| [px] (2 px is 0.23° at f = 500 px)
    position_px: float = 2.0
    #: a flatter score curve at the finest level cannot place the node (measured curvatures
    #: of converged approaches in the generated world: 0.0017–0.08 per deg²)
    min_curvature_per_deg2: float = 0.001


@dataclass(frozen=True)
class NavigatorParams:
    """Coarse-to-fine out-of-plane schedule, the heading gate and the loops."""

    #: coarse-to-fine view angles: start at a_max, halve while b0 is the largest, down to a_min.
    #: a_min = 1° measured: a parabola through ±0.5° was biased and unstable under the paper
    #: noise, ±1° gave σ ≈ 0.15–0.2° with the right sign, ±1.5–2° flatter (reads smaller).
    a_max_deg: float = 3.0
    a_min_deg: float = 1.0
    #: at a level finer than a_max, go back up (×2) after this many steps without b0 on top
    regrow_after: int = 3
    #: act only on a trusted estimate (the recognition's trust, `RecognitionResult.trusted`);
    #: False: on every estimate, as the paper does (a step that located nothing still holds)
    trust_gate: bool = True
    #: U_Y waits (and the level stays) while |x_m − x_s| exceeds this [px]
    heading_gate_px: float = 15.0
    #: weight of the newest scores in the per-level moving average of (b−, b0, b+): the top
    #: of the score curve is flat, a 0.01 difference decides, and one draw of noise can flip it
    score_smoothing: float = 0.5
    #: the node is reached when every constraint, smoothed over the fine steps with this
    #: weight of the newest, holds `reached_after` steps in a row (measured per-step noise on
    #: weak views of the generated world: σ 0.3 % scale, 1.5 px position, 0.2–0.5° angle)
    estimate_smoothing: float = 0.4
    reached_after: int = 2
    #: Search. An untrusted best job `search_after` steps in a row creeps the robot forward at
    #: `search_speed_mps`, at most `search_distance_m` per approach (one control period of
    #: `period_s` per step), and otherwise holds it still. The approach by dead reckoning
    #: stops 0.3 m short of the node, facing the reference, so the node lies ahead; and a view
    #: that is untrusted there is most often one whose near side the robot has not reached
    #: yet: world 2, node 52 (a wall end beside the node) keeps 250 scene lines at the node,
    #: 164 at 0.3 m back and 105 at 0.45 m, the margin falls 0.76 → 0.14 → −0.09 and the
    #: robot stood still 600 steps at 0.3 m. One bad draw (a single untrusted step) only holds,
    #: and so does any untrusted step once the latest trusted one put the robot at or past the
    #: node (its scale error within the threshold or negative): a view whose trust flickers
    #: near the node (world 1, node 40, double noise) must not be crept past it.
    search_after: int = 2
    search_speed_mps: float = 0.1
    search_distance_m: float = 0.3
    period_s: float = 0.1
    #: gains from the model's centroid depth (rates below) instead of `gains`
    schedule_gains: bool = True
    rate_x: float = 1.0
    #: twice rate_x: under noise the out-of-plane angle reads about half the orbit angle
    rate_y: float = 2.0
    rate_theta: float = 2.5
    #: the heading loop's integral rate k_i [1/s²]: critically damped with rate_theta,
    #: rate_theta² / 4 (see "Heading drift" above); 0: the proportional loop alone
    rate_theta_i: float = 2.5**2 / 4.0
    #: the integral's clamp [rad/s]: the drift it may cancel. 25× the per-robot drift bias σ
    #: of the paper's base (12× under `double`), twice the random walk's σ over 10 min of a
    #: doubled base (0.001 · √600 = 0.024 rad/s); two thirds of the proportional command at
    #: the heading gate (0.075 rad/s), which it never outweighs
    heading_integral_max_radps: float = 0.05
    gains: ControlGains = field(default_factory=ControlGains)
    thresholds: Thresholds = field(default_factory=Thresholds)
    #: search only the scale entries near the last trusted estimate (shared.method.coherence)
    coherence: CoherenceParams = field(default_factory=CoherenceParams)


@dataclass(frozen=True)
class NavigatorState:
    """Coarse-to-fine state carried from step to step."""

    a_deg: float = 3.0
    #: consecutive steps at this level without b0 the largest
    off_peak_steps: int = 0
    steps: int = 0
    #: the scores (b−, b0, b+) at this level, smoothed over steps (None after a level change)
    scores: tuple[float, float, float] | None = None
    #: consecutive steps with every (smoothed) constraint below its threshold
    reached_streak: int = 0
    #: (a_p − 1, out-of-plane deg, x_m − x_s px) smoothed over consecutive fine, trusted steps
    smoothed: tuple[float, float, float] | None = None
    #: consecutive steps with an untrusted best job, and the distance crept forward searching
    untrusted_steps: int = 0
    searched_m: float = 0.0
    #: a_p − 1 of the latest trusted step (None before the first)
    last_scale_error: float | None = None
    #: the heading loop's integral I [rad/s]: the base's drift it cancels
    heading_integral_radps: float = 0.0

    @staticmethod
    def initial(params: NavigatorParams) -> NavigatorState:
        return NavigatorState(a_deg=params.a_max_deg)


@dataclass(frozen=True)
class Estimates:
    """What one step measured (the three constraints)."""

    out_of_plane: OutOfPlaneEstimate
    #: scene size / model size of the best job (the paper's a_p is its inverse)
    scale: float
    #: x_m − x_s [px]
    dx_px: float
    best_angle_deg: float
    #: the best job's trust; confidence is its confidence, lowered for a flat curve
    trusted: bool
    confidence: float

    @property
    def scale_error(self) -> float:
        """a_p − 1 = 1/scale − 1 (≈ ΔX / Z; > 0 when the robot is behind the node)."""
        return 1.0 / self.scale - 1.0


@dataclass(frozen=True)
class ControlSignals:
    """Robot-frame velocity command: vx forward [m/s], vy left [m/s], ω counter-clockwise
    [rad/s] (U_X, U_Y, U_θ), saturated to the gains' limits."""

    u_x_mps: float
    u_y_mps: float
    u_theta_radps: float

    @staticmethod
    def zero() -> ControlSignals:
        return ControlSignals(0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------------
# The pure step functions
# ------------------------------------------------------------------------------------------


def combine(
    results: Sequence[RecognitionResult],
    state: NavigatorState,
    params: NavigatorParams,
    gains: ControlGains | None = None,
) -> tuple[ControlSignals, Estimates, NavigatorState]:
    """The three jobs at (−a, 0, +a) → control signals, estimates and the next state.

    Position and scale come from the job with the best score (the rotated model that best
    matches). An untrusted best job leaves the state as it was (but for the step and search
    counters) and holds the robot still, or, `search_after` such steps in a row, creeps it
    forward while the search distance lasts (see `NavigatorParams`).
    """
    if len(results) != 3:
        raise ValueError(f"need the results at (-a, 0, +a), got {len(results)}")
    gains = gains or params.gains
    oop, level = out_of_plane(
        results, OutOfPlaneLevel(state.a_deg, state.off_peak_steps, state.scores), params)
    next_state = replace(state, a_deg=level.a_deg, off_peak_steps=level.off_peak_steps,
                         scores=level.scores)
    best = max(results, key=lambda r: r.score)
    confidence = float(best.confidence)
    flat = params.thresholds.min_curvature_per_deg2
    if oop.fine and flat > 0.0:  # a flat top at the finest level says little laterally
        confidence *= float(np.clip(oop.curvature_per_deg2 / (2.0 * flat), 0.0, 1.0))
    est = Estimates(oop, float(best.scale), float(best.dx_px), float(best.angle_deg),
                    bool(best.trusted), confidence)
    # without the trust gate every estimate is acted on; one with no position or scale at all
    # (no votes) gives nothing to act on, and holds
    acted = best.trusted or not params.trust_gate
    if not acted or not (math.isfinite(est.dx_px) and math.isfinite(est.scale)):
        sig, held = _search(state, params, gains)
        return sig, est, held
    # step: the heading loop always runs; the lateral loop waits for the heading (gate)
    gated = abs(est.dx_px) > params.heading_gate_px
    u_theta, integral = heading_command(est.dx_px, state.heading_integral_radps, gated,
                                        params, gains)
    u_x = gains.lambda_mps * est.scale_error
    stepped = replace(next_state, steps=state.steps + 1, untrusted_steps=0,
                      last_scale_error=est.scale_error, heading_integral_radps=integral)
    if gated:
        u_y = 0.0
        stepped = replace(state, steps=state.steps + 1, untrusted_steps=0,
                          last_scale_error=est.scale_error,
                          heading_integral_radps=integral)  # freeze the level
    else:
        u_y = -gains.mu_mps_per_rad * math.radians(oop.angle_deg)
    sig = ControlSignals(
        _clip(u_x, gains.max_speed_mps), _clip(u_y, gains.max_speed_mps),
        _clip(u_theta, gains.max_omega_radps),
    )
    return sig, est, stepped


def heading_command(dx_px: float, integral_radps: float, gated: bool,
                    params: NavigatorParams, gains: ControlGains) -> tuple[float, float]:
    """U_θ = ν · (x_m − x_s) + I of one trusted step, and the integral I after it [rad/s].

    I integrates only inside the heading gate (`gated` False), clamped to
    `params.heading_integral_max_radps`; it is always applied (module docstring, "Heading
    drift")."""
    if not gated:
        limit = params.heading_integral_max_radps
        integral_radps = _clip(integral_radps + gains.nu_i_radps_per_px_s * dx_px
                               * params.period_s, limit)
    return gains.nu_radps_per_px * dx_px + integral_radps, integral_radps


def _search(
    state: NavigatorState, params: NavigatorParams, gains: ControlGains
) -> tuple[ControlSignals, NavigatorState]:
    """An untrusted step: hold still, or creep forward once untrusted `search_after` steps in
    a row, while the search distance of this approach lasts and no trusted step has put the
    robot at or past the node. The rest of the state is kept."""
    untrusted = state.untrusted_steps + 1
    left = params.search_distance_m - state.searched_m
    behind = state.last_scale_error is None or state.last_scale_error > params.thresholds.scale
    v = 0.0
    if untrusted >= params.search_after and left > 1e-9 and behind:
        v = min(params.search_speed_mps, gains.max_speed_mps, left / params.period_s)
    held = replace(state, steps=state.steps + 1, untrusted_steps=untrusted,
                   searched_m=state.searched_m + v * params.period_s)
    return ControlSignals(v, 0.0, 0.0), held


def node_reached(estimates: Estimates, thresholds: Thresholds) -> bool:
    """All three constraints below their thresholds, at the finest out-of-plane level."""
    oop = estimates.out_of_plane
    return bool(
        estimates.trusted
        and oop.fine
        and oop.curvature_per_deg2 >= thresholds.min_curvature_per_deg2
        and within(thresholds, (estimates.scale_error, oop.angle_deg, estimates.dx_px))
    )


def within(thresholds: Thresholds, errors: tuple[float, float, float]) -> bool:
    """(a_p − 1, out-of-plane deg, x_m − x_s px) all within the thresholds."""
    return bool(abs(errors[0]) <= thresholds.scale
                and abs(errors[1]) <= thresholds.out_of_plane_deg
                and abs(errors[2]) <= thresholds.position_px)


def advance_reached(
    estimates: Estimates, state: NavigatorState, params: NavigatorParams
) -> tuple[bool, NavigatorState]:
    """The node-reached decision over steps: the three errors are smoothed over consecutive
    fine, trusted steps (a coarse or untrusted step restarts), and must be within the
    thresholds `reached_after` steps in a row."""
    oop = estimates.out_of_plane
    if not ((estimates.trusted or not params.trust_gate) and oop.fine
            and oop.curvature_per_deg2 >= params.thresholds.min_curvature_per_deg2):
        return False, replace(state, smoothed=None, reached_streak=0)
    new = np.array([estimates.scale_error, oop.angle_deg, estimates.dx_px])
    if state.smoothed is not None:
        w = params.estimate_smoothing
        new = w * new + (1.0 - w) * np.asarray(state.smoothed)
    errors = (float(new[0]), float(new[1]), float(new[2]))
    streak = state.reached_streak + 1 if within(params.thresholds, errors) else 0
    return streak >= params.reached_after, replace(state, smoothed=errors, reached_streak=streak)


def _clip(v: float, limit: float) -> float:
    return float(min(max(v, -limit), limit))


# ------------------------------------------------------------------------------------------
# The navigator: model databases per angle (cached) + the step functions
# ------------------------------------------------------------------------------------------


class DatabaseCache:
    """Scaled model databases keyed by (model key, angle in millidegrees); LRU-bounded."""

    def __init__(self, max_entries: int = 64) -> None:
        self._max = max_entries
        self._items: OrderedDict[tuple[Hashable, int], ScaledModelDatabase] = OrderedDict()

    def get(self, key: Hashable, angle_deg: float, build: Any) -> ScaledModelDatabase:
        k = (key, int(round(angle_deg * 1000)))
        db = self._items.get(k)
        if db is None:
            db = build()
            self._items[k] = db
            while len(self._items) > self._max:
                self._items.popitem(last=False)
        else:
            self._items.move_to_end(k)
        return db

    def __len__(self) -> int:
        return len(self._items)


@dataclass(frozen=True)
class NavigationStep:
    """One control step: a `shared.method.navigation.ControlStep` (its first five fields are
    `LocalStep`'s) with the signals, estimates and recognition results behind it."""

    vx_mps: float
    vy_mps: float
    omega_radps: float
    reached: bool
    info: dict[str, Any]
    signals: ControlSignals
    estimates: Estimates
    results: tuple[RecognitionResult, RecognitionResult, RecognitionResult]
    state: NavigatorState


class LocalNavigator:
    """Drives towards one reference model: `begin` (or `set_model`), then `step` per scene.

    For a worker pool, use the pieces: `job_angles()`, `scale_range()` and `database(angle)`
    to dispatch the recognition jobs (`recognition.run_jobs`), then `finish(results)`.
    """

    def __init__(
        self,
        params: NavigatorParams | None = None,
        *,
        rig: StereoRig | None = None,
        database_params: DatabaseParams | None = None,
        recognition_params: RecognitionParams | None = None,
        cache: DatabaseCache | None = None,
        rng: np.random.Generator | None = None,
        line_noise: LineNoise | None = None,
    ) -> None:
        self.params = params or NavigatorParams()
        self.rig = rig or StereoRig()
        self.database_params = database_params or DatabaseParams()
        self.recognition_params = recognition_params or RecognitionParams()
        self.cache = cache if cache is not None else DatabaseCache()
        self._rng = rng
        self._line_noise = line_noise
        self._segments: np.ndarray | None = None
        self._key: Hashable = None
        self.state = NavigatorState.initial(self.params)
        self.coherence = CoherenceState()
        self.gains = self.params.gains

    # -- the reference model ---------------------------------------------------------------

    def begin(self, node: Any, view: int) -> None:
        """Take model `view` of a `shared.method.topomap.Node` as the reference."""
        self.set_model(node.models[view].segments_cam_m, key=(node.id, view))

    def set_model(self, segments_cam_m: np.ndarray, key: Hashable = None) -> None:
        """Take a 3D stereo edge model (N, 2, 3) m as the reference; reset the state."""
        seg = np.asarray(segments_cam_m, dtype=np.float64)
        self._segments = seg
        self._key = key if key is not None else id(seg)
        self.state = NavigatorState.initial(self.params)
        self.coherence = CoherenceState()
        if self.params.schedule_gains and len(seg):
            depth = float(seg.reshape(-1, 3).mean(axis=0)[2])
            p = self.params
            self.gains = ControlGains.for_depth(
                depth, rate_x=p.rate_x, rate_y=p.rate_y, rate_theta=p.rate_theta,
                focal_px=self.rig.fx_px, max_speed_mps=p.gains.max_speed_mps,
                max_omega_radps=p.gains.max_omega_radps, rate_theta_i=p.rate_theta_i,
            )
        else:
            self.gains = self.params.gains

    def database(self, angle_deg: float) -> ScaledModelDatabase:
        """The scaled model database of the reference model at `angle_deg` (cached)."""
        if self._segments is None:
            raise RuntimeError("no reference model: call begin() or set_model() first")
        seg = self._segments
        return self.cache.get(self._key, angle_deg, lambda: build_model_database(
            seg, angle_deg, self.database_params, rig=self.rig, rng=self._rng,
            line_noise=self._line_noise))

    def precompute(self) -> None:
        """Build every database the coarse-to-fine schedule can ask for."""
        a = self.params.a_max_deg
        angles = {0.0}
        while True:
            angles |= {a, -a}
            if a <= self.params.a_min_deg + 1e-9:
                break
            a = max(0.5 * a, self.params.a_min_deg)
        for ang in sorted(angles):
            self.database(ang)

    # -- one step ----------------------------------------------------------------------------

    def job_angles(self) -> tuple[float, float, float]:
        return job_angles(self.state)

    def scale_range(self) -> tuple[float, float] | None:
        """The scale entries this step searches (None: all), from the last trusted step."""
        return coherence.scale_range(self.coherence, self.params.coherence)

    def finish(self, results: Sequence[RecognitionResult]) -> NavigationStep:
        """Combine the three jobs of this step into a command; advance the state."""
        sig, est, new_state = combine(results, self.state, self.params, self.gains)
        reached, new_state = advance_reached(est, new_state, self.params)
        self.state = new_state
        self.coherence = coherence.advance(self.coherence, est.trusted, est.scale)
        info = {
            "a_deg": est.out_of_plane.a_deg,
            "scores": est.out_of_plane.scores,
            "out_of_plane_deg": est.out_of_plane.angle_deg,
            "scale": est.scale,
            "dx_px": est.dx_px,
            "trusted": est.trusted,
            "confidence": est.confidence,
            "searched_m": new_state.searched_m,
            "heading_integral_radps": new_state.heading_integral_radps,
        }
        if reached:
            sig = ControlSignals.zero()
        r0, r1, r2 = results
        return NavigationStep(sig.u_x_mps, sig.u_y_mps, sig.u_theta_radps, reached, info,
                              sig, est, (r0, r1, r2), new_state)

    def step(self, scene_lines_px: np.ndarray) -> NavigationStep:
        """Recognise the scene at the three angles (in process: the scene's PGHs built once,
        only the best-scoring angle located) and combine."""
        dbs = [self.database(a) for a in self.job_angles()]
        scene = prepare_scene(scene_lines_px, dbs[0].pgh, self.recognition_params.max_scene_lines)
        return self.finish(run_jobs(scene, dbs, self.recognition_params,
                                    scale_range=self.scale_range()))
