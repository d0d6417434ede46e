"""Local navigation: out-of-plane coarse-to-fine, the three control signals, node reached."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shared.method import local_navigation as LN
from shared.method import recognition as R
from shared.method.geometry import Pose2D, compose, relative_pose
from shared.method.recognition import out_of_plane as OOP
from shared.sim.perturbation import profile
from tests.support.synthetic_scene import (
    model_segments,
    noisy_model,
    noisy_view,
    synthetic_world,
    view_lines,
)

NODE = Pose2D(0.0, 0.0, 0.0)
PARAMS = LN.NavigatorParams()


@pytest.fixture(scope="module")
def world() -> np.ndarray:
    return synthetic_world(0)


@pytest.fixture(scope="module")
def navigator(world: np.ndarray) -> LN.LocalNavigator:
    nav = LN.LocalNavigator()
    nav.set_model(model_segments(world, NODE), key="node0")
    nav.precompute()
    return nav


def results_at(nav: LN.LocalNavigator, scene: np.ndarray,
               state: LN.NavigatorState) -> list[R.RecognitionResult]:
    prepared = R.prepare_scene(scene, nav.database(0.0).pgh)
    return [R.run_job(prepared, nav.database(a)) for a in OOP.job_angles(state)]


def signals_at(nav: LN.LocalNavigator, world: np.ndarray, pose: Pose2D, a_deg: float
               ) -> tuple[LN.ControlSignals, LN.Estimates, LN.NavigatorState]:
    state = LN.NavigatorState(a_deg=a_deg)
    return LN.combine(results_at(nav, view_lines(world, pose), state), state, PARAMS, nav.gains)


def fake(score: float) -> R.RecognitionResult:
    """A trusted result with a given score, at the model reference point, scale 1."""
    z = np.zeros(0)
    return R.RecognitionResult(
        angle_deg=0.0, entry_scales=np.ones(1), entry_scores=np.array([score]), best_entry=0,
        score=score, floor=0.8, margin=0.5, model_lines=z.astype(int), scene_lines=z.astype(int),
        label_scores=z, initial_scale=1.0, scale=1.0, position_px=np.array([320.0, 240.0]),
        model_reference_px=np.array([320.0, 240.0]), n_position_votes=100,
        position_support=0.9, n_scale_votes=50, scale_support=0.9, n_lines=50,
        confidence=1.0, trusted=True)


# -- the out-of-plane step, pure -----------------------------------------------------------------


@pytest.mark.parametrize("a0", [-0.4, 0.0, 0.13, 0.45])
def test_parabola_vertex_of_a_quadratic(a0: float) -> None:
    def f(a: float) -> float:
        return 0.97 - 0.02 * (a - a0) ** 2

    vertex, curv = OOP.parabola_vertex(1.0, f(-1.0), f(0.0), f(1.0))
    assert vertex == pytest.approx(a0, abs=1e-12)
    assert curv == pytest.approx(0.04)


def test_parabola_without_a_peak_has_no_vertex() -> None:
    vertex, curv = OOP.parabola_vertex(1.0, 0.9, 0.9, 0.95)
    assert math.isnan(vertex) and curv < 0


def test_coarse_to_fine_schedule() -> None:
    PARAMS = LN.NavigatorParams(score_smoothing=1.0)  # noqa: N806 - the raw scores decide
    s = LN.NavigatorState.initial(PARAMS)
    assert OOP.job_angles(s) == (-3.0, 0.0, 3.0)
    # b0 on top at a coarse level: no lateral command, halve
    est, s = OOP.out_of_plane([fake(0.90), fake(0.95), fake(0.91)], s, PARAMS)
    assert est.angle_deg == 0.0 and not est.fine and s.a_deg == 1.5
    est, s = OOP.out_of_plane([fake(0.90), fake(0.95), fake(0.91)], s, PARAMS)
    assert s.a_deg == 1.0  # not below a_min
    # at a_min with b0 on top: the parabola vertex
    est, s = OOP.out_of_plane([fake(0.95), fake(0.97), fake(0.96)], s, PARAMS)
    assert est.fine and s.a_deg == 1.0
    assert est.angle_deg == pytest.approx(OOP.parabola_vertex(1.0, 0.95, 0.97, 0.96)[0])
    # b+ on top: +a_min (Eq. 4); after `regrow_after` such steps the level doubles
    for _ in range(PARAMS.regrow_after):
        est, s = OOP.out_of_plane([fake(0.93), fake(0.95), fake(0.96)], s, PARAMS)
        assert est.angle_deg == 1.0 and not est.fine
    assert s.a_deg == 2.0 and s.off_peak_steps == 0
    est, _ = OOP.out_of_plane([fake(0.97), fake(0.95), fake(0.93)], s, PARAMS)
    assert est.angle_deg == -2.0


def test_scores_are_averaged_within_a_level_and_reset_on_a_change() -> None:
    p = LN.NavigatorParams(score_smoothing=0.5)
    s = LN.NavigatorState(a_deg=1.0)
    est, s = OOP.out_of_plane([fake(0.95), fake(0.97), fake(0.96)], s, p)
    assert s.scores == pytest.approx((0.95, 0.97, 0.96))
    est, s = OOP.out_of_plane([fake(0.99), fake(0.97), fake(0.92)], s, p)
    assert est.scores == pytest.approx((0.97, 0.97, 0.94))
    # a level change (b+ on top long enough: regrow) forgets the average
    for _ in range(p.regrow_after + 1):
        est, s = OOP.out_of_plane([fake(0.90), fake(0.91), fake(0.99)], s, p)
        if s.a_deg != 1.0:
            break
    assert s.a_deg == 2.0 and s.scores is None


def test_untrusted_best_result_stops_and_keeps_the_state() -> None:
    bad = [R.RecognitionResult(**{**fake(0.9).as_dict(), "trusted": False}) for _ in range(3)]
    s = LN.NavigatorState(a_deg=1.5)
    sig, est, s2 = LN.combine(bad, s, PARAMS)
    assert sig == LN.ControlSignals.zero() and not est.trusted
    assert s2.a_deg == 1.5 and s2.steps == 1


def test_without_the_trust_gate_an_untrusted_estimate_is_acted_on_as_the_paper_does() -> None:
    """Paper mode (issue #23 item 5): every estimate drives the loops; only a step that
    located nothing (no position) holds, having nothing to act on."""
    far = {**fake(0.9).as_dict(), "trusted": False, "scale": 0.9,
           "position_px": np.array([300.0, 240.0])}
    bad = [R.RecognitionResult(**far) for _ in range(3)]
    ungated = dataclasses.replace(PARAMS, trust_gate=False)
    sig, est, s2 = LN.combine(bad, LN.NavigatorState(a_deg=1.5), ungated)
    assert not est.trusted and sig.u_x_mps > 0.0 and sig.u_theta_radps != 0.0  # forward, turn
    assert s2.last_scale_error == pytest.approx(1 / 0.9 - 1)
    sig, _, _ = LN.combine(bad, LN.NavigatorState(a_deg=1.5), PARAMS)
    assert sig == LN.ControlSignals.zero()  # the gate holds the same estimate
    lost = [R.RecognitionResult(**{**far, "position_px": np.array([math.nan, math.nan])})
            for _ in range(3)]
    sig, _, _ = LN.combine(lost, LN.NavigatorState(a_deg=1.5), ungated)
    assert sig == LN.ControlSignals.zero()


def test_untrusted_steps_in_a_row_creep_forward_within_the_search_distance() -> None:
    p = LN.NavigatorParams(search_after=2, search_speed_mps=0.1, search_distance_m=0.025)
    bad = [R.RecognitionResult(**{**fake(0.9).as_dict(), "trusted": False}) for _ in range(3)]
    s = LN.NavigatorState(a_deg=1.5)
    speeds = []
    for _ in range(6):
        sig, _, s = LN.combine(bad, s, p)
        assert sig.u_y_mps == 0.0 and sig.u_theta_radps == 0.0
        speeds.append(sig.u_x_mps)
    # the first untrusted step holds; then 1 cm per period until 2.5 cm are used up
    assert speeds == pytest.approx([0.0, 0.1, 0.1, 0.05, 0.0, 0.0])
    assert s.searched_m == pytest.approx(0.025) and s.a_deg == 1.5 and s.steps == 6
    # a trusted step resets the streak (not the distance): the next untrusted step holds;
    # searching goes on only while the latest trusted step saw the node ahead (scale < 1)
    p2 = dataclasses.replace(p, search_distance_m=1.0)
    behind = R.RecognitionResult(**{**fake(0.9).as_dict(), "scale": 0.95})
    for trusted, creeps in ((behind, True), (fake(0.9), False)):  # 5 % behind, at the node
        _, _, s = LN.combine([trusted] * 3, s, p2)
        assert s.untrusted_steps == 0
        sig, _, s = LN.combine(bad, s, p2)
        assert sig == LN.ControlSignals.zero()
        sig, _, s = LN.combine(bad, s, p2)
        assert sig.u_x_mps == pytest.approx(0.1 if creeps else 0.0)


def seen_at(dx_px: float, trusted: bool = True) -> list[R.RecognitionResult]:
    """Three results at (−1°, 0, +1°), b0 on top, the scene `dx_px` = x_m − x_s off."""
    base = fake(0.9).as_dict()
    res = [R.RecognitionResult(**{**base, "score": b, "trusted": trusted,
                                  "position_px": np.array([320.0 - dx_px, 240.0])})
           for b in (0.95, 0.97, 0.95)]
    return res


def drive_heading(params: LN.NavigatorParams, drift_radps: float, steps: int,
                  theta0_rad: float = 0.0) -> tuple[list[float], LN.NavigatorState]:
    """The heading loop alone on a base whose turn rate has a constant drift (DESIGN §3's
    biased base): θ' = ω + drift, and the scene reads x_m − x_s = −f · tan θ (f = 500 px,
    as rendered in `test_heading_off_turns_back`). Returns x_m − x_s at every step."""
    gains = LN.ControlGains.for_depth(4.0, rate_theta=params.rate_theta,
                                      rate_theta_i=params.rate_theta_i)
    state, theta, seen = LN.NavigatorState(a_deg=1.0), theta0_rad, []
    for _ in range(steps):
        dx = -500.0 * math.tan(theta)
        seen.append(dx)
        sig, _, state = LN.combine(seen_at(dx), state, params, gains)
        theta += (sig.u_theta_radps + drift_radps) * params.period_s
    return seen, state


@pytest.mark.parametrize("drift_radps", [0.012, -0.02])
def test_heading_integral_cancels_a_constant_drift(drift_radps: float) -> None:
    """World 114, experiment 2 (paper noise) sat 540 steps on node 18 at x_m − x_s of −2.3 to
    −3.4 px, over the 2 px threshold: a proportional loop settles where ν·(x_m − x_s) cancels
    the drift. The integral drives the error to zero and learns the drift."""
    threshold = PARAMS.thresholds.position_px
    proportional, _ = drive_heading(dataclasses.replace(PARAMS, rate_theta_i=0.0),
                                    drift_radps, 300)
    assert abs(proportional[-1]) > threshold
    assert proportional[-1] == pytest.approx(-drift_radps / LN.ControlGains().nu_radps_per_px,
                                             rel=0.02)
    seen, state = drive_heading(PARAMS, drift_radps, 300)
    assert max(abs(v) for v in seen[60:]) < 0.1 * threshold
    assert state.heading_integral_radps == pytest.approx(-drift_radps, rel=0.01)
    # from a heading error inside the gate, with no drift: settled, overshooting < 20 %
    seen, _ = drive_heading(PARAMS, 0.0, 100, theta0_rad=math.radians(1.5))
    overshoot = max(-v * math.copysign(1.0, seen[0]) for v in seen)
    assert abs(seen[-1]) < 0.01 and 0.0 < overshoot < 0.2 * abs(seen[0])


def test_heading_integral_winds_up_only_inside_the_gate_and_is_clamped() -> None:
    gains = LN.ControlGains()
    s = LN.NavigatorState(a_deg=1.0)
    # outside the heading gate: proportional only, the integral stays
    sig, _, s = LN.combine(seen_at(-40.0), s, PARAMS, gains)
    assert s.heading_integral_radps == 0.0
    assert sig.u_theta_radps == pytest.approx(-40.0 * gains.nu_radps_per_px)
    # inside: it grows, and is applied
    _, _, s = LN.combine(seen_at(10.0), s, PARAMS, gains)
    first = 10.0 * gains.nu_i_radps_per_px_s * PARAMS.period_s
    assert s.heading_integral_radps == pytest.approx(first)
    # untrusted steps hold it (and the robot); a gated step keeps and applies it
    _, _, s = LN.combine(seen_at(10.0, trusted=False), s, PARAMS, gains)
    assert s.heading_integral_radps == pytest.approx(first)
    sig, _, s = LN.combine(seen_at(30.0), s, PARAMS, gains)
    assert s.heading_integral_radps == pytest.approx(first)
    assert sig.u_theta_radps == pytest.approx(30.0 * gains.nu_radps_per_px + first)
    # a persistent error cannot wind it past the clamp
    for _ in range(500):
        _, _, s = LN.combine(seen_at(14.0), s, PARAMS, gains)
    assert s.heading_integral_radps == pytest.approx(PARAMS.heading_integral_max_radps)


def test_a_new_reference_clears_the_heading_integral(world: np.ndarray) -> None:
    nav = LN.LocalNavigator()
    nav.set_model(model_segments(world, NODE), key="node0")
    nav.state = dataclasses.replace(nav.state, heading_integral_radps=0.03)
    nav.set_model(model_segments(world, NODE), key="node0")
    assert nav.state.heading_integral_radps == 0.0
    assert nav.gains.nu_i_radps_per_px_s == pytest.approx(PARAMS.rate_theta_i / 500.0)


def test_combine_needs_three_results() -> None:
    with pytest.raises(ValueError):
        LN.combine([fake(0.9)], LN.NavigatorState(), PARAMS)


# -- the three control signals from renders ---------------------------------------------------


def test_behind_the_node_moves_forward(navigator: LN.LocalNavigator, world: np.ndarray) -> None:
    sig, est, _ = signals_at(navigator, world, Pose2D(-0.3, 0.0, 0.0), 1.0)
    assert est.scale < 0.97 and sig.u_x_mps > 0.05
    sig, est, _ = signals_at(navigator, world, Pose2D(0.3, 0.0, 0.0), 1.0)
    assert est.scale > 1.03 and sig.u_x_mps < -0.05


@pytest.mark.parametrize("a_deg", [1.5, 1.0])
def test_left_of_the_node_moves_right(navigator: LN.LocalNavigator, world: np.ndarray,
                                      a_deg: float) -> None:
    sig, est, _ = signals_at(navigator, world, Pose2D(0.0, 0.1, 0.0), a_deg)
    assert est.out_of_plane.angle_deg > 0 and sig.u_y_mps < -0.02
    sig, est, _ = signals_at(navigator, world, Pose2D(0.0, -0.1, 0.0), a_deg)
    assert est.out_of_plane.angle_deg < 0 and sig.u_y_mps > 0.02


def test_heading_off_turns_back(navigator: LN.LocalNavigator, world: np.ndarray) -> None:
    sig, est, _ = signals_at(navigator, world, Pose2D(0.0, 0.0, math.radians(2.0)), 1.0)
    assert est.dx_px == pytest.approx(-500 * math.tan(math.radians(2.0)), abs=2.0)
    assert sig.u_theta_radps < -0.05
    sig, _, _ = signals_at(navigator, world, Pose2D(0.0, 0.0, math.radians(-2.0)), 1.0)
    assert sig.u_theta_radps > 0.05


def test_heading_gate_holds_the_lateral_loop(navigator: LN.LocalNavigator,
                                             world: np.ndarray) -> None:
    sig, est, state = signals_at(navigator, world, Pose2D(0.0, 0.1, math.radians(4.0)), 1.5)
    assert abs(est.dx_px) > PARAMS.heading_gate_px
    assert sig.u_y_mps == 0.0 and state.a_deg == 1.5 and sig.u_theta_radps < 0


def test_at_the_node_every_signal_vanishes_and_it_is_reached(
    navigator: LN.LocalNavigator, world: np.ndarray
) -> None:
    sig, est, _ = signals_at(navigator, world, NODE, 1.0)
    assert abs(sig.u_x_mps) < 1e-3 and abs(sig.u_y_mps) < 1e-3 and abs(sig.u_theta_radps) < 1e-3
    assert LN.node_reached(est, PARAMS.thresholds)
    # but not at a coarse level, nor when one constraint is off
    _, est, _ = signals_at(navigator, world, NODE, 3.0)
    assert not LN.node_reached(est, PARAMS.thresholds)
    _, est, _ = signals_at(navigator, world, Pose2D(-0.3, 0.0, 0.0), 1.0)
    assert not LN.node_reached(est, PARAMS.thresholds)


def estimates(scale: float = 1.0, angle: float = 0.0, dx: float = 0.0, curv: float = 0.02,
              fine: bool = True, trusted: bool = True) -> LN.Estimates:
    oop = OOP.OutOfPlaneEstimate(1.0, (0.95, 0.97, 0.95), angle, fine, curv, 0.0)
    return LN.Estimates(oop, scale, dx, 0.0, trusted, 1.0)


def test_node_reached_needs_every_constraint_and_a_curved_top() -> None:
    th = LN.Thresholds()
    assert LN.node_reached(estimates(), th)
    assert not LN.node_reached(estimates(scale=1.0 / 1.01), th)  # a_p − 1 = 0.01
    assert not LN.node_reached(estimates(angle=0.3), th)
    assert not LN.node_reached(estimates(dx=-2.5), th)
    assert not LN.node_reached(estimates(curv=0.0005), th)
    assert not LN.node_reached(estimates(fine=False), th)
    assert not LN.node_reached(estimates(trusted=False), th)


def test_reached_needs_consecutive_smoothed_passes() -> None:
    p = LN.NavigatorParams(reached_after=2, estimate_smoothing=0.5)
    s = LN.NavigatorState(a_deg=1.0)
    done, s = LN.advance_reached(estimates(dx=1.0), s, p)
    assert not done and s.reached_streak == 1
    # one noisy outlier (dx 4 px) smoothed with the previous 1 px: 2.5 px, over the threshold
    done, s = LN.advance_reached(estimates(dx=4.0), s, p)
    assert not done and s.reached_streak == 0 and s.smoothed[2] == pytest.approx(2.5)
    done, s = LN.advance_reached(estimates(dx=0.0), s, p)
    assert not done and s.reached_streak == 1
    done, s = LN.advance_reached(estimates(dx=0.0), s, p)
    assert done
    # a coarse step restarts the smoothing
    done, s = LN.advance_reached(estimates(fine=False), s, p)
    assert not done and s.smoothed is None and s.reached_streak == 0


def test_gains_scale_with_the_model_depth(navigator: LN.LocalNavigator) -> None:
    g = navigator.gains
    assert g.lambda_mps == pytest.approx(PARAMS.rate_x * 4.18, rel=0.05)
    assert g.mu_mps_per_rad == pytest.approx(PARAMS.rate_y * 4.18, rel=0.05)
    assert g.nu_radps_per_px == pytest.approx(PARAMS.rate_theta / 500.0)


# -- the navigator --------------------------------------------------------------------------


def test_database_cache_reuses_and_evicts() -> None:
    cache = LN.DatabaseCache(max_entries=2)
    built: list[float] = []

    def make(a: float):  # type: ignore[no-untyped-def]
        def build():  # type: ignore[no-untyped-def]
            built.append(a)
            return a
        return build

    assert cache.get("m", 1.0, make(1.0)) == 1.0
    assert cache.get("m", 1.0, make(9.0)) == 1.0  # cached
    cache.get("m", 2.0, make(2.0))
    cache.get("m", 3.0, make(3.0))  # evicts 1.0
    cache.get("m", 1.0, make(1.0))
    assert built == [1.0, 2.0, 3.0, 1.0] and len(cache) == 2


def test_precompute_builds_every_scheduled_angle(navigator: LN.LocalNavigator) -> None:
    angles = sorted(k[1] / 1000 for k in navigator.cache._items)
    assert angles == [-3.0, -1.5, -1.0, 0.0, 1.0, 1.5, 3.0]


def test_step_has_the_local_step_fields(navigator: LN.LocalNavigator, world: np.ndarray) -> None:
    navigator.set_model(navigator._segments, key="node0")  # reset the state, keep the cache
    out = navigator.step(view_lines(world, NODE))
    assert {"vx_mps", "vy_mps", "omega_radps", "reached", "info"} <= set(vars(out))
    assert out.state.steps == 1 and len(out.results) == 3


def simulate(nav: LN.LocalNavigator, scene_at, start: Pose2D, steps: int, dt: float = 0.1):  # type: ignore[no-untyped-def]
    """Integrate robot-frame velocity commands from `start` until the node is reached."""
    pose = start
    for k in range(steps):
        out = nav.step(scene_at(pose))
        if out.reached:
            return pose, k
        pose = compose(pose, Pose2D(out.vx_mps * dt, out.vy_mps * dt, out.omega_radps * dt))
    return pose, None


def test_closed_loop_converges_to_the_node_noise_free(world: np.ndarray) -> None:
    nav = LN.LocalNavigator()
    nav.set_model(model_segments(world, NODE))
    start = compose(NODE, Pose2D(-0.3, 0.1, math.radians(2.0)))
    pose, k = simulate(nav, lambda p: view_lines(world, p), start, 80)
    assert k is not None
    rel = relative_pose(NODE, pose)
    assert abs(rel.x_m) < 0.05 and abs(rel.y_m) < 0.05
    assert abs(math.degrees(rel.theta_rad)) < 0.5


@pytest.mark.parametrize("seed", [0, *(pytest.param(s, marks=pytest.mark.slow) for s in (1, 2, 3))])
def test_closed_loop_converges_under_paper_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    w = synthetic_world(seed)
    nav = LN.LocalNavigator()
    nav.set_model(noisy_model(w, NODE, profile("paper"), rng))
    start = compose(NODE, Pose2D(-0.3, 0.1, math.radians(2.0)))
    pose, k = simulate(nav, lambda p: noisy_view(w, p, profile("paper"), rng), start, 150)
    assert k is not None
    rel = relative_pose(NODE, pose)
    assert abs(rel.x_m) < 0.06 and abs(rel.y_m) < 0.05
    assert abs(math.degrees(rel.theta_rad)) < 0.6


@pytest.mark.slow
@pytest.mark.parametrize("room, yaw_deg", [(1, 0.0), (3, 90.0), (4, 180.0)])
def test_closed_loop_in_the_generated_world(room: int, yaw_deg: float) -> None:
    """With occlusion, the paper noise and the calibration error of the true rig."""
    from shared.method.camera import StereoRig
    from shared.sim.perturbation import true_rig
    from shared.sim.stereo_head import capture_model, capture_scene
    from shared.sim.world import generate_world

    w = generate_world(0)
    prof = profile("paper")
    nominal = StereoRig()
    rig = true_rig(nominal, prof)
    rng = np.random.default_rng(7)
    c = w.rooms[room].centre_m
    node = Pose2D(float(c[0]), float(c[1]), math.radians(yaw_deg))
    nav = LN.LocalNavigator()
    nav.set_model(capture_model(w, rig, nominal, node, 0.0, prof, rng).segments_cam_m)
    start = compose(node, Pose2D(-0.3, 0.1, math.radians(2.0)))
    pose, k = simulate(nav, lambda p: capture_scene(w, rig, p, prof, rng), start, 200)
    assert k is not None
    rel = relative_pose(node, pose)
    assert abs(rel.x_m) < 0.05 and abs(rel.y_m) < 0.05
    assert abs(math.degrees(rel.theta_rad)) < 0.6
