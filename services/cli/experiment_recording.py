"""One evaluation experiment, run in process, recorded into one MCAP file (``eval --mcap``).

The in-process runner has no bus, so this module writes what the services would have sent,
as the same messages on the same keys: after every command the robot's odometry and true
pose (``robot_odom``, ``sim_truth``), at every control step the controller's step report
(``controller_step``), and the goal's status at the plan, at each node reached and at the
end (``controller_status``); the map summary, the nodes and each reference model as the
planner's replies. Through :class:`~services.viz.bridge.BusDispatcher` the Foxglove topics
follow, so a recording of an experiment reads, and replays, like one of the live system.
Log times are the simulated clock (lockstep: one control period per command).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import foxglove
import numpy as np

from services.common.step_reports import step_report
from services.planner.service import Planner
from services.viz.bridge import BusDispatcher, FoxgloveBridge
from services.viz.format import KIND_REPLY
from services.viz.foxglove_messages import floor_plan_walls
from services.viz.recording import BusRecorder, open_recording
from services.viz.ros2_recording import Ros2Recording, ros2_path
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import ErrorReply, GoalResidual, GoalStatus, Odometry, TruthPose
from shared.method.navigation import MissionEvents, NodeApproach
from shared.method.topomap import TopologicalMap
from shared.sim.robot import SimulatedRobot
from shared.sim.world import WALL, World


class ExperimentRecording:
    """Records one experiment: ``observe`` wraps the runner's ports, ``close`` ends the file."""

    def __init__(self, path: str | Path, tmap: TopologicalMap, world: World, *,
                 goal_id: str, target_node: int, robot_id: str = "robot-1",
                 ros2: bool = False) -> None:
        self.robot_id, self.goal_id, self.target_node = robot_id, goal_id, target_node
        self._ctx = foxglove.Context()
        self._writer = open_recording(path, self._ctx)
        self.recorder = BusRecorder(self._ctx)
        self._planner = Planner(tmap)
        # ros2: the ROS 2 twin beside the file (services.viz.ros2_recording)
        self.ros2 = Ros2Recording(ros2_path(path)) if ros2 else None
        self._dispatcher = BusDispatcher(FoxgloveBridge(self._ctx), self._model,
                                         self.recorder, self.ros2)
        self._dispatch = self._dispatcher.dispatch
        self._t0_ns = time.time_ns()
        self._last_ns = self._t0_ns
        self._robot: SimulatedRobot | None = None
        self._created_s = time.time()
        self._path: list[int] = []
        self._residuals: list[GoalResidual] = []
        self._steps = 0
        self._reference = (0, 0)
        self._scene = np.zeros((0, 4), np.float32)
        t = self._now_ns()
        self._dispatch(keys.PLANNER_MAP, encode(self._planner.summary()), t, KIND_REPLY)
        nodes = self._planner.nodes()
        self._dispatch(keys.PLANNER_NODES, encode(nodes), t, KIND_REPLY)
        self._dispatcher.bridge.set_map(
            nodes, floor_plan_walls(world.segments, world.segment_labels, WALL),
            world.segments, t)

    def _now_ns(self) -> int:
        """The simulated clock, as log time (never decreasing)."""
        sim_s = self._robot.base.time_s if self._robot is not None else 0.0
        self._last_ns = max(self._t0_ns + round(sim_s * 1e9), self._last_ns + 1)
        return self._last_ns

    def _model(self, node_id: int, view: int) -> np.ndarray:
        model = self._planner.model(node_id, view)
        # asked while a step report is dispatched: the reply shares the step's log time
        self._dispatch(keys.planner_model(node_id, view), encode(model), self._last_ns,
                       KIND_REPLY)
        return np.asarray(model.segments_cam_m, np.float64)

    # the runner's ports, observed ---------------------------------------------------------

    def observe(self, robot: SimulatedRobot, events: MissionEvents) -> tuple[Any, Any,
                                                                             MissionEvents]:
        """(sensor, base, events) for ``run_mission``: the robot's, recorded as they run."""
        self._robot = robot
        self._publish_pose()
        return _Sensor(self, robot), _Base(self, robot), MissionEvents(
            on_plan=self._chain(events.on_plan, self._on_plan),
            on_node_start=self._chain(events.on_node_start, self._on_node_start),
            on_step=self._chain(events.on_step, self._on_step),
            on_node_reached=self._chain(events.on_node_reached, self._on_node_reached),
            should_cancel=events.should_cancel)

    @staticmethod
    def _chain(first, second):
        def both(*args):
            if first is not None:
                first(*args)
            second(*args)
        return both

    def _publish_pose(self) -> None:
        assert self._robot is not None
        base, t = self._robot.base, self._now_ns()
        odo, true = base.odometry, base.true_pose
        self._dispatch(keys.robot_odom(self.robot_id), encode(Odometry(
            x_m=odo.x_m, y_m=odo.y_m, theta_rad=odo.theta_rad, stamp_s=base.time_s)), t)
        self._dispatch(keys.sim_truth(self.robot_id), encode(TruthPose(
            x_m=true.x_m, y_m=true.y_m, theta_rad=true.theta_rad, stamp_s=base.time_s)), t)

    def _on_plan(self, path: list[int]) -> None:
        self._path = list(path)
        self._status("active", current=path[0])

    def _on_node_start(self, node: int, view: int) -> None:
        self._reference = (node, view)

    def _on_step(self, node: int, step: Any) -> None:
        self._steps += 1
        if not hasattr(step, "estimates"):
            return
        report = step_report(self.robot_id, self.goal_id, self._steps, *self._reference,
                             self._scene, step, stamp_s=time.time())
        self._dispatch(keys.controller_step(self.robot_id), encode(report), self._now_ns())

    def _on_node_reached(self, approach: NodeApproach) -> None:
        if approach.dx_m is not None and approach.dy_m is not None and \
                approach.dtheta_rad is not None:
            self._residuals.append(GoalResidual(
                node=approach.node, dx_cm=approach.dx_m * 100.0, dy_cm=approach.dy_m * 100.0,
                dtheta_deg=math.degrees(approach.dtheta_rad)))
        self._status("active", current=approach.node)

    def _status(self, state: str, current: int | None = None, error=None) -> None:
        rest = self._path[self._path.index(current):] if current in self._path else []
        msg = GoalStatus(
            goal_id=self.goal_id, robot_id=self.robot_id, target_node=self.target_node,
            state=state, created_at_s=self._created_s, updated_at_s=time.time(),
            revision=len(self._residuals) + (0 if state == "active" else 1),
            path_nodes=tuple(self._path), current_node=current,
            next_node=rest[1] if len(rest) > 1 else None,
            nodes_remaining=max(len(rest) - 1, 0) if rest else None,
            residuals=tuple(self._residuals), error=error)
        self._dispatch(keys.controller_status(self.goal_id), encode(msg), self._now_ns())

    def close(self, reached: bool, error: dict | None = None) -> None:
        """The goal's final status, then the file's end."""
        last = self._residuals[-1].node if self._residuals else (
            self._path[0] if self._path else None)
        self._status("succeeded" if reached else "failed", current=last,
                     error=None if error is None else ErrorReply(
                         code=str(error.get("code", "internal"))[:64],
                         message=str(error.get("message", ""))[:2000]))
        self._writer.close()
        if self.ros2 is not None:
            self.ros2.close()


class _Sensor:
    def __init__(self, rec: ExperimentRecording, robot: SimulatedRobot) -> None:
        self._rec, self._robot = rec, robot

    def capture(self) -> np.ndarray:
        lines = self._robot.capture()
        self._rec._scene = lines
        return lines


class _Base:
    def __init__(self, rec: ExperimentRecording, robot: SimulatedRobot) -> None:
        self._rec, self._robot = rec, robot

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        self._robot.command(vx_mps, vy_mps, omega_radps)
        self._rec._publish_pose()

    def compass_rad(self) -> float:
        return self._robot.compass_rad()
