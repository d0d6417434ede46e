"""``python -m services.cli.bench.controller``: one control step over the bus vs in process.

The same approach (start node → next node of a short corridor map of world 0, `paper` noise)
is driven twice, side by side in one run:

- in process: ``SimulatedRobot.capture`` + ``LocalNavigator.step`` (the three angles
  labelled, the best located) + ``SimulatedRobot.command``;
- over the bus: ``BusSensor.capture`` + ``PoolLocalNavigator.step`` (the three angles as one
  job per worker through the worker pool at once) + ``BusBase.command``, with the planner,
  base, sensor and ``--workers`` recognition workers as separate processes on an embedded
  loopback router;
- then (``--realtime-period-ms``, 50 by default) a mission over the corridor with the
  realtime clock, the next capture asked for while the current one is recognised: the
  achieved command period.

It prints the median time of each part (the first ``--warmup`` steps, which build the model
databases, are left out), the ratio bus / in process, the messages per control step and the
bytes of a scene on the wire. ``--two-routers`` also runs the bus step with the workers behind
a second router linked to the first (a worker host, on loopback) and prints its ratio to the
one-router step.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from services.common import SERVICE_PROCESS_ENV, request
from services.controller.adapters import (
    BusBase,
    BusSensor,
    PoolLocalNavigator,
    planner_model_fetcher,
)
from services.controller.maps import fetch_map
from services.controller.mission import PREFETCH_MAX_AGE_S
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.pool import WorkerPool
from shared.bus.schemas import CaptureReply, CaptureRequest, RecognitionJob
from shared.bus.session import open_session, start_router
from shared.method.local_navigation import LocalNavigator, NavigatorParams
from shared.method.navigation import (
    MissionEvents,
    NavigationError,
    NavigationParams,
    hop_reference_view,
    run_mission,
)
from shared.method.teaching import ExplorationParams
from shared.sim.exploration import exploration_path, explore
from shared.sim.mapbuild import save_built
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.robot import SimulatedRobot
from shared.sim.world import generate_world

REPO = Path(__file__).resolve().parents[2]
ROBOT = "robot-1"


def _median_ms(xs: list[float]) -> float:
    return 1000.0 * statistics.median(xs) if xs else float("nan")


def _time_steps(robot, nav, steps: int, warmup: int) -> dict[str, float]:
    """Median ms of each part of a control step (capture, navigator step, command, all),
    over ``steps`` steps after ``warmup``; ``robot``: a simulated robot or the bus's sensor
    and base (``capture()`` and ``command(vx, vy, omega)``)."""
    parts: dict[str, list[float]] = {"capture": [], "step": [], "cmd": [], "total": []}
    for k in range(steps):
        t0 = time.perf_counter()
        scene = robot.capture()
        t1 = time.perf_counter()
        out = nav.step(scene)
        t2 = time.perf_counter()
        robot.command(out.vx_mps, out.vy_mps, out.omega_radps)
        t3 = time.perf_counter()
        if k >= warmup:
            for name, dt in (("capture", t1 - t0), ("step", t2 - t1), ("cmd", t3 - t2),
                             ("total", t3 - t0)):
                parts[name].append(dt)
    return {name: _median_ms(v) for name, v in parts.items()}


class _BusRobot:
    """The robot over the bus, as `_time_steps` drives it: its sensor and its base."""

    def __init__(self, session, robot_id: str) -> None:
        self.capture = BusSensor(session, robot_id).capture
        self.command = BusBase(session, robot_id).command


def in_process(tmap, world, steps: int, warmup: int) -> dict[str, float]:
    node = tmap.node(1)
    robot = SimulatedRobot(world, tmap.node(0).true_pose, perturbation_profile("paper"),
                           np.random.default_rng(0))
    nav = LocalNavigator()
    nav.begin(node, 0)
    return _time_steps(robot, nav, steps, warmup)


@contextmanager
def services(map_path: Path, workers: int, clock: str = "lockstep", two_routers: bool = False):
    """The planner, base, sensor and `workers` recognition workers as processes on an
    embedded loopback router; yields a client session once they are all up.
    ``two_routers``: the workers on a second router linked to the first (a worker host)."""
    with start_router() as router, contextlib.ExitStack() as stack:
        worker_router = router
        if two_routers:
            worker_router = stack.enter_context(start_router(connect=(router.endpoint,)))
        env = {
            **{k: v for k, v in os.environ.items() if not k.startswith("STEREONAV_")},
            **SERVICE_PROCESS_ENV,  # as `stereonav up` starts them
            "STEREONAV_ZENOH_MODE": "client", "STEREONAV_ZENOH_CONNECT": router.endpoint,
            "STEREONAV_MAP_PATH": str(map_path), "STEREONAV_LOG_LEVEL": "WARNING",
            "STEREONAV_CLOCK": clock, "PYTHONPATH": str(REPO),
        }
        specs = [("planner", "planner", router), ("base", ROBOT, router),
                 ("sensor", "sensor", router)]
        specs += [("recognition", f"w{k}", worker_router) for k in range(workers)]
        procs = [
            subprocess.Popen([sys.executable, "-m", f"services.{name}"], cwd=REPO,
                             env={**env, "STEREONAV_INSTANCE": instance,
                                  "STEREONAV_ZENOH_CONNECT": r.endpoint})
            for name, instance, r in specs
        ]
        try:
            with open_session(router.client_settings()) as session:
                for name in ("planner", "base", "sensor"):
                    _wait_for(session, name)
                yield session
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                p.wait(timeout=30)


def _wait_for(session, name: str, timeout_s: float = 60.0) -> None:
    seen = threading.Event()
    sub = session.liveliness().declare_subscriber(keys.service_alive_all(name),
                                                  lambda s: seen.set(), history=True)
    try:
        if not seen.wait(timeout_s):
            raise RuntimeError(f"{name} did not come up within {timeout_s} s")
    finally:
        sub.undeclare()


def over_the_bus(map_path: Path, steps: int, warmup: int, workers: int,
                 two_routers: bool = False) -> dict[str, float]:
    with services(map_path, workers, two_routers=two_routers) as session:
        return _drive(session, steps, warmup, workers)


def _drive(session, steps: int, warmup: int, workers: int) -> dict[str, float]:
    tmap = fetch_map(session)
    with WorkerPool(session, grace_s=30.0) as pool:
        pool.wait_for_workers(workers, timeout_s=60.0)
        nav = PoolLocalNavigator(pool, planner_model_fetcher(session), job_timeout_s=60.0)
        nav.begin(tmap.node(1), 0)
        result = _time_steps(_BusRobot(session, ROBOT), nav, steps, warmup)
        # steps whose predicted best angle was not the best: one more job each (plan_step)
        result["prediction_missed"] = float(nav.counters.queries.get("job_again", 0))
        result["steps"] = float(steps)
        reply = request(session, keys.robot_capture(ROBOT),
                        CaptureRequest(robot_id=ROBOT, pan_rad=0.0), CaptureReply)
        lines = reply.scene.lines_px
        job = RecognitionJob(job_id="x" * 40, scene_lines_px=lines, node_id=1, view=0,
                             angle_rad=0.0)
        result.update(
            scene_lines=float(len(lines)),
            capture_reply_bytes=float(len(encode(reply))),
            job_bytes=float(len(encode(job))),
        )
        return result


class _TimedBase:
    """A `Base` that notes the wall-clock time of every command it passes on."""

    def __init__(self, base: BusBase) -> None:
        self.base = base
        self.sent_at: list[float] = []  # time.monotonic() of each command

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        self.base.command(vx_mps, vy_mps, omega_radps)
        self.sent_at.append(time.monotonic())

    def compass_rad(self) -> float:
        return self.base.compass_rad()


def _warm_up(pool: WorkerPool, tmap, params: NavigationParams, scene: np.ndarray,
             workers: int) -> None:
    """Have every worker build the databases of every view angle of the references the
    mission will take (as `run_mission` picks them), off the clock."""
    angles = [math.radians(a) for a in (-3.0, -1.5, -1.0, 0.0, 1.0, 1.5, 3.0)]
    path = tmap.plan(0, len(tmap.nodes) - 1)
    for k, (here, there) in enumerate(zip(path, path[1:], strict=False)):
        view = hop_reference_view(tmap.node(here), tmap.node(there), params)
        pool.map([RecognitionJob(job_id=f"warm-{k}-{w}", scene_lines_px=scene, node_id=there,
                                 view=view, angle_rad=angles[0],
                                 more_angles_rad=tuple(angles[1:]), locate_best_only=True)
                  for w in range(workers)], 120.0)


def realtime_mission(tmap, map_path: Path, workers: int,
                     period_s: float) -> dict[str, float | str]:
    """A mission over the corridor (node 0 to its last node) with the realtime clock at
    `period_s`, the next capture asked for while the current one is recognised; the achieved
    command period (median, p95) over the visual steps and over every command."""
    with services(map_path, workers, clock="realtime") as session:
        base = _TimedBase(BusBase(session, ROBOT, realtime=True, period_s=period_s))
        sensor = BusSensor(session, ROBOT, prefetch_max_age_s=PREFETCH_MAX_AGE_S,
                           commands_sent=lambda: base.base.commands_sent)
        visual: list[int] = []  # indices into sent_at of the commands after a visual step
        path: list[int] = []
        events = MissionEvents(on_step=lambda node, out: visual.append(len(base.sent_at)),
                               on_plan=path.extend)
        with WorkerPool(session, grace_s=30.0) as pool:
            pool.wait_for_workers(workers, timeout_s=60.0)
            nav = PoolLocalNavigator(pool, planner_model_fetcher(session), job_timeout_s=60.0,
                                     params=NavigatorParams(period_s=period_s))
            params = NavigationParams(period_s=period_s)
            _warm_up(pool, tmap, params, sensor.capture(), workers)
            reached, error = 0, ""
            try:
                reached = len(run_mission(tmap, 0, len(tmap.nodes) - 1, sensor, base, nav,
                                          params=params, events=events))
            except NavigationError as e:
                reached, error = len(e.approaches), str(e)
    t = np.asarray(base.sent_at)
    periods = np.diff(t)
    # a visual step's period: from the command before it to its own command
    steps = np.array([t[i] - t[i - 1] for i in visual if 0 < i < len(t)])
    return {
        "period_target_ms": 1000.0 * period_s,
        "visual_period_median_ms": float(1000.0 * np.median(steps)) if steps.size else math.nan,
        "visual_period_p95_ms": float(1000.0 * np.percentile(steps, 95)) if steps.size else math.nan,
        "visual_steps": int(steps.size),
        "command_period_median_ms": float(1000.0 * np.median(periods)),
        "command_period_p95_ms": float(1000.0 * np.percentile(periods, 95)),
        "commands": int(t.size),
        "nodes_reached": reached,
        "nodes": len(path) - 1,  # the hops of the planned path (A*: fewest nodes)
        "prefetched_captures": sensor.prefetched,
        "stale_prefetches": sensor.stale,
        "error": error,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services.cli.bench.controller",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=25)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--realtime-period-ms", type=float, default=50.0,
                    help="also run a realtime mission at this command period (0: skip)")
    ap.add_argument("--two-routers", action="store_true",
                    help="also the workers behind a second, linked router")
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    args = ap.parse_args(argv)
    world = generate_world(0)
    start = exploration_path(world)[0]
    tmap = explore(world, np.array([start, start + np.array([2.4, 0.0])]),
                   params=ExplorationParams(n_nodes=4, views_per_node=12))
    with tempfile.TemporaryDirectory() as tmp:
        map_path = Path(tmp) / "corridor.snmap"
        save_built(tmap, map_path)
        local = in_process(tmap, world, args.steps, args.warmup)
        bus = over_the_bus(map_path, args.steps, args.warmup, args.workers)
        linked = (over_the_bus(map_path, args.steps, args.warmup, args.workers, two_routers=True)
                  if args.two_routers else None)
        rt = (realtime_mission(tmap, map_path, args.workers, args.realtime_period_ms / 1000.0)
              if args.realtime_period_ms > 0 else None)
    ratio = bus["total"] / local["total"]
    print(f"one control step, median of {args.steps - args.warmup} (ms)   in process   bus")
    for part in ("capture", "step", "cmd", "total"):
        print(f"  {part:<8}{local[part]:>40.1f}{bus[part]:>9.1f}")
    print(f"  ratio bus / in process (total): {ratio:.2f} ({args.workers} workers)")
    if linked:
        print(f"  workers behind a 2nd linked router: total {linked['total']:.1f} ms, ratio two "
              f"routers / one router {linked['total'] / bus['total']:.2f}")
    jobs = max(1, min(args.workers, 3))
    print(f"  predicted best angle missed in {bus['prediction_missed']:.0f} of "
          f"{bus['steps']:.0f} steps (one more job each)")
    print(f"  messages per control step: {2 + jobs} queries from the controller (capture, "
          f"{jobs} jobs, cmd) = {2 * (2 + jobs)} messages, + the sensor's truth query to the "
          f"base (2), + the base's odometry, compass and truth publications (3) = "
          f"{2 * (2 + jobs) + 5}")
    print(f"  scene: {bus['scene_lines']:.0f} lines, capture reply {bus['capture_reply_bytes']:.0f}"
          f" B, one job {bus['job_bytes']:.0f} B (one per worker, at most 3 per step)")
    if rt is not None:
        print(f"realtime mission at {rt['period_target_ms']:.0f} ms: {rt['nodes_reached']}/"
              f"{rt['nodes']} nodes; visual steps' period median "
              f"{rt['visual_period_median_ms']:.1f} ms, p95 {rt['visual_period_p95_ms']:.1f} ms "
              f"({rt['visual_steps']} steps); every command median "
              f"{rt['command_period_median_ms']:.1f} ms, p95 {rt['command_period_p95_ms']:.1f} ms"
              + (f"; {rt['error']}" if rt["error"] else ""))
    if args.json:
        args.json.write_text(json.dumps({
            "in_process_ms": local, "bus_ms": bus, "workers": args.workers,
            "ratio_bus_vs_in_process": ratio, "realtime": rt,
            **({"bus_two_routers_ms": linked,
                "ratio_two_routers_vs_one": linked["total"] / bus["total"]} if linked else {}),
        }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
