"""The simulated robot's physical state, kept on disk so that a restarted base resumes it.

A real robot does not move when its base driver restarts; a simulated one must not either, or a
base process killed mid-mission would teleport its robot back to the start node. With
``STEREONAV_SIM_STATE`` set (`stereonav up` sets one file per robot in its run folder), the base
writes the true pose, the odometry, its simulated clock and the last command it applied after
every change, and a restarted base starts from them. Unset, a restart starts again at the start
node, as before.

The file is JSON, written to a temporary file and renamed over the old one (never half
written). A file that is unreadable, malformed or of another robot stops the base at start-up
with a message naming it (StartupError): it is never silently ignored.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

from services.common import StartupError
from shared.method.geometry import Pose2D

VERSION = 1


@dataclass(frozen=True)
class BaseState:
    robot_id: str
    true_pose: Pose2D
    odometry: Pose2D
    time_s: float
    #: (seq, stamp_s) of the last command applied: a re-sent one is not applied twice
    last_cmd: tuple[int | None, float] | None
    commands: int


def _pose(p: Pose2D) -> list[float]:
    return [p.x_m, p.y_m, p.theta_rad]


def save(path: Path, state: BaseState) -> None:
    """Write ``state`` atomically (no fsync: a killed process loses nothing the kernel holds,
    and the state of a simulation need not survive a power cut)."""
    body = {"version": VERSION, "robot_id": state.robot_id, "true_pose": _pose(state.true_pose),
            "odometry": _pose(state.odometry), "time_s": state.time_s,
            "last_cmd": None if state.last_cmd is None else list(state.last_cmd),
            "commands": state.commands}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(body))
    os.replace(tmp, path)


def load(path: Path, robot_id: str) -> BaseState | None:
    """The state kept in ``path``, or None if there is no file yet."""
    try:
        raw = path.read_text()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise StartupError(f"simulated base state {path}: {e}") from None
    try:
        body = json.loads(raw)
        if body["version"] != VERSION:
            raise ValueError(f"version {body['version']!r}, expected {VERSION}")
        if body["robot_id"] != robot_id:
            raise ValueError(f"it is robot {body['robot_id']!r}'s, not {robot_id!r}'s")
        true_pose, odometry = (Pose2D(*map(float, body[k])) for k in ("true_pose", "odometry"))
        time_s = float(body["time_s"])
        values = [*_pose(true_pose), *_pose(odometry), time_s]
        if not all(math.isfinite(v) for v in values) or time_s < 0:
            raise ValueError("non-finite pose or negative time")
        last = body["last_cmd"]
        last_cmd = None if last is None else (None if last[0] is None else int(last[0]),
                                              float(last[1]))
        return BaseState(robot_id, true_pose, odometry, time_s, last_cmd, int(body["commands"]))
    except (ValueError, KeyError, TypeError, IndexError) as e:
        raise StartupError(f"simulated base state {path} is unreadable ({e}): remove it to "
                           "start the robot at its start node") from None
