"""A controller under test with everything around it scripted or real, over in-process Zenoh.

`System`: a router, the real planner on a small synthetic map (`MAP`: nodes 0-1-2 on a line,
node 3 cut off), a scripted robot (base, sensor and truth queryables: `ScriptedRobot`),
scripted recognition workers (`ScriptedWorker`, answering a chosen trusted result), the real
controller in a thread and a client session; `StatusLog` collects every published
`GoalStatus`. The mission logic then runs in a few control steps with known answers: the
residual at every node is the `OFFSET` the scripted truth puts the robot at.
`real_services`: the real planner, base, sensor and recognition workers instead (on
conftest's `corridor_map`, for one).

Shared by the controller's and the gateway's tests.
"""

from __future__ import annotations

import math
import threading
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import zenoh

from services import controller
from services.common import QueryServer, ServiceError, declare_service_token, request
from services.controller import ControllerParams
from shared.bus import keys
from shared.bus.codec import decode
from shared.bus.pool import serve_worker
from shared.bus.schemas import (
    CaptureReply,
    CaptureRequest,
    CaptureTruths,
    GoalRequest,
    GoalStatus,
    Odometry,
    RecognitionJob,
    Scene,
    TruthPose,
    VelocityCommand,
)
from shared.bus.session import Router, open_session, start_router
from shared.method.geometry import Pose2D, compose
from shared.method.navigation import NavigationParams
from shared.method.topomap import Node, StereoModel, TopologicalMap, map_fingerprint
from shared.sim.capture_truth import true_view_pose
from shared.sim.mapbuild import save_built
from tests.support.service_harness import WAIT_S, ServiceThread, running, settings_for, wait_ready

ROBOT = "robot-1"
#: where the scripted truth puts the robot at every approached node, in the reference frame
#: of the node's model (ΔX along its view direction, ΔY across, Δθ)
OFFSET = Pose2D(0.05, -0.02, math.radians(0.3))


# --- a small synthetic map: nodes 0-1-2 on a line, node 3 cut off --------------------------


def synthetic_map(xy_m=((0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (9.0, 0.0)),
                  edges=((0, 1), (1, 2))) -> TopologicalMap:
    rng = np.random.default_rng(3)
    nodes = []
    for k, (x, y) in enumerate(xy_m):
        believed = Pose2D(x, y, 0.0)
        true = Pose2D(x + 0.03, y - 0.01, 0.004)
        models = tuple(
            StereoModel(
                np.concatenate([rng.uniform(-1.5, 1.5, (80, 2, 2)),
                                np.full((80, 2, 1), 4.0)], axis=2).astype(np.float32),
                math.radians(30.0 * v),
            )
            for v in range(12)
        )
        nodes.append(Node(k, believed, true, models))
    return TopologicalMap(tuple(nodes), tuple(edges), {"world_seed": 0})


MAP = synthetic_map()
#: a loop for recovery: 0-1-2 along y = 0, and the detour 0-3-4-2 one metre north
LOOP_MAP = synthetic_map(((0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (0.0, 1.0), (2.0, 1.0)),
                         ((0, 1), (1, 2), (0, 3), (3, 4), (4, 2)))


# --- scripted robot and workers -------------------------------------------------------------


@dataclass
class Script:
    """What the scripted services answer; shared by the robot and the workers."""

    scale: float = 1.0  # 1.0: every node is reached in 4 steps; else never
    #: nodes never reached whatever `scale` says (an obstacle across the way to them)
    unreachable: set[int] = field(default_factory=set)
    last_job: tuple[int, int] | None = None  # (node, view) of the latest recognition job
    jobs: list[int] = field(default_factory=list)  # the node of every recognition job
    commands: list[VelocityCommand] = field(default_factory=list)
    cond: threading.Condition = field(default_factory=threading.Condition)

    def wait(self, predicate, timeout_s: float = WAIT_S) -> None:
        with self.cond:
            assert self.cond.wait_for(lambda: predicate(self), timeout_s), "timed out"


def recognition_result(angle_deg: float, scale: float) -> dict:
    """A trusted result peaking at angle 0, scale `scale`, the model where the scene is."""
    z = np.zeros(0)
    score = 0.97 - 0.001 * angle_deg**2
    return {
        "angle_deg": angle_deg, "entry_scales": np.ones(1), "entry_scores": np.array([score]),
        "best_entry": 0, "score": score, "floor": 0.8, "margin": 0.5,
        "model_lines": z.astype(np.int64), "scene_lines": z.astype(np.int64),
        "label_scores": z, "initial_scale": scale, "scale": scale,
        "position_px": np.array([320.0, 240.0]), "model_reference_px": np.array([320.0, 240.0]),
        "n_position_votes": 100, "position_support": 0.9, "n_scale_votes": 50,
        "scale_support": 0.9, "n_lines": 50, "confidence": 1.0, "trusted": True,
    }


class ScriptedRobot:
    """A robot's base (cmd, truth) and sensor (capture) as queryables of one session."""

    def __init__(self, session: zenoh.Session, script: Script, *, sensor: bool = True,
                 tmap: TopologicalMap = MAP) -> None:
        start = Pose2D(0.1, 0.05, 0.0)  # nearest to node 0
        self.script, self.odom, self.map = script, start, tmap
        self.compass = start.theta_rad
        self.stop = threading.Event()
        self.server = QueryServer(session)
        self.server.add(keys.robot_cmd(ROBOT), VelocityCommand, self.on_cmd)
        self.server.add(keys.sim_truth(ROBOT), None, self.on_truth)
        self.server.add(keys.SIM_CAPTURE_TRUTH, None, self.on_capture_truth)
        if sensor:
            self.server.add(keys.robot_capture(ROBOT), CaptureRequest, self.on_capture)
        self.thread = threading.Thread(target=self.server.serve, args=(self.stop,), daemon=True)
        self.thread.start()
        self.token = declare_service_token(session, "base", ROBOT)

    def on_cmd(self, cmd: VelocityCommand, key: str) -> Odometry:
        self.compass += 0.1 * cmd.omega_radps
        with self.script.cond:
            self.script.commands.append(cmd)
            self.script.cond.notify_all()
        # the odometry believes the robot on the node it last recognised (the truth offsets it)
        last = self.script.last_job
        odom = self.odom if last is None else self.map.node(last[0]).pose
        return Odometry(x_m=odom.x_m, y_m=odom.y_m, theta_rad=self.compass,
                        stamp_s=0.1 * len(self.script.commands), cmd_seq=cmd.seq,
                        compass_theta_rad=self.compass)

    def on_truth(self, _: None, key: str) -> TruthPose:
        node_id, view = self.script.last_job or (0, 0)
        node = self.map.node(node_id)
        ref = true_view_pose(node, view)
        p = compose(ref, OFFSET)
        return TruthPose(x_m=p.x_m, y_m=p.y_m, theta_rad=p.theta_rad, stamp_s=0.0)

    def on_capture_truth(self, _: None, key: str) -> CaptureTruths:
        poses = [n.true_pose for n in self.map.nodes]
        return CaptureTruths(x_m=tuple(p.x_m for p in poses), y_m=tuple(p.y_m for p in poses),
                             theta_rad=tuple(p.theta_rad for p in poses),
                             map_fingerprint=map_fingerprint(self.map))

    def on_capture(self, req: CaptureRequest, key: str) -> CaptureReply:
        lines = np.tile(np.array([[10.0, 20.0, 300.0, 40.0]], np.float32), (30, 1))
        return CaptureReply(scene=Scene(robot_id=ROBOT, stamp_s=0.0, pan_rad=0.0,
                                        lines_px=lines))

    def close(self) -> None:
        self.token.undeclare()
        self.stop.set()
        self.thread.join(WAIT_S)
        self.server.close()


class ScriptedWorker:
    def __init__(self, router: Router, worker_id: str, script: Script) -> None:
        self.session = open_session(router.client_settings())
        self.stop = threading.Event()

        def handler(job: RecognitionJob) -> list[dict]:  # one result per angle of the job
            script.last_job = (job.node_id, job.view)
            script.jobs.append(job.node_id)
            scale = 0.9 if job.node_id in script.unreachable else script.scale
            return [recognition_result(math.degrees(a), scale)
                    for a in (job.angle_rad, *job.more_angles_rad)]

        self.thread = threading.Thread(target=serve_worker,
                                       args=(self.session, worker_id, handler, self.stop),
                                       daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(WAIT_S)
        self.session.close()


class StatusLog:
    """Every GoalStatus the controller published, per goal."""

    def __init__(self, session: zenoh.Session) -> None:
        self.cond = threading.Condition()
        self.by_goal: dict[str, list[GoalStatus]] = {}
        self.sub = session.declare_subscriber(keys.CONTROLLER_STATUS_ALL, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), expected=GoalStatus)
        assert str(sample.key_expr) == keys.controller_status(msg.goal_id)
        with self.cond:
            self.by_goal.setdefault(msg.goal_id, []).append(msg)
            self.cond.notify_all()

    def history(self, goal_id: str) -> list[GoalStatus]:
        with self.cond:
            return sorted(self.by_goal.get(goal_id, []), key=lambda g: g.revision)

    def wait(self, goal_id: str, state: str, timeout_s: float = WAIT_S) -> GoalStatus:
        def found() -> GoalStatus | None:
            return next((g for g in self.by_goal.get(goal_id, []) if g.state == state), None)

        with self.cond:
            assert self.cond.wait_for(lambda: found() is not None, timeout_s), (
                f"goal {goal_id} never {state}: {[g.state for g in self.history(goal_id)]}")
            return found()  # type: ignore[return-value]


# --- the system under test ------------------------------------------------------------------

FAST = ControllerParams(
    map_retry_s=0.1, sensor_timeout_s=2.0, base_timeout_s=2.0, truth_timeout_s=2.0,
    job_timeout_s=5.0, worker_grace_s=0.5, retry_window_s=1.0,
    navigation=NavigationParams(max_steps_per_node=8),
)


class System:
    """Router, planner, scripted robot and workers, controller; a client session."""

    def __init__(self, tmp_path: Path, *, workers: int = 2, sensor: bool = True,
                 params: ControllerParams = FAST, planner: bool = True,
                 state_dir: Path | None = None, tmap: TopologicalMap = MAP) -> None:
        from services import planner as planner_service

        self.stack = ExitStack()
        self.router = self.stack.enter_context(start_router())
        self.client = self.stack.enter_context(open_session(self.router.client_settings()))
        self.robot_session = self.stack.enter_context(
            open_session(self.router.client_settings()))
        self.script = Script()
        self.map_path = tmp_path / "synthetic.snmap"
        save_built(tmap, self.map_path)
        self.planner_settings = settings_for(self.router, "planner",
                                             map_path=str(self.map_path))
        if planner:
            self.start_planner(planner_service.run)
        self.robot = ScriptedRobot(self.robot_session, self.script, sensor=sensor, tmap=tmap)
        self.stack.callback(self.robot.close)
        for k in range(workers):
            w = ScriptedWorker(self.router, f"w{k}", self.script)
            self.stack.callback(w.close)
        self.status = StatusLog(self.client)
        self.stack.callback(self.status.sub.undeclare)
        self.controller: controller.Controller | None = None
        self._controller_ready = threading.Event()
        self.controller_settings = settings_for(self.router, "controller", state_dir=state_dir)
        self.start_controller(params, wait=planner)

    def start_controller(self, params: ControllerParams = FAST, *, wait: bool = True) -> None:
        """A controller thread (another one, after ``ctl.stop()``: a restart); with `wait`,
        once it answers on the bus and `controller` is that one."""
        self._controller_ready.clear()
        self.ctl = ServiceThread(controller.run, self.controller_settings, params=params,
                                 on_ready=self._ready)
        self.stack.callback(self.ctl.stop)
        if wait:
            wait_ready(self.client, self.ctl)
            assert self._controller_ready.wait(WAIT_S), "the controller did not start"

    def start_planner(self, run) -> None:
        self.stack.enter_context(running(self.client, run, self.planner_settings))

    def _ready(self, c: controller.Controller) -> None:
        self.controller = c
        self._controller_ready.set()

    def ask(self, key: str, msg, expected=GoalStatus):
        return request(self.client, key, msg, expected, timeout_s=5.0)

    def submit(self, target: int, robot: str = ROBOT) -> GoalStatus:
        return self.ask(keys.CONTROLLER_GOAL_SUBMIT, GoalRequest(robot_id=robot,
                                                                  target_node=target))

    def error_of(self, key: str, msg, expected=GoalStatus) -> ServiceError:
        with pytest.raises(ServiceError) as e:
            self.ask(key, msg, expected)
        return e.value

    def close(self) -> None:
        self.stack.close()



@contextmanager
def real_services(map_path: Path, world, sensor_profile: str | None = None, *,
                  profile: str | None = None, planner_state_dir: Path | None = None,
                  base_noise: str | None = None, blocked=None, sensor_mode: str = "lines"):
    """Router, planner, base, sensor and two recognition workers; yields (router, client).

    ``sensor_mode`` images: the sensor renders stereo pairs and a front end service makes the
    captures from them (issue #24).

    ``profile``: the simulation profile of the planner, the base and the sensor (None: the
    settings' default), ``sensor_profile`` the sensor's over it; ``planner_state_dir`` where
    the planner keeps taught maps; ``base_noise`` and ``blocked`` (where the robot bumps into
    something) go to the base."""
    from services import base, planner, recognition, sensor

    with ExitStack() as stack:
        router = stack.enter_context(start_router())
        client = stack.enter_context(open_session(router.client_settings()))
        kw: dict = {"map_path": str(map_path)}
        if profile is not None:
            kw["profile"] = profile
        stack.enter_context(running(client, planner.run, settings_for(
            router, "planner", state_dir=planner_state_dir, **kw)))
        noise = {} if base_noise is None else {"base_noise": base_noise}
        stack.enter_context(running(client, base.run,
                                    settings_for(router, "base", instance=ROBOT, **kw, **noise),
                                    blocked=blocked))
        sensor_kw = dict(kw) if sensor_profile is None else {**kw, "profile": sensor_profile}
        stack.enter_context(running(client, sensor.run, settings_for(
            router, "sensor", sensor=sensor_mode, **sensor_kw), world=world))
        if sensor_mode == "images":
            from services import frontend

            stack.enter_context(running(client, frontend.run, settings_for(
                router, "frontend", instance=ROBOT)))
        for k in range(2):
            stack.enter_context(running(client, recognition.run,
                                        settings_for(router, "recognition", instance=f"w{k}")))
        yield router, client
