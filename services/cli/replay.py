"""`stereonav replay FILE.mcap [--speed X]`: a recording back on a bus of its own.

An embedded router, the viz service (``--foxglove [PORT]``) and the gateway (``--port``) as
processes, and the recording put back on the bus from this process
(:class:`services.viz.replay.Replay`): the recorded map and model replies are answered as the
planner would, then every recorded publication is sent at its pace. No planner, no
simulation, no controller: what the viewers show is the recording.
"""

from __future__ import annotations

import threading
from pathlib import Path

from services.cli.launcher import LocalSystem, SystemConfig
from services.viz.replay import Replay, read_bus_messages
from shared.bus.session import open_session


def run_replay(path: Path, *, speed: float, config: SystemConfig, gateway: bool,
               stop_event: threading.Event, hold: bool = False) -> int:
    """Replay ``path``; returns the number of messages published. ``hold``: keep the
    viewers up after the last message until ``stop_event`` is set."""
    n = sum(1 for m in read_bus_messages(path) if m.kind == "put")  # RecordingError first
    system = LocalSystem(config, n_nodes=0)
    try:
        system.start_router()
        if config.foxglove_port is not None or config.record_path:
            system.children.append(system.spawn(system.viz_child(config.foxglove_port,
                                                                 config.record_path)))
            system.wait_token("viz", 60.0)
        if gateway:
            system.children.append(system.spawn(system.service_child(
                "gateway", "services.gateway", STEREONAV_HTTP_PORT=str(config.port),
                STEREONAV_INSTANCE="gateway")))
        with open_session(system.bus_settings()) as session:
            replay = Replay(session, path, speed=speed)
            replies = replay.serve_replies()
            print(f"replaying {n} bus messages of {path} at ×{speed:g} "
                  f"({replies} recorded replies answered; logs in {system.log_dir}) ...",
                  flush=True)
            try:
                stats = replay.run(stop_event)
                print(f"replayed {stats.published} messages in {stats.duration_s:.1f} s",
                      flush=True)
                if hold and system.children and not stop_event.is_set():
                    print("the viewers stay up (the recorded replies too): press Ctrl-C to "
                          "stop", flush=True)
                    stop_event.wait()
            finally:
                replay.close()
        return stats.published
    finally:
        system.stop()
