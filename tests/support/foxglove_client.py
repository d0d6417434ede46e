"""A minimal Foxglove WebSocket client for the tests (the `websockets` package, in a thread).

It speaks the Foxglove WebSocket protocol: JSON control messages (``serverInfo``,
``advertise``, ``unadvertise``, ``status``, ``subscribe``) and binary message data (opcode 1,
uint32 subscription id, uint64 log time in ns, then the payload). Like the Foxglove app, it
follows a subscribed topic that the server advertises again under a new channel id, so a
re-advertised channel cannot leave it subscribed to an id the server no longer knows
("subscribe to unknown channel"); the server's status messages are kept and reported by a
wait that times out. The installed SDK's server negotiates the
subprotocol ``foxglove.sdk.v1``, the successor of ``foxglove.websocket.v1``; the client
offers both, as the Foxglove app does.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import struct
import threading
from collections.abc import Callable
from typing import Any

import websockets

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
WAIT_S = 30.0


class FoxgloveClient:
    """Connects to ``ws://host:port``; collects what the server sends. Thread-safe reads."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.url = f"ws://{host}:{port}"
        self.cond = threading.Condition()
        self.server_info: dict[str, Any] | None = None
        self.subprotocol: str | None = None
        self.closed: str | None = None
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self.messages: dict[str, list[tuple[int, bytes]]] = {}  # topic -> (log time, data)
        self.statuses: list[dict[str, Any]] = []  # the server's status messages, in order
        self._subs: dict[int, str] = {}
        self._wanted: set[str] = set()  # subscribed topics, followed across re-advertising
        self._next_sub = 1
        self._loop = asyncio.new_event_loop()
        self._ws: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._loop.run_until_complete(self._main())
        except BaseException as e:  # surfaced by wait()
            with self.cond:
                self._error = e
                self.cond.notify_all()

    async def _main(self) -> None:
        async with websockets.connect(self.url, subprotocols=SUBPROTOCOLS, proxy=None,
                                      max_size=None, close_timeout=2) as ws:
            self._ws = ws
            with self.cond:
                self.subprotocol = ws.subprotocol
            async for frame in ws:
                with self.cond:
                    self._on_frame(frame)
                    self.cond.notify_all()
            with self.cond:
                self.closed = f"closed by the server: {ws.close_code} {ws.close_reason}"
                self.cond.notify_all()

    def _on_frame(self, frame: str | bytes) -> None:
        if isinstance(frame, bytes):
            if frame[0] == 1:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self._subs.get(sub_id)
                if topic is not None:
                    self.messages.setdefault(topic, []).append((log_time, frame[13:]))
            return
        msg = json.loads(frame)
        if msg.get("op") == "serverInfo":
            self.server_info = msg
        elif msg.get("op") == "advertise":
            again = []
            for ch in msg["channels"]:
                old = self.channels.get(ch["topic"])
                self.channels[ch["topic"]] = ch
                if ch["topic"] in self._wanted and (old is None or old["id"] != ch["id"]):
                    again.append(ch["topic"])
            if again:  # a topic advertised anew under another id: follow it, as the app does
                self._send_subscribe(again)
        elif msg.get("op") == "unadvertise":
            gone = set(msg.get("channelIds", []))
            for topic in [t for t, ch in self.channels.items() if ch["id"] in gone]:
                del self.channels[topic]
        elif msg.get("op") == "status":
            self.statuses.append(msg)

    def wait(self, predicate: Callable[[FoxgloveClient], bool], timeout_s: float = WAIT_S,
             what: str | Callable[[], str] = "") -> None:
        with self.cond:
            ok = self.cond.wait_for(lambda: self._error is not None or predicate(self), timeout_s)
            if self._error is not None:
                raise AssertionError(f"websocket client failed: {self._error!r}")
            assert ok, (f"timed out waiting for {what() if callable(what) else what}"
                        + (f" ({self.closed})" if self.closed else "")
                        + (f"; the server said {self.statuses}" if self.statuses else ""))

    def subscribe(self, *topics: str) -> None:
        """Subscribe to `topics` once each is advertised, and stay subscribed to a topic the
        server advertises again under a new channel id."""
        self.wait(lambda c: all(t in c.channels for t in topics),
                  what=lambda: f"{topics} advertised (statuses {self.statuses})")
        with self.cond:
            self._wanted.update(topics)
            msg = self._subscribe_message(topics)
        asyncio.run_coroutine_threadsafe(self._ws.send(msg), self._loop).result(WAIT_S)

    def _subscribe_message(self, topics) -> str:
        subs = []
        for topic in topics:
            sub_id, self._next_sub = self._next_sub, self._next_sub + 1
            self._subs[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        return json.dumps({"op": "subscribe", "subscriptions": subs})

    def _send_subscribe(self, topics) -> None:
        """From the client's own loop (a frame handler): subscribe without waiting."""
        self._loop.create_task(self._ws.send(self._subscribe_message(topics)))

    def counts(self) -> dict[str, int]:
        with self.cond:
            return {t: len(m) for t, m in self.messages.items()}

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        with self.cond:
            return list(self.messages.get(topic, []))

    def close(self) -> None:
        if self._ws is not None and self._thread.is_alive():
            done = asyncio.run_coroutine_threadsafe(self._ws.close(), self._loop)
            # a server that went first: the thread ends with the socket all the same
            with contextlib.suppress(Exception):
                done.result(WAIT_S)
        self._thread.join(WAIT_S)
