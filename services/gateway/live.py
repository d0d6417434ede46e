"""What feeds the event stream: every goal change, and the robots while anyone listens.

- goals: the backend's ``watch_goals`` (the controller's status stream on the bus); each new
  revision is counted for /metrics and published as ``event: goal`` with the goal's JSON
  (the body of ``GET /api/v1/goals/{id}``). A repeated or late revision is dropped.
- robots: while a client is subscribed, a poller reads ``backend.robots()`` every
  ``robot_period_s`` and publishes ``event: robot`` (the body of ``GET /api/v1/robots/{id}``)
  for each navigating robot, and for any other robot whose state, node or pose changed. The
  default period of 0.25 s gives a moving robot four events a second.
- traffic (issue #26): the same poller reads ``backend.traffic()`` and publishes
  ``event: traffic`` (the body of ``GET /api/v1/traffic``) whenever who holds what or who waits
  for whom changed (the leases' ages alone are no change). Nothing while traffic control is off.
"""

from __future__ import annotations

import logging
import threading

from services.common.goals.model import Goal
from services.gateway.backend import BackendError, GatewayBackend
from services.gateway.events import EventHub
from services.gateway.metrics import GatewayMetrics
from services.gateway.models import GoalPublic, RobotPublic, TrafficPublic

log = logging.getLogger(__name__)

ROBOT_PERIOD_S = 0.25  #: robot events while a robot moves: 4 a second


class LiveFeed:
    """Goal changes and robot poses into the hub; ``close()`` stops both."""

    def __init__(self, backend: GatewayBackend, hub: EventHub, metrics: GatewayMetrics,
                 robot_period_s: float = ROBOT_PERIOD_S) -> None:
        self._backend, self._hub, self._metrics = backend, hub, metrics
        self._period_s = robot_period_s
        self._stop = threading.Event()
        self._last_robot: dict[str, str] = {}
        self._last_traffic: str | None = None
        try:
            self._unwatch = backend.watch_goals(self.on_goal)
        except BackendError as e:  # the page still works, from REST, without goal events
            log.error("no goal events: %s", e)
            self._unwatch = lambda: None
        self._poller: threading.Thread | None = None
        self._poller_lock = threading.Lock()

    def ensure_polling(self) -> None:
        """Start the robot poller (at the first event-stream client)."""
        with self._poller_lock:
            if self._poller is None and not self._stop.is_set():
                self._poller = threading.Thread(target=self._poll_robots,
                                                name="robot-events", daemon=True)
                self._poller.start()

    def on_goal(self, goal: Goal) -> None:
        if self._metrics.observe_goal(goal):
            self._hub.publish("goal", GoalPublic.of(goal).model_dump_json())

    def poll_once(self) -> int:
        """Publish the robots that moved or changed; returns how many were published."""
        published = 0
        for info in self._backend.robots():
            robot = RobotPublic.model_validate(info)
            data = robot.model_dump_json()
            if robot.state == "navigating" or self._last_robot.get(robot.robot_id) != data:
                self._last_robot[robot.robot_id] = data
                self._hub.publish("robot", data)
                published += 1
        return published

    def poll_traffic(self) -> bool:
        """Publish the reservation table if it changed; returns whether it did."""
        try:
            state = self._backend.traffic()
        except BackendError as e:
            log.debug("traffic events paused: %s", e)
            return False
        if not state.enabled:
            return False
        public = TrafficPublic.model_validate(state)
        unaged = public.model_copy(update={"holds": [
            h.model_copy(update={"reported_s_ago": 0.0}) for h in public.holds]})
        seen = unaged.model_dump_json()
        if seen == self._last_traffic:
            return False
        self._last_traffic = seen
        self._hub.publish("traffic", public.model_dump_json())
        return True

    def _poll_robots(self) -> None:
        clients = 0
        while not self._stop.is_set():
            if not self._hub.wait_for_subscribers(timeout_s=0.5):
                clients = 0
                continue
            now = self._hub.subscribers()
            if now > clients:  # a new client: every robot afresh, moving or not
                self._last_robot.clear()
                self._last_traffic = None
            clients = now
            try:
                self.poll_once()
                self.poll_traffic()
            except (BackendError, TimeoutError) as e:
                log.debug("robot events paused: %s", e)
            except Exception:  # the poller must outlive any one bad answer
                log.exception("robot events: polling the robots failed")
            self._stop.wait(self._period_s)

    def close(self) -> None:
        self._stop.set()
        self._unwatch()
        with self._poller_lock:
            poller = self._poller
        if poller is not None:
            poller.join(timeout=5.0)
