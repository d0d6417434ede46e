"""A gateway app served by a real uvicorn in a thread (real sockets: streams, flow control),
and a minimal Server-Sent Events reader for the tests."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import httpx
import uvicorn

from services.gateway.main import close_app
from shared.bus.session import free_tcp_port
from tests.support.wait import wait_until

WAIT_S = 20.0


@contextmanager
def serving(app) -> Iterator[str]:
    """Serve ``app`` on a free loopback port for the block; yields its base URL."""
    port = free_tcp_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                           lifespan="off", access_log=False))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    try:
        def started() -> bool:
            if not thread.is_alive():
                raise AssertionError("uvicorn did not start")
            return bool(server.started)

        wait_until(started, WAIT_S, message="uvicorn did not start in time")
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(WAIT_S)
        close_app(app)


@dataclass
class SseEvent:
    id: str | None
    event: str | None
    data: str

    def json(self):
        return json.loads(self.data)


def sse_events(response: httpx.Response, comments: list[str] | None = None) -> Iterator[SseEvent]:
    """Events of an open text/event-stream response, as they come; comments go to
    ``comments`` when given."""
    fields: dict[str, list[str]] = {}
    for line in response.iter_lines():
        if line == "":
            if "data" in fields or "event" in fields:
                yield SseEvent(fields.get("id", [None])[-1], fields.get("event", [None])[-1],
                               "\n".join(fields.get("data", [])))
            fields = {}
            continue
        if line.startswith(":"):
            if comments is not None:
                comments.append(line[1:].strip())
            continue
        name, _, value = line.partition(":")
        fields.setdefault(name, []).append(value[1:] if value.startswith(" ") else value)
