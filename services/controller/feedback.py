"""A mission's progress into the goal store: the plan, each node reached with its residual
and the robot's new anchor, and whether the mission should stop (the goal ended or the
controller is stopping)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

from services.common.goals.model import GoalState, InvalidTransition, Residual
from services.common.goals.store import GoalStore, RobotAnchor
from services.controller.adapters import BadReply, BaseReading, BusTruth, ServiceMissing
from services.controller.maps import path_length_m
from shared.method.geometry import Pose2D, relative_pose
from shared.method.navigation import MissionEvents, NodeApproach
from shared.method.topomap import TopologicalMap

log = logging.getLogger(__name__)


class MissionFeedback:
    """MissionEvents that write one goal's progress into the store.

    ``prefix``: the nodes a resumed goal had already driven before the anchor it resumes from
    (the goal's path reads start to target across the restart). ``reading``: the base's latest
    reading, stored with each node reached so a restarted controller finds the robot again.
    ``truth``: the simulation's true poses for the residuals, the robot's and the nodes'
    (None: no residuals).
    """

    def __init__(
        self, store: GoalStore, goal_id: str, robot_id: str, tmap: TopologicalMap,
        map_fingerprint: str,
        *, reading: Callable[[], BaseReading | None], truth: BusTruth | None,
        should_stop: Callable[[], bool], prefix: tuple[int, ...] = (),
    ) -> None:
        self._store, self._goal_id, self._robot_id, self._map = store, goal_id, robot_id, tmap
        self._fingerprint, self._reading, self._truth = map_fingerprint, reading, truth
        self._should_stop = should_stop
        self.prefix = prefix
        self.plan: list[int] = []
        self.reached = 0
        self.steps = 0
        self._t0 = time.monotonic()
        self._truth_warned = False

    def events(self) -> MissionEvents:
        return MissionEvents(on_plan=self.on_plan, on_node_start=self.on_node_start,
                             on_step=self.on_step, on_node_reached=self.on_node_reached,
                             should_cancel=self.should_cancel)

    def _update(self, anchor: RobotAnchor | None = None, **changes) -> None:
        try:
            self._store.update_feedback(self._goal_id, anchor=anchor, **changes)
        except InvalidTransition:  # canceled or paused meanwhile: should_cancel ends it next step
            if anchor is not None:  # the robot is on the node all the same
                self._store.set_anchor(self._robot_id, anchor)

    def on_plan(self, plan: list[int]) -> None:
        self.plan = list(plan)
        self._t0 = time.monotonic()
        self._update(path=[*self.prefix, *plan], current_node=plan[0],
                     next_node=plan[1] if len(plan) > 1 else None,
                     nodes_remaining=len(plan) - 1,
                     distance_remaining_m=path_length_m(self._map, plan), eta_s=None)

    def on_node_start(self, node: int, view: int) -> None:
        log.info("goal %s: approaching node %d on its model %d", self._goal_id, node, view)

    def on_step(self, node: int, step) -> None:
        self.steps += 1
        if log.isEnabledFor(logging.DEBUG):
            log.debug("goal %s: node %d step %d: %s", self._goal_id, node, self.steps,
                      getattr(step, "info", {}))

    def on_node_reached(self, approach: NodeApproach) -> None:
        self.reached += 1
        rest = self.plan[self.reached:]
        per_node_s = (time.monotonic() - self._t0) / self.reached
        reading = self._reading()
        anchor = None if reading is None else RobotAnchor(
            approach.node, approach.view, reading.odometry, reading.compass_rad,
            self._fingerprint)
        self._update(
            current_node=approach.node,
            next_node=rest[1] if len(rest) > 1 else None,
            nodes_remaining=len(rest) - 1,
            distance_remaining_m=path_length_m(self._map, rest),
            eta_s=per_node_s * (len(rest) - 1),
            residual=self._residual(approach),
            anchor=anchor,
        )

    def _residual(self, approach: NodeApproach) -> Residual | None:
        if self._truth is None:
            return None
        node = self._map.node(approach.node)
        try:
            pose = self._truth.pose()
            capture = self._truth.capture_pose(approach.node, self._fingerprint)
        except (ServiceMissing, BadReply) as e:
            if not self._truth_warned:
                log.warning("goal %s: no residuals, the simulation truth is missing: %s",
                            self._goal_id, e)
                self._truth_warned = True
            return None
        # Table 1's residual (DESIGN §4): heading along the reference's true view direction
        ref = Pose2D(capture.x_m, capture.y_m,
                     capture.theta_rad + node.models[approach.view].pan_rad)
        rel = relative_pose(ref, pose)
        dx, dy, dth = rel.x_m, rel.y_m, rel.theta_rad
        return Residual(approach.node, dx * 100.0, dy * 100.0, math.degrees(dth))

    def should_cancel(self) -> bool:
        if self._should_stop():
            return True
        goal = self._store.find(self._goal_id)
        return goal is None or goal.state is not GoalState.ACTIVE  # ended or paused
