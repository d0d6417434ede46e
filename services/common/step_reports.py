"""The controller's step reports: what each control step worked on, for viewers (issue #12).

The viz service shows the scene the controller sampled, the reference model reprojected at
the estimated alignment over it (paper Fig. 8) and the three estimates and control signals.
None of that is on the bus otherwise (the scene travels in a capture reply, the estimates
stay in the mission thread), so the controller publishes one
:class:`~shared.bus.schemas.NavigationStepReport` per step on ``keys.controller_step(robot)``.

It costs the control step next to nothing when nobody looks: a Zenoh publisher knows whether
any subscriber matches it (``matching_status``), and the report is not even built then. The
model is not in the report (the viz service fetches it from the planner once per reference),
so a report is the scene's lines plus a few numbers.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import NavigationStepReport
from shared.method.local_navigation import NavigationStep
from shared.method.navigation import MissionEvents

log = logging.getLogger(__name__)


def step_report(robot_id: str, goal_id: str, step_count: int, node: int, view: int,
                scene_lines_px: np.ndarray, step: NavigationStep,
                stamp_s: float | None = None) -> NavigationStepReport:
    """The report of one control step (`step` as `LocalNavigator.finish` returned it)."""
    est, sig = step.estimates, step.signals
    best = max(step.results, key=lambda r: r.score)
    return NavigationStepReport(
        robot_id=robot_id, goal_id=goal_id, step=step_count,
        stamp_s=time.time() if stamp_s is None else stamp_s, node_id=node, view=view,
        scene_lines_px=np.asarray(scene_lines_px, np.float32).reshape(-1, 4),
        trusted=bool(est.trusted), reached=bool(step.reached),
        scale_error=float(est.scale_error), out_of_plane_deg=float(est.out_of_plane.angle_deg),
        position_error_px=float(est.dx_px),
        u_x_mps=float(sig.u_x_mps), u_y_mps=float(sig.u_y_mps),
        u_theta_radps=float(sig.u_theta_radps),
        angle_deg=float(best.angle_deg), scale=float(best.scale),
        position_x_px=float(best.position_px[0]), position_y_px=float(best.position_px[1]),
        model_ref_x_px=float(best.model_reference_px[0]),
        model_ref_y_px=float(best.model_reference_px[1]),
        confidence=float(est.confidence),
    )


class StepReports:
    """One publisher per robot on ``keys.controller_step``; :meth:`wrap` adds reporting to a
    mission's events. Thread-safe (mission threads of several robots share it)."""

    def __init__(self, session: zenoh.Session) -> None:
        self._session = session
        self._lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self.published = 0

    def _publisher(self, robot_id: str) -> zenoh.Publisher:
        with self._lock:
            pub = self._publishers.get(robot_id)
            if pub is None:
                pub = self._session.declare_publisher(keys.controller_step(robot_id))
                self._publishers[robot_id] = pub
            return pub

    def wrap(self, events: MissionEvents, robot_id: str, goal_id: str,
             last_scene: Callable[[], np.ndarray | None]) -> MissionEvents:
        """`events` whose on_node_start / on_step also publish this mission's step reports;
        `last_scene` returns the scene the step was computed from (the sensor's last)."""
        pub = self._publisher(robot_id)
        reference = [0, 0]  # node, view being approached
        count = [0]
        inner_start, inner_step = events.on_node_start, events.on_step

        def on_node_start(node: int, view: int) -> None:
            reference[:] = [node, view]
            if inner_start:
                inner_start(node, view)

        def on_step(node: int, step) -> None:
            count[0] += 1
            if inner_step:
                inner_step(node, step)
            scene = last_scene()
            if scene is None or not isinstance(step, NavigationStep):
                return
            try:
                # nobody looks: build nothing (zenoh's stub types matching_status as bool; it
                # is a MatchingStatus)
                if not pub.matching_status.matching:  # type: ignore[attr-defined]
                    return
                msg = step_report(robot_id, goal_id, count[0], reference[0], reference[1],
                                  scene, step)
                pub.put(encode(msg))
                self.published += 1
            except (zenoh.ZError, ValueError) as e:  # a viewer's feed never stops a mission
                log.warning("step report of %s not published: %s", robot_id, e)

        return MissionEvents(on_plan=events.on_plan, on_node_start=on_node_start,
                             on_step=on_step, on_node_reached=events.on_node_reached,
                             should_cancel=events.should_cancel, may_hop=events.may_hop)

    def close(self) -> None:
        with self._lock:
            for pub in self._publishers.values():
                pub.undeclare()
            self._publishers.clear()
