"""`python -m services.cli.bench.recording`: what recording costs a control step (issue #12).

One launched system (router, planner, base, sensor, workers, controller, gateway as
processes) on a 4-node stretch of world 0's corridor drives the robot back and forth between
nodes 0 and 1 in lockstep. Missions alternate between no recorder and a recorder (the viz
service with ``STEREONAV_RECORD_PATH``, as ``stereonav up --record`` starts it; it subscribes
to every key, so the controller then also builds and publishes its step reports), in the
order off, on, off, on, ... so that a drift of the machine's load hits both alike. Per
mission: wall time over commands sent (one per control period; the base's odometry carries
the command's sequence number). Also, in process: the controller's step-report hook per step
(matching check, report built, encoded, put) with and without a subscriber.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from services.cli.bench import emit
from services.cli.bench.bus import corridor_map
from services.cli.launcher import LocalSystem, SystemConfig
from services.common import request
from shared.bus import keys
from shared.bus.codec import decode
from shared.bus.schemas import GoalRequest, GoalStatus, Odometry
from shared.bus.session import free_tcp_port, open_session

ROBOT = "robot-1"
#: a benchmark may wait a fixed time: the recorder's start-up (map, world) is not a step cost
RECORDER_SETTLE_S = 5.0


def _cpu_s(child) -> float:
    """User + system CPU seconds of a child process so far (Linux /proc)."""
    if child is None or child.proc is None:
        return 0.0
    fields = Path(f"/proc/{child.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Watch:
    """Goal statuses and the commands the base applied (odometry whose cmd_seq changed: the
    base publishes its odometry after each command, and a heartbeat in between)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.cond = threading.Condition()
        self.states: dict[str, str] = {}
        self.commands = 0
        self._last_seq: int | None = None
        self._subs = [session.declare_subscriber(keys.CONTROLLER_STATUS_ALL, self._on_status),
                      session.declare_subscriber(keys.robot_odom(ROBOT), self._on_odom)]

    def _on_status(self, sample: zenoh.Sample) -> None:
        g = decode(sample.payload.to_bytes(), expected=GoalStatus)
        with self.cond:
            self.states[g.goal_id] = g.state
            self.cond.notify_all()

    def _on_odom(self, sample: zenoh.Sample) -> None:
        o = decode(sample.payload.to_bytes(), expected=Odometry)
        with self.cond:
            if o.cmd_seq is not None and o.cmd_seq != self._last_seq:
                self.commands += 1
            self._last_seq = o.cmd_seq

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def mission(session: zenoh.Session, watch: _Watch, target: int, timeout_s: float) -> dict:
    """One goal to `target`; wall time and the commands it took."""
    with watch.cond:
        before = watch.commands
    t0 = time.perf_counter()
    goal = request(session, keys.CONTROLLER_GOAL_SUBMIT,
                   GoalRequest(robot_id=ROBOT, target_node=target), GoalStatus)
    with watch.cond:
        ok = watch.cond.wait_for(lambda: watch.states.get(goal.goal_id) in (
            "succeeded", "failed", "canceled"), timeout_s)
        wall = time.perf_counter() - t0
        commands = watch.commands - before
        state = watch.states.get(goal.goal_id)
    if not ok or state != "succeeded":
        raise RuntimeError(f"mission to node {target} ended {state!r}")
    return {"target": target, "wall_s": wall, "commands": commands,
            "ms_per_command": 1e3 * wall / max(commands, 1)}


def system_arms(map_path: Path, pairs: int, workers: int, rec_dir: Path) -> dict:
    config = SystemConfig(workers=workers, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}", map_path=str(map_path),
                          log_dir=rec_dir / "logs", log_level="WARNING", start_nodes=[0],
                          state_dir=rec_dir / "state")
    runs: dict[str, list[dict]] = {"without": [], "with": []}
    with LocalSystem(config, 4) as system, open_session(system.bus_settings()) as s:
        watch = _Watch(s)
        target = 1
        mission(s, watch, target, 300.0)  # warm-up: every worker builds its databases
        for k in range(2 * pairs):
            target = 1 - target
            # off, on, on, off, off, on, on, off: both arms drive both ways equally often
            recording = k % 4 in (1, 2)
            child = None
            if recording:
                child = system.spawn(system.viz_child(None, str(rec_dir / f"m{k}.mcap")))
                system.children.append(child)
                system.wait_token("viz", 60.0)
                time.sleep(RECORDER_SETTLE_S)  # it takes the map and generates the world
            try:
                cpu0 = _cpu_s(child)
                run = mission(s, watch, target, 300)
                if child is not None:
                    run["recorder_cpu_ms_per_command"] = (
                        1e3 * (_cpu_s(child) - cpu0) / max(run["commands"], 1))
                runs["with" if recording else "without"].append(run)
            finally:
                if child is not None and child.proc is not None:
                    child.proc.send_signal(signal.SIGTERM)
                    child.proc.wait(timeout=30)
                    system.children.remove(child)
        watch.close()
    sizes = [p.stat().st_size for p in rec_dir.glob("m*.mcap")]

    def summary(rs: list[dict]) -> dict:
        out = {"missions": len(rs), "commands": sum(r["commands"] for r in rs),
               "median_ms_per_command": statistics.median(r["ms_per_command"] for r in rs),
               "runs": rs}
        cpu = [r["recorder_cpu_ms_per_command"] for r in rs if "recorder_cpu_ms_per_command" in r]
        if cpu:
            out["recorder_cpu_ms_per_command_median"] = statistics.median(cpu)
        return out

    without, with_record = summary(runs["without"]), summary(runs["with"])
    return {"without_record": without, "with_record": with_record,
            "recording_bytes_median": int(statistics.median(sizes)) if sizes else 0,
            "ratio_with_vs_without": (with_record["median_ms_per_command"]
                                      / without["median_ms_per_command"])}


def step_hook_us(map_path: Path, scene: np.ndarray, n: int) -> dict:
    """The controller's step-report hook per step, in process: nobody subscribed vs a
    subscriber (report built, encoded, put), on a real step of the corridor's scene."""
    from services.common.step_reports import StepReports
    from shared.bus.session import start_router
    from shared.method.local_navigation import LocalNavigator
    from shared.method.navigation import MissionEvents
    from shared.method.topomap import load_map

    nav = LocalNavigator()
    nav.begin(load_map(map_path).node(1), 0)
    step = nav.step(scene)
    out: dict = {}
    with start_router() as router, open_session(router.client_settings()) as ctl, \
            open_session(router.client_settings()) as viewer:
        reports = StepReports(ctl)
        events = reports.wrap(MissionEvents(), ROBOT, "bench", lambda: scene)
        on_node_start, on_step = events.on_node_start, events.on_step
        assert on_node_start is not None and on_step is not None  # wrap sets both
        on_node_start(1, 0)
        for arm in ("no_subscriber", "subscriber"):
            sub = None
            if arm == "subscriber":
                sub = viewer.declare_subscriber(keys.controller_step(ROBOT), lambda s: None)
                pub = reports._publisher(ROBOT)
                # zenoh's stub types matching_status as bool; it is a MatchingStatus
                while not pub.matching_status.matching:  # type: ignore[attr-defined]
                    time.sleep(0.01)
            t0 = time.perf_counter()
            for _ in range(n):
                on_step(1, step)
            out[arm] = 1e6 * (time.perf_counter() - t0) / n
            if sub is not None:
                sub.undeclare()
        reports.close()
    out["scene_lines"] = len(scene)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", type=int, default=3, help="missions without and with a recorder")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--hook-steps", type=int, default=2000)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path, scene, _scale_range = corridor_map(Path(tmp) / "corridor.snmap")
        out = {"step_hook_us": step_hook_us(path, scene, args.hook_steps),
               **system_arms(path, args.pairs, args.workers, Path(tmp))}
    emit(out, args.json)


if __name__ == "__main__":
    main()
