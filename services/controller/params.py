"""The controller's timeouts and navigation settings."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from services.common.goals.store import IDEMPOTENCY_TTL_S, KEEP_FINISHED
from services.controller.traffic import TrafficParams
from shared.method.local_navigation import NavigatorParams
from shared.method.navigation import NavigationParams
from shared.method.recovery import RecoveryParams


@dataclass(frozen=True)
class ControllerParams:
    """Timeouts, the goal store's limits and the navigation settings of the controller."""

    map_retry_s: float = 1.0  #: most wait between two map queries while the planner is missing
    map_timeout_s: float = 5.0
    sensor_timeout_s: float = 10.0
    base_timeout_s: float = 5.0
    truth_timeout_s: float = 2.0
    model_timeout_s: float = 10.0
    #: one attempt of one recognition job (the first of a model view builds its database)
    job_timeout_s: float = 60.0
    #: how long a step waits for some recognition worker before the goal fails: as long as
    #: the other services get (a router restart takes every worker away at once) [s]
    worker_grace_s: float = 30.0
    period_s: float = 0.1  #: control period of the lockstep clock (the base's) [s]
    realtime_period_s: float = 0.05  #: control period of the realtime clock: 20 Hz [s]
    #: a capture or a command is re-sent while its service is missing, for this long, before
    #: the goal fails with service_missing (rides out a router restart) [s]
    retry_window_s: float = 30.0
    #: after a restart, how long a resumed goal waits for its robot's base to come back [s]
    resume_wait_s: float = 30.0
    #: a robot found further than this from where it stood on its last node is not driven
    #: back blind (odometry only): its resumed goal fails with controller_restarted [m]
    max_return_m: float = 2.0
    keep_finished: int = KEEP_FINISHED  #: finished goals the store keeps
    idempotency_ttl_s: float = IDEMPOTENCY_TTL_S
    navigation: NavigationParams = field(default_factory=NavigationParams)
    navigator: NavigatorParams = field(default_factory=NavigatorParams)
    #: a node not reached: back off, relocalise, retry once, then block the edge (DESIGN §8)
    recovery: RecoveryParams = field(default_factory=RecoveryParams)
    #: the fleet's right of way: reservations ahead of each robot (DESIGN §12, issue #26)
    traffic: TrafficParams = field(default_factory=TrafficParams)

    def for_clock(self, realtime: bool) -> ControllerParams:
        """These settings with the realtime clock's period wherever a period is used (the
        pacing, the dead-reckoned hops, the search creep); unchanged for lockstep."""
        if not realtime:
            return self
        period = self.realtime_period_s
        return replace(self, period_s=period,
                       navigation=replace(self.navigation, period_s=period),
                       navigator=replace(self.navigator, period_s=period))
