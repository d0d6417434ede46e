"""The paper's Table 1, on demand: navigation experiments with their residuals.

`choose_experiments` draws start/target pairs reproducibly from a seed (A* paths of at
least `min_path_nodes` nodes); `run_experiment` drives one in process on a simulated robot
and returns the residuals at every approached node (DESIGN §4, "Residuals").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from shared.method.astar import NoPathError
from shared.method.coherence import CoherenceParams
from shared.method.local_navigation import NavigatorParams, Thresholds
from shared.method.navigation import (
    LocalNavigator,
    MissionEvents,
    NavigationError,
    NavigationParams,
    NodeApproach,
    run_mission,
)
from shared.method.ports import Base, Sensor
from shared.method.topomap import TopologicalMap
from shared.sim.base import BaseParams
from shared.sim.capture_truth import residual_probe, true_pose_of
from shared.sim.crowd import Crowd
from shared.sim.perturbation import PerturbationProfile
from shared.sim.robot import SimulatedRobot
from shared.sim.world import World


def choose_experiments(tmap: TopologicalMap, n: int, seed: int,
                       min_path_nodes: int = 10) -> list[tuple[int, int]]:
    """`n` distinct (start, target) pairs whose A* path has at least `min_path_nodes` nodes."""
    rng = np.random.default_rng([seed, 4])
    ids = [node.id for node in tmap.nodes]
    pairs: list[tuple[int, int]] = []
    for _ in range(10_000):
        if len(pairs) == n:
            return pairs
        s, t = (int(v) for v in rng.choice(ids, size=2, replace=False))
        try:
            if len(tmap.plan(s, t)) >= min_path_nodes and (s, t) not in pairs:
                pairs.append((s, t))
        except NoPathError:
            continue
    raise ValueError(f"the map has fewer than {n} start/target pairs {min_path_nodes} nodes apart")


@dataclass
class ExperimentResult:
    start_node: int
    target_node: int
    path: list[int]
    reached: bool
    nodes_approached: int
    dx_cm_mean: float
    dx_cm_std: float
    dy_cm_mean: float
    dy_cm_std: float
    dtheta_deg_mean: float
    dtheta_deg_std: float
    steps: int
    error: dict | None = None
    approaches: list[dict] = field(default_factory=list)
    trajectory: list[list[float]] = field(default_factory=list)  # [x_m, y_m, theta_rad]

    def to_dict(self) -> dict:
        return asdict(self)


def summarise(approaches: list[NodeApproach]) -> dict[str, float]:
    """Mean ± std of |ΔX|, |ΔY| (cm) and |Δθ| (°) over the approached nodes."""
    if not approaches:
        nan = float("nan")
        return {k: nan for k in ("dx_cm_mean", "dx_cm_std", "dy_cm_mean", "dy_cm_std",
                                 "dtheta_deg_mean", "dtheta_deg_std")}
    dx = np.abs(np.array([a.dx_m for a in approaches], dtype=float)) * 100.0
    dy = np.abs(np.array([a.dy_m for a in approaches], dtype=float)) * 100.0
    dth = np.degrees(np.abs(np.array([a.dtheta_rad for a in approaches], dtype=float)))
    return {
        "dx_cm_mean": float(dx.mean()), "dx_cm_std": float(dx.std()),
        "dy_cm_mean": float(dy.mean()), "dy_cm_std": float(dy.std()),
        "dtheta_deg_mean": float(dth.mean()), "dtheta_deg_std": float(dth.std()),
    }


def run_experiment(
    tmap: TopologicalMap,
    world: World,
    start_node: int,
    target_node: int,
    profile: PerturbationProfile,
    local: LocalNavigator,
    *,
    seed: int = 0,
    params: NavigationParams | None = None,
    on_node_reached: Callable[[NodeApproach], None] | None = None,
    base_params: BaseParams | None = None,
    crowd: Crowd | None = None,
    observe: Callable[[SimulatedRobot, MissionEvents], tuple[Sensor, Base, MissionEvents]]
    | None = None,
    sensor_mode: str = "lines",
) -> ExperimentResult:
    """One navigation experiment; the robot starts on the start node's true pose.

    `base_params`: default DESIGN §3's biased noise (doubled under `double`); `crowd`: the
    people walking through the scenes (profile `crowded`). `observe` (a recorder) may wrap
    the robot's sensor and base ports and the mission's events; it returns the (sensor,
    base, events) the mission then runs on. `sensor_mode`: the head's mode (``images``: scenes
    from rendered images through the front end)."""
    start = true_pose_of(tmap.node(start_node))
    robot = SimulatedRobot(world, start, profile, np.random.default_rng([seed, 5, start_node,
                                                                         target_node]),
                           base_params=base_params, crowd=crowd, sensor_mode=sensor_mode)
    path = tmap.plan(start_node, target_node)
    events = MissionEvents(on_node_reached=on_node_reached)
    sensor: Sensor = robot
    base: Base = robot
    if observe is not None:
        sensor, base, events = observe(robot, events)
    error = None
    try:
        approaches = run_mission(tmap, start_node, target_node, sensor, base, local,
                                 params=params, truth=residual_probe(tmap, robot.truth),
                                 events=events)
        reached = True
    except NavigationError as e:
        approaches, reached = e.approaches, False
        error = {"code": e.code, "message": str(e)}
    return ExperimentResult(
        start_node=start_node,
        target_node=target_node,
        path=path,
        reached=reached,
        nodes_approached=len(approaches),
        steps=len(robot.trajectory) - 1,
        error=error,
        approaches=[{"node": a.node, "view": a.view, "steps": a.steps,
                     "dx_cm": a.dx_m * 100.0, "dy_cm": a.dy_m * 100.0,
                     "dtheta_deg": math.degrees(a.dtheta_rad)} for a in approaches
                    if a.dx_m is not None and a.dy_m is not None and a.dtheta_rad is not None],
        trajectory=[[p.x_m, p.y_m, p.theta_rad] for p in robot.trajectory],
        **summarise(approaches),
    )


def table(results: list[ExperimentResult]) -> str:
    """Table 1's layout: mean ± std per experiment, then the average of the rows."""
    lines = [f"{'experiment':<12}{'path':>6}{'reached':>9}{'ΔX (cm)':>18}{'ΔY (cm)':>16}"
             f"{'Δθ (°)':>15}"]
    for k, r in enumerate(results, start=1):
        lines.append(
            f"{k:<12}{len(r.path):>6}{'yes' if r.reached else 'NO':>9}"
            f"{r.dx_cm_mean:>10.2f} ± {r.dx_cm_std:<5.2f}{r.dy_cm_mean:>9.2f} ± {r.dy_cm_std:<5.2f}"
            f"{r.dtheta_deg_mean:>8.2f} ± {r.dtheta_deg_std:<5.2f}"
        )
    if results:
        avg = {k: float(np.nanmean([getattr(r, k) for r in results]))
               for k in ("dx_cm_mean", "dy_cm_mean", "dtheta_deg_mean")}
        lines.append(f"{'mean':<12}{'':>6}{sum(r.reached for r in results):>6}/{len(results):<2}"
                     f"{avg['dx_cm_mean']:>10.2f}{'':>8}{avg['dy_cm_mean']:>9.2f}{'':>8}"
                     f"{avg['dtheta_deg_mean']:>8.2f}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# evaluation at scale: many worlds, the tails, the paper's own scheme


def parse_world_seeds(text: str) -> list[int]:
    """World seeds from "100-119", "3,5,8" or a mix ("0-2,7"); ValueError on anything else."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"world seeds {text!r}: expected a range (100-119) or a list (1,2,5)")
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a:
            raise ValueError(f"world seeds {text!r}: the range {part} runs backwards")
        seeds += [s for s in range(a, b + 1) if s not in seeds]
    return seeds


def paper_mode() -> tuple[NavigationParams, NavigatorParams]:
    """The paper's own scheme: every addition of the README switched off. Pure visual
    servoing from node to node (no dead-reckoned approach, so no doubt of a short
    declaration), turns to the map's headings by raw compass, no forward search after
    untrusted views, the best-aligned model whatever its content and no other view of a node
    tried, the paper's proportional heading loop (no integral of the drift). The local
    navigator acts on every estimate (no trust gate), searches the whole scaled model
    database at every step (no coherence), runs the lateral loop beside the heading loop (no
    heading gate), takes each step's scores and constraints as they come (no smoothing) and
    declares the node reached on the first step that has all three within their thresholds
    at the finest level (no curvature check, no streak).

    What stays on, and why (docs/evaluation.md, "Paper mode"): a step whose recognition
    located nothing (no position or scale votes) holds, there being no estimate to act on;
    the gains are scheduled by the model's depth, the paper giving none for this robot's
    scenes; the commands saturate at the base's limits; and a node not reached within 600
    control steps ends the experiment."""
    nav = NavigationParams(approach_standoff_m=None, map_frame_turns=False,
                           min_model_segments=0, min_model_depth_m=0.0,
                           view_patience_steps=None)
    return nav, NavigatorParams(
        search_distance_m=0.0, rate_theta_i=0.0, trust_gate=False,
        coherence=CoherenceParams(enabled=False), heading_gate_px=math.inf,
        score_smoothing=1.0, estimate_smoothing=1.0, reached_after=1,
        thresholds=Thresholds(min_curvature_per_deg2=0.0))


def _stats(values: np.ndarray) -> dict[str, float]:
    if len(values) == 0:
        return dict.fromkeys(("mean", "p50", "p95", "max"), float("nan"))
    return {"mean": float(values.mean()), "p50": float(np.percentile(values, 50)),
            "p95": float(np.percentile(values, 95)), "max": float(values.max())}


def summary(results: list[ExperimentResult]) -> dict:
    """Statistics of |ΔX|, |ΔY| (cm) and |Δθ| (°) over every approached node of every
    experiment, a failed one's nodes before it stopped included; `reached_rate` is the
    fraction of experiments whose target was reached (a failure counts there too)."""
    nodes = [a for r in results for a in r.approaches]
    out: dict = {
        "experiments": len(results),
        "reached": int(sum(r.reached for r in results)),
        "reached_rate": float(np.mean([r.reached for r in results])) if results else float("nan"),
        "nodes": len(nodes),
    }
    for key in ("dx_cm", "dy_cm", "dtheta_deg"):
        out[key] = _stats(np.abs(np.array([a[key] for a in nodes], dtype=float)))
    return out


def summary_table(rows: list[tuple[str, dict, float]]) -> str:
    """One line per (label, summary, wall seconds): reached, then mean / p95 / max."""
    head = (f"{'run':<26}{'reached':>9}{'nodes':>7}   {'|ΔX| cm mean/p95/max':<22}"
            f"{'|ΔY| cm mean/p95/max':<22}{'|Δθ| ° mean/p95/max':<22}{'wall':>7}")
    lines = [head]
    for label, s, wall_s in rows:
        cells = "".join(f"{s[k]['mean']:>6.2f} {s[k]['p95']:>6.2f} {s[k]['max']:>6.2f}   "
                        for k in ("dx_cm", "dy_cm", "dtheta_deg"))
        lines.append(f"{label:<26}{s['reached']:>5}/{s['experiments']:<3}{s['nodes']:>7}   "
                     f"{cells}{wall_s:>6.0f}s")
    return "\n".join(lines)
