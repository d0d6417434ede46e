from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import StreamingResponse

from services.gateway.deps import ConsoleDep
from services.gateway.events import SHUTDOWN_EVENT, ClientTooSlow, HubClosed, parse_event_id

router = APIRouter(tags=["events"])

RETRY_MS = 2000  #: how long a browser waits before it reconnects


@router.get("/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}},
                             "description": "`event: goal` / `robot` / `resync`, each with an "
                                            "`id:`; a comment heartbeat; `shutdown` (no "
                                            "`id:`) last when the gateway stops"}})
async def stream_events(
    request: Request,
    console: ConsoleDep,
    last_event_id: Annotated[str | None, Header(max_length=64)] = None,
    resume_after: Annotated[str | None, Query(alias="last_event_id", max_length=64)] = None,
) -> StreamingResponse:
    """Server-Sent Events: goal changes and robot poses; resumes after `Last-Event-ID` (the
    header a browser sends when it reconnects, or `?last_event_id=` for a new EventSource)."""
    hub, heartbeat_s = console.hub, console.settings.heartbeat_s
    if last_event_id is None:
        last_event_id = resume_after
    resume = parse_event_id(last_event_id) if last_event_id is not None else None
    if last_event_id is not None and resume is None:
        resume = -1  # not an id of ours: the client is told to resync
    console.live.ensure_polling()
    sub = hub.subscribe(asyncio.get_running_loop(), resume)

    async def stream() -> AsyncIterator[bytes]:
        try:
            yield f"retry: {RETRY_MS}\n: connected, last id {hub.last_id}\n\n".encode()
            if sub.resync is not None:
                yield sub.resync.encode()
            while True:
                batch = await sub.next_batch(heartbeat_s)
                if not batch:
                    yield b": heartbeat\n\n"
                    continue
                yield b"".join(e.encode() for e in batch)
        except ClientTooSlow:
            return  # the client reconnects with Last-Event-ID and resumes from the buffer
        except HubClosed:
            yield SHUTDOWN_EVENT  # the gateway stops: the stream ends instead of holding it
        finally:
            hub.unsubscribe(sub)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
