"""Counting the messages a service receives and rejects, per key expression: what a
QueryServer (`services.common.queries`) counts and the telemetry (`services.common.telemetry`)
publishes. Its own module so that neither of those two imports the other's."""

from __future__ import annotations

import threading
from collections import Counter


class MessageCounters:
    """Messages received and rejected (did not decode), per key expression; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()

    def count(self, key: str, *, rejected: bool = False) -> None:
        with self._lock:
            self.received[key] += 1
            if rejected:
                self.rejected[key] += 1

    def snapshot(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {"received": dict(self.received), "rejected": dict(self.rejected)}
