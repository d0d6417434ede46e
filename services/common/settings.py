"""A service's settings from ``STEREONAV_*`` variables, validated (see :mod:`services.common`)."""

from __future__ import annotations

import math
import os
import socket
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared.bus import keys
from shared.bus.session import BusSettings, ConfigError
from shared.method.geometry import Pose2D
from shared.sim.base import NOISE_MODELS
from shared.sim.profiles import SIM_PROFILE_NAMES

PROFILES = SIM_PROFILE_NAMES  #: none, paper, double, crowded (shared.sim.profiles)
CLOCKS = ("lockstep", "realtime")
SENSOR_MODES = ("lines", "images")  #: what the sensor gives (issue #24)
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
#: text: one line for a person; json: one JSON object a line, with service and instance ids
LOG_FORMATS = ("text", "json")
#: The environment every service process is started with, besides its STEREONAV_* settings:
#: one BLAS thread each. The processes are the parallelism; with OpenBLAS's default (a thread
#: per core, spinning after each call) six services on 2 cores spend their time waiting on
#: each other's spinning threads (the bus step measured 2.6x the in-process one with them).
SERVICE_PROCESS_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def _get(environ: Mapping[str, str], name: str) -> str:
    return environ.get(name, "").strip()


def env_int(environ: Mapping[str, str], name: str, default: int, *, minimum: int = 0) -> int:
    """An integer variable ``>= minimum``; ConfigError naming it otherwise."""
    raw = _get(environ, name)
    if not raw:
        return default
    try:
        value = int(raw, 10)
    except ValueError:
        value = None
    if value is None or value < minimum:
        raise ConfigError(f"{name}={raw!r}: expected an integer >= {minimum}")
    return value


def env_choice(
    environ: Mapping[str, str], name: str, choices: tuple[str, ...], default: str,
    *, upper: bool = False,
) -> str:
    """One of ``choices`` (compared case-insensitively); ConfigError naming them otherwise."""
    raw = _get(environ, name)
    if not raw:
        return default
    value = raw.upper() if upper else raw.lower()
    if value not in choices:
        raise ConfigError(f"{name}={raw!r}: expected one of {' | '.join(choices)}")
    return value


def env_id(environ: Mapping[str, str], name: str, default: str) -> str:
    """A key-safe id (see ``shared.bus.keys.validate_id``)."""
    raw = _get(environ, name) or default
    try:
        return keys.validate_id(raw, name)
    except keys.InvalidIdError as e:
        raise ConfigError(str(e)) from None


def env_pose(environ: Mapping[str, str], name: str) -> Pose2D | None:
    """``x,y,theta`` (m, m, rad), three finite numbers; None when unset."""
    raw = _get(environ, name)
    if not raw:
        return None
    parts = [p.strip() for p in raw.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{name}={raw!r}: expected x,y,theta (three finite numbers: m, m, rad)")
    return Pose2D(values[0], values[1], values[2])


def default_state_dir(environ: Mapping[str, str]) -> Path:
    """The user's state directory for stereonav: ``$XDG_STATE_HOME/stereonav``, else
    ``~/.local/state/stereonav`` (the XDG base directory specification)."""
    xdg = _get(environ, "XDG_STATE_HOME")
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "stereonav"
    home = _get(environ, "HOME") or os.path.expanduser("~")
    if not home or not os.path.isabs(home):
        raise ConfigError("STEREONAV_STATE_DIR is unset and there is no home directory: set it")
    return Path(home) / ".local" / "state" / "stereonav"


def env_state_dir(environ: Mapping[str, str]) -> Path:
    """``STEREONAV_STATE_DIR`` as an absolute path (``~`` expanded), else the default."""
    raw = _get(environ, "STEREONAV_STATE_DIR")
    if not raw:
        return default_state_dir(environ)
    if "\x00" in raw:
        raise ConfigError("STEREONAV_STATE_DIR contains a NUL byte")
    return Path(os.path.abspath(os.path.expanduser(raw)))


def instance_host(service: str) -> str:
    """The host part of a default instance id: the hostname made key-safe (a container's
    hostname is its id), ``service`` if nothing is left of it."""
    host = "".join(c if c.isalnum() or c in "_-." else "-" for c in socket.gethostname())
    return host.lstrip(".") or service


def default_instance(service: str) -> str:
    """``<hostname>-<pid>``, made key-safe."""
    host = instance_host(service)
    pid = str(os.getpid())
    return f"{host[: 63 - len(pid)]}-{pid}"


@dataclass(frozen=True)
class ServiceSettings:
    """Everything a service's ``run`` needs, validated (see the module docstring)."""

    service: str
    bus: BusSettings = field(default_factory=BusSettings)
    robot_id: str = "robot-1"
    map_path: str | None = None
    world_seed: int = 0
    profile: str = "paper"
    #: the simulated base's noise model: biased (DESIGN §3) or white (the first model)
    base_noise: str = "biased"
    clock: str = "lockstep"
    #: lines: the sensor gives line segments; images: stereo pairs for the front end (#24)
    sensor: str = "lines"
    log_level: str = "INFO"
    log_format: str = "text"
    instance: str = "local"
    start_node: int = 0
    start_pose: Pose2D | None = None
    """When set, the simulated base starts here instead of at ``start_node``'s true pose."""
    state_dir: Path | None = None
    """Where state worth keeping lives (the controller's goals, the gateway's token); None:
    nothing is kept (built in code, e.g. by tests). ``from_env`` always sets it."""
    sim_state_path: Path | None = None
    """The simulated base keeps its robot's pose here, so that a restarted base resumes it."""
    start_unknown: bool = False
    """The simulated base reports its odometry in an arbitrary frame (a random rigid
    transform of the map's) and says so: the controller relocalises the robot (issue 10)."""

    def __post_init__(self) -> None:
        try:
            keys.validate_id(self.service, "service name")
            keys.validate_id(self.robot_id, "robot id")
            keys.validate_id(self.instance, "service instance")
        except keys.InvalidIdError as e:
            raise ConfigError(str(e)) from None
        if self.profile not in PROFILES:
            raise ConfigError(f"profile {self.profile!r}: expected one of {' | '.join(PROFILES)}")
        if self.base_noise not in NOISE_MODELS:
            raise ConfigError(f"base noise {self.base_noise!r}: expected one of "
                              f"{' | '.join(NOISE_MODELS)}")
        if self.sensor not in SENSOR_MODES:
            raise ConfigError(f"sensor {self.sensor!r}: expected one of "
                              f"{' | '.join(SENSOR_MODES)}")
        if self.clock not in CLOCKS:
            raise ConfigError(f"clock {self.clock!r}: expected one of {' | '.join(CLOCKS)}")
        if self.log_level not in LOG_LEVELS:
            raise ConfigError(f"log level {self.log_level!r}: expected one of {LOG_LEVELS}")
        if self.log_format not in LOG_FORMATS:
            raise ConfigError(f"log format {self.log_format!r}: expected one of {LOG_FORMATS}")
        if self.world_seed < 0 or self.start_node < 0:
            raise ConfigError("world_seed and start_node must be >= 0")

    @classmethod
    def from_env(cls, environ: Mapping[str, str], *, service: str) -> ServiceSettings:
        """Settings of ``service`` from ``STEREONAV_*`` variables; raises ConfigError."""
        robot_id = env_id(environ, "STEREONAV_ROBOT_ID", "robot-1")
        # a robot's base and sensor are named after the robot: the controller and the gateway
        # find robots by the base's readiness token
        per_robot = service in ("base", "sensor", "frontend")
        return cls(
            service=service,
            bus=BusSettings.from_env(environ),
            robot_id=robot_id,
            map_path=_get(environ, "STEREONAV_MAP_PATH") or None,
            world_seed=env_int(environ, "STEREONAV_WORLD_SEED", 0),
            profile=env_choice(environ, "STEREONAV_PROFILE", PROFILES, "paper"),
            base_noise=env_choice(environ, "STEREONAV_BASE_NOISE", NOISE_MODELS, "biased"),
            clock=env_choice(environ, "STEREONAV_CLOCK", CLOCKS, "lockstep"),
            sensor=env_choice(environ, "STEREONAV_SENSOR", SENSOR_MODES, "lines"),
            log_level=env_choice(environ, "STEREONAV_LOG_LEVEL", LOG_LEVELS, "INFO", upper=True),
            log_format=env_choice(environ, "STEREONAV_LOG_FORMAT", LOG_FORMATS, "text"),
            instance=env_id(environ, "STEREONAV_INSTANCE",
                            robot_id if per_robot else default_instance(service)),
            start_node=env_int(environ, "STEREONAV_START_NODE", 0),
            start_pose=env_pose(environ, "STEREONAV_START_POSE"),
            state_dir=env_state_dir(environ),
            sim_state_path=Path(p) if (p := _get(environ, "STEREONAV_SIM_STATE")) else None,
            start_unknown=env_choice(environ, "STEREONAV_START_UNKNOWN", ("0", "1"), "0") == "1",
        )


def service_rng(settings: ServiceSettings, stream: str) -> np.random.Generator:
    """A generator seeded from (world seed, robot id, stream): reproducible across runs."""
    return np.random.default_rng(
        [settings.world_seed, zlib.crc32(settings.robot_id.encode()), zlib.crc32(stream.encode())]
    )

