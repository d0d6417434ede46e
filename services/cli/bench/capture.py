"""`python -m services.cli.bench.capture`: one capture as the controller asks it, in sensor
mode lines and in mode images, side by side in one run (the services in threads of this
process, on an embedded loopback router).

- ``lines``: the sensor's perturbed line segments (DESIGN §3);
- ``images_simulated``: the front end service asks the simulated sensor to render a pair,
  then detects the scene in it (what ``stereonav up --sensor images`` pays per step);
- ``images_bus``: the front end takes the latest frame a camera published (a rendered pair
  replayed at 10 Hz) and detects the scene: what a robot with a real camera pays, without
  the simulated rendering;
- ``images_model``: the same with the 3D model (teaching a node's view).

Each figure is the median wall time of ``--captures`` requests after one warm-up, and the
bytes of a capture reply and of a stereo frame. OpenCV runs on one thread. Absolute times
move with the machine's load: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from statistics import median

import cv2
import numpy as np
import zenoh

from services import base, frontend, sensor
from services.cli.bench import emit
from services.common import ServiceError, ServiceSettings, request
from services.common.calibrations import SIM_CALIBRATION_ID
from services.frontend import FrontEndSettings
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import CaptureReply, CaptureRequest, StereoFrame
from shared.bus.session import open_session, start_router
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.sim.exploration import exploration_path
from shared.sim.perturbation import profile, true_rig
from shared.sim.stereo_images import render_stereo_pair
from shared.sim.world import World, generate_world

ROBOT = "robot-1"


@contextmanager
def _running(run: Callable[..., None], settings: ServiceSettings, **kwargs: object
             ) -> Iterator[None]:
    stop = threading.Event()
    thread = threading.Thread(target=run, args=(settings, stop), kwargs=kwargs, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(30.0)


def _capture(session: zenoh.Session, want_model: bool = False) -> tuple[float, int]:
    """Seconds and reply bytes of one capture (retried while the services come up)."""
    deadline = time.monotonic() + 60.0
    while True:
        t0 = time.perf_counter()
        try:
            reply = request(session, keys.robot_capture(ROBOT),
                            CaptureRequest(robot_id=ROBOT, pan_rad=0.0, want_model=want_model),
                            CaptureReply, timeout_s=20.0)
        except ServiceError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
            continue
        return time.perf_counter() - t0, len(encode(reply))


def _figures(session: zenoh.Session, n: int, want_model: bool = False) -> dict:
    _capture(session, want_model)  # warm: routes, first query
    runs = [_capture(session, want_model) for _ in range(n)]
    return {"median_ms": round(1e3 * median(t for t, _ in runs), 2),
            "reply_bytes": runs[-1][1]}


def bench(world: World, n: int) -> dict:
    start = exploration_path(world)[0]
    pose = Pose2D(float(start[0]), float(start[1]), 0.0)
    out: dict = {}
    with ExitStack() as stack:
        router = stack.enter_context(start_router())
        session = stack.enter_context(open_session(router.client_settings()))

        def settings(service: str, **kw: object) -> ServiceSettings:
            return ServiceSettings(service=service, bus=router.client_settings(),
                                   instance=f"{service}-bench", **kw)  # type: ignore[arg-type]

        stack.enter_context(_running(base.run, settings("base", start_pose=pose)))
        with _running(sensor.run, settings("sensor"), world=world):
            out["lines"] = _figures(session, n)
        with _running(sensor.run, settings("sensor", sensor="images"), world=world), \
                _running(frontend.run, settings("frontend", robot_id=ROBOT)):
            out["images_simulated"] = _figures(session, n)
        left, right = render_stereo_pair(world, true_rig(StereoRig(), profile("paper")), pose,
                                         0.0, np.random.default_rng(0))
        frame = encode(StereoFrame(robot_id=ROBOT, seq=0, stamp_s=0.0, right_stamp_s=0.0,
                                   calibration_id=SIM_CALIBRATION_ID, left=left, right=right))
        out["frame_bytes"] = len(frame)
        stop = threading.Event()

        def camera() -> None:  # a camera at 10 Hz
            pub = session.declare_publisher(keys.robot_stereo_frames(ROBOT))
            while not stop.wait(0.1):
                pub.put(frame)
            pub.undeclare()

        cam = threading.Thread(target=camera, daemon=True)
        cam.start()
        # the calibration the frames name: the simulated sensor serves it (its renders unused)
        with _running(sensor.run, settings("sensor", sensor="images"), world=world), \
                _running(frontend.run, settings("frontend", robot_id=ROBOT),
                         fe=FrontEndSettings(source="bus")):
            out["images_bus"] = _figures(session, n)
            out["images_model"] = _figures(session, max(3, n // 3), want_model=True)
        stop.set()
        cam.join(5.0)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--captures", type=int, default=10)
    p.add_argument("--world-seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    figures = {"load_average": os.getloadavg(), "world_seed": args.world_seed,
               **bench(generate_world(args.world_seed), args.captures)}
    figures["load_average_after"] = os.getloadavg()
    emit(figures, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
