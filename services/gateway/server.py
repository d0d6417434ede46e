"""uvicorn as the gateway runs it: a stop that event streams cannot hold up.

An event stream's response never ends by itself, and uvicorn's graceful shutdown waits for
every open response: one console tab kept the gateway alive after SIGTERM until the container
engine killed it. `GatewayServer` therefore closes the app's event streams as its shutdown
begins (each ends with a final ``shutdown`` event, see :mod:`services.gateway.events`), and
``timeout_graceful_shutdown`` bounds the wait for whatever still runs (a client that stopped
reading holds its response in flow control): after it uvicorn cancels those tasks.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any

import uvicorn
from uvicorn.config import LOGGING_CONFIG

#: how long a stop waits for responses still being sent before it cancels them [s]; with the
#: streams closed at once, the gateway exits well inside the 2 s a stop is allowed
GRACEFUL_SHUTDOWN_S = 1


class GatewayServer(uvicorn.Server):
    """uvicorn's server that calls ``on_shutdown`` (on its event loop) as a stop begins."""

    def __init__(self, config: uvicorn.Config, on_shutdown: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_shutdown = on_shutdown

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        self._on_shutdown()
        await super().shutdown(sockets)


def server_config(app: Any, host: str, port: int, log_level: str, *,
                  own_log_format: bool = True) -> uvicorn.Config:
    """The gateway's uvicorn settings; no access log: a request line may carry
    ``?access_token=`` (event streams). ``own_log_format`` False: uvicorn's loggers write
    through the process's own handler (JSON logs) instead of uvicorn's text format."""
    return uvicorn.Config(app, host=host, port=port, log_level=log_level, access_log=False,
                          lifespan="off", timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
                          log_config=LOGGING_CONFIG if own_log_format else None)
