"""The gateway process stops on SIGTERM with event streams open: each stream ends with a final
``shutdown`` event and the process exits within the bound a stop is allowed."""

from __future__ import annotations

import asyncio
import queue
import signal
import subprocess
import threading
import time
from pathlib import Path

import httpx
import pytest

from services.gateway.events import EventHub, HubClosed
from shared.bus.session import free_tcp_port, start_router
from tests.support.service_harness import WAIT_S, child_env, service_process

TOKEN = "operator-token-for-tests-0123456789"
#: the goal is an exit within 2 s of SIGTERM; 3 s of slack keep a loaded test machine from
#: failing it (the old gateway held an open stream for over 40 s)
STOP_BOUND_S = 2.0 + 3.0


def _stream_lines(base: str, lines: queue.Queue[str | None]) -> None:
    """Every line of one event stream into ``lines``; None when the stream ends."""
    try:
        with httpx.stream("GET", f"{base}/api/v1/events", params={"access_token": TOKEN},
                          timeout=httpx.Timeout(5.0, read=60.0)) as r:
            for line in r.iter_lines():
                lines.put(line)
    except httpx.HTTPError as e:
        lines.put(f"!! {e!r}")
    finally:
        lines.put(None)


def _until(lines: queue.Queue[str | None], pred, timeout_s: float) -> list[str]:
    """Lines read until one satisfies ``pred`` (included) or the stream ends."""
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if line is None:
            seen.append("<end>")
            return seen
        seen.append(line)
        if pred(line):
            return seen
    return seen


def _wait_serving(base: str, proc: subprocess.Popen[str], log: Path) -> None:
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        try:
            if httpx.get(f"{base}/health", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        threading.Event().wait(0.1)
    raise AssertionError(f"the gateway did not serve: {log.read_text()}")


def test_sigterm_ends_open_event_streams_and_the_gateway_exits(tmp_path: Path) -> None:
    log = tmp_path / "gateway.log"
    with start_router() as router, log.open("w") as err:
        port = free_tcp_port()
        # a long heartbeat: nothing but the stop may end a stream
        env = child_env(router, STEREONAV_HTTP_PORT=str(port), STEREONAV_API_TOKEN=TOKEN,
                        STEREONAV_SSE_HEARTBEAT_S="600")
        with service_process("gateway", env, stderr=err) as proc:
            base = f"http://127.0.0.1:{port}"
            _wait_serving(base, proc, log)
            streams = [queue.Queue[str | None]() for _ in range(2)]
            for lines in streams:
                threading.Thread(target=_stream_lines, args=(base, lines), daemon=True).start()
            for lines in streams:
                opened = _until(lines, lambda s: s.startswith(": connected"), WAIT_S)
                assert opened[-1].startswith(": connected"), opened

            proc.send_signal(signal.SIGTERM)
            sent = time.monotonic()
            code = proc.wait(timeout=30)
            took_s = time.monotonic() - sent
            ends = [_until(lines, lambda s: False, 5.0) for lines in streams]
    for rest in ends:
        assert "event: shutdown" in rest and rest[-1] == "<end>", rest
    assert code == 0, log.read_text()
    assert took_s < STOP_BOUND_S, f"exited {took_s:.1f} s after SIGTERM:\n{log.read_text()}"


def test_a_closed_hub_hands_over_what_was_queued_then_ends_every_stream() -> None:
    async def scenario() -> tuple[list[int], bool, bool]:
        hub = EventHub(first_id=1)
        loop = asyncio.get_running_loop()
        sub = hub.subscribe(loop)
        hub.publish("goal", "{}")
        hub.publish("goal", "{}")
        waiting = hub.subscribe(loop)
        pending = asyncio.ensure_future(waiting.next_batch(600.0))  # no event: it waits
        await asyncio.sleep(0)
        hub.close()
        ids = [e.id for e in await sub.next_batch(600.0)]
        with pytest.raises(HubClosed):
            await sub.next_batch(600.0)
        with pytest.raises(HubClosed):
            await asyncio.wait_for(pending, 5.0)  # woken by the close, not by its timeout
        late = hub.subscribe(loop)  # a client arriving during the stop
        with pytest.raises(HubClosed):
            await asyncio.wait_for(late.next_batch(600.0), 5.0)
        return ids, sub.closed, late.closed

    assert asyncio.run(scenario()) == ([1, 2], True, True)
