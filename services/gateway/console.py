"""The operator console's parts of the gateway app: event hub, live feed, metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

from services.gateway.backend import GatewayBackend
from services.gateway.events import BUFFER_SIZE, CLIENT_QUEUE_SIZE, EventHub
from services.gateway.live import ROBOT_PERIOD_S, LiveFeed
from services.gateway.metrics import GatewayMetrics

HEARTBEAT_S = 15.0  #: a comment on an idle event stream, so proxies keep it open [s]


@dataclass(frozen=True)
class ConsoleSettings:
    heartbeat_s: float = HEARTBEAT_S
    robot_period_s: float = ROBOT_PERIOD_S
    buffer_size: int = BUFFER_SIZE
    client_queue_size: int = CLIENT_QUEUE_SIZE

    def __post_init__(self) -> None:
        if not 0 < self.heartbeat_s <= 3600:
            raise ValueError(f"heartbeat_s={self.heartbeat_s}: expected 0-3600 s")
        if not 0 < self.robot_period_s <= 10:
            raise ValueError(f"robot_period_s={self.robot_period_s}: expected 0-10 s")
        if self.buffer_size < 1 or self.client_queue_size < 1:
            raise ValueError("buffer_size and client_queue_size must be >= 1")


@dataclass
class Console:
    settings: ConsoleSettings
    hub: EventHub
    metrics: GatewayMetrics
    live: LiveFeed = field(repr=False)

    @classmethod
    def start(cls, backend: GatewayBackend, settings: ConsoleSettings) -> Console:
        hub = EventHub(settings.buffer_size, settings.client_queue_size)
        metrics = GatewayMetrics(backend.telemetry, backend.traffic)
        return cls(settings, hub, metrics,
                   LiveFeed(backend, hub, metrics, settings.robot_period_s))

    def close(self) -> None:
        self.live.close()
