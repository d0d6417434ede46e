"""`stereonav up`: the whole system on this machine, every service a supervised child process.

The launcher starts the Zenoh router and every service as child processes, exactly as docker
compose would start its containers: the router (``python -m services.router``) first, then
planner, one sensor and one base per robot, `workers` recognition workers, the controller and
the gateway. A :class:`~services.cli.supervisor.Supervisor` restarts any child that exits, the
router included: every service's session is a Zenoh client of it, and a client whose router
went away keeps retrying its endpoint and, once connected again, declares its subscribers,
queryables and liveliness tokens anew by itself (tests/system/test_system.py kills the router
mid-mission). It waits until the gateway's /ready answers 200, and on SIGTERM or Ctrl-C stops
every child (SIGTERM, then SIGKILL after a grace period; the router last, so the services can
still leave the bus cleanly). Children also stop by themselves if the launcher dies, SIGKILL
included (each watches it, named in STEREONAV_PARENT_PID: :mod:`services.common.parent`), so no
process is left behind.

The gateway's operator token is STEREONAV_API_TOKEN if set, else the one kept in the state
folder (made there at first start): `api_token` holds it, for the demo and for printing.

Across hosts (a fleet): with ``zenoh_connect`` the services join an existing router (``stereonav
router``) instead of an embedded one, and ``workers_only`` starts recognition workers alone
(``stereonav workers``), ready once their tokens are on the bus; neither starts a router. With
``secure_bus`` the embedded router authenticates every session against a users file written for
this run and applies the per-role access control of ``shared.bus.acl``; each child gets its
role's user and a password generated for this run, the launcher's own session the observer's.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import httpx
import zenoh

from services.cli.supervisor import ChildSpec, Supervisor, terminate
from services.common.parent import PARENT_PID_ENV
from services.common.settings import SERVICE_PROCESS_ENV
from services.gateway.auth import ApiTokens, operator_token
from shared.bus import acl, keys
from shared.bus.session import BusSettings, BusUnavailableError, open_session, tls_from_env
from shared.bus.tls import ENV_PREFIX as TLS_ENV_PREFIX

log = logging.getLogger(__name__)

ROUTER = "router"  #: the embedded router's child

#: the launcher's own settings that its children do not inherit: what names one process (the
#: launcher sets it per child), the tokens (the gateway alone gets them, explicitly)
_NOT_INHERITED = frozenset({"STEREONAV_INSTANCE", "STEREONAV_ROBOT_ID", "STEREONAV_START_NODE",
                            "STEREONAV_START_POSE", "STEREONAV_SIM_STATE",
                            "STEREONAV_START_UNKNOWN", PARENT_PID_ENV,
                            "STEREONAV_API_TOKEN", "STEREONAV_VIEWER_TOKEN"})


def inherited(name: str) -> bool:
    """Whether a variable of the launcher's environment reaches its service children: every
    STEREONAV_* setting (STEREONAV_BUS_TIMEOUT_S, STEREONAV_SSE_HEARTBEAT_S, ...) but those
    that name one process and the bus wiring (STEREONAV_ZENOH_*: the children join the
    launcher's bus), which the launcher sets itself. The bus's TLS settings do reach them: a
    system that joins a router on a `tls/` endpoint (`--zenoh-connect`) needs them in every
    session (a router's own second listener, STEREONAV_ZENOH_TLS_LISTEN, excepted)."""
    if name.startswith(TLS_ENV_PREFIX):
        return name != TLS_ENV_PREFIX + "LISTEN"
    return name not in _NOT_INHERITED and not name.startswith("STEREONAV_ZENOH_")


class LaunchError(RuntimeError):
    """The system did not come up: a child kept failing or /ready never answered."""


@dataclass
class SystemConfig:
    workers: int = 2
    robots: int = 1
    clock: str = "lockstep"
    port: int = 8000
    zenoh_listen: str = "tcp/127.0.0.1:7447"
    #: an existing router to join instead of embedding one (``stereonav router``)
    zenoh_connect: str | None = None
    #: recognition workers only (``stereonav workers``): no router, planner, robots, gateway
    workers_only: bool = False
    #: the embedded router with user/password authentication and the per-role ACL
    secure_bus: bool = False
    map_path: str | None = None
    world_seed: int = 0
    profile: str = "paper"
    base_noise: str = "biased"  #: the simulated bases' noise model
    #: lines: the sensors give line segments; images: stereo pairs, and one front end per
    #: robot makes the scenes (issue #24)
    sensor: str = "lines"
    log_dir: Path | None = None
    log_level: str = "INFO"
    #: the children's log lines: text, or json (one object a line, with service and instance)
    log_format: str = "text"
    #: start node of each robot (default: spread along the map)
    start_nodes: list[int] | None = None
    #: the state worth keeping (the controller's goals, the operator token); None:
    #: $STEREONAV_STATE_DIR of this process, else the user's state directory
    state_dir: Path | None = None
    #: the controller moves a corrupt goal store aside instead of refusing to start
    reset_state: bool = False
    #: the viz service's Foxglove WebSocket port (None: no live view)
    foxglove_port: int | None = None
    #: record the bus into this MCAP file (None: no recording)
    record_path: str | None = None
    #: and its ROS 2 twin beside it (issue #28)
    record_ros2: bool = False
    #: the bases start with STEREONAV_START_UNKNOWN=1: odometry in an arbitrary frame, and
    #: the controller relocalises each robot before its first goal
    start_unknown: bool = False
    #: the ros2 bridge (issue #28): the robots as ROS 2 topics in this ROS domain (None: none)
    ros_domain: int | None = None
    #: robots whose camera is a ROS 2 stereo camera the bridge brings (sensor mode images)
    ros_camera: tuple[str, ...] = ()
    extra_env: dict[str, str] = field(default_factory=dict)

    def resolved_state_dir(self) -> Path:
        from services.common import env_state_dir

        return Path(self.state_dir) if self.state_dir is not None else env_state_dir(os.environ)

    def robot_ids(self) -> list[str]:
        return [f"robot-{k + 1}" for k in range(self.robots)]

    @property
    def bus_endpoint(self) -> str:
        """The router every child connects to."""
        return self.zenoh_connect or self.zenoh_listen


@dataclass
class Child:
    name: str
    args: list[str]
    env: dict[str, str]
    proc: subprocess.Popen | None = None  #: its current process
    log_path: Path | None = None
    supervised: bool = False  #: restarted when it exits (see start)
    stop_last: bool = False  #: stopped after the others (the router they talk through)


class LocalSystem:
    """Router + services as supervised processes. Use as a context manager; `stop()` is
    idempotent."""

    def __init__(self, config: SystemConfig, n_nodes: int) -> None:
        if config.workers < 0 or config.robots < 1:
            raise ValueError("need at least one robot and no negative count of workers")
        if config.workers_only and (config.workers < 1 or not config.zenoh_connect):
            raise ValueError("workers only: need at least one worker and a router to connect to")
        if config.secure_bus and config.zenoh_connect:
            raise ValueError("a secure bus is the embedded router's: not with --zenoh-connect")
        self.config = config
        self.n_nodes = n_nodes
        #: role -> password, when the bus is secure
        self.credentials: dict[str, str] = acl.generate_credentials() if config.secure_bus else {}
        self.log_dir = config.log_dir or Path(os.environ.get("TMPDIR", "/tmp")) / (
            f"stereonav-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}")
        # workers alone serve no REST API: no token to make
        self.api_token, self.token_path = (("", None) if config.workers_only
                                           else self._operator_token())
        self.children: list[Child] = []
        self.supervisor: Supervisor | None = None
        self._loop: threading.Thread | None = None
        self._stop_loop = threading.Event()
        self.grace_s = 5.0  #: how long stop() waits for a child after SIGTERM

    def _operator_token(self) -> tuple[str, Path | None]:
        """STEREONAV_API_TOKEN (checked here, so a bad one stops `up` before anything starts),
        else the state folder's token."""
        viewer = os.environ.get("STEREONAV_VIEWER_TOKEN", "").strip() or None
        configured = os.environ.get("STEREONAV_API_TOKEN", "").strip()
        if configured:
            return ApiTokens(configured, viewer).operator, None
        token, path = operator_token({"STEREONAV_STATE_DIR": str(self.config.resolved_state_dir())})
        ApiTokens(token, viewer)
        return token, path

    # -- the pieces ------------------------------------------------------------------------

    @property
    def gateway_url(self) -> str:
        return f"http://127.0.0.1:{self.config.port}"

    def auth_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.api_token}"}

    def bus_settings(self, connect_timeout_s: float | None = None) -> BusSettings:
        """Settings of a client session of this system's router (on a secure bus, as the
        observer role: it may watch the services' tokens, nothing else); `connect_timeout_s`
        overrides BusSettings' own wait for the router."""
        settings = BusSettings(mode="client", connect=(self.config.bus_endpoint,),
                               tls=tls_from_env(os.environ))
        if "observer" in self.credentials:
            settings = replace(settings, user="observer", password=self.credentials["observer"])
        if connect_timeout_s is not None:
            settings = replace(settings, connect_timeout_s=connect_timeout_s)
        return settings

    def _env(self, role: str, **extra: str) -> dict[str, str]:
        c = self.config
        env = {k: v for k, v in os.environ.items() if inherited(k)}
        if role in self.credentials:
            env.update(STEREONAV_ZENOH_USER=role, STEREONAV_ZENOH_PASSWORD=self.credentials[role])
        env.update({
            "STEREONAV_ZENOH_MODE": "client",
            "STEREONAV_ZENOH_CONNECT": c.bus_endpoint,
            "STEREONAV_WORLD_SEED": str(c.world_seed),
            "STEREONAV_PROFILE": c.profile,
            "STEREONAV_BASE_NOISE": c.base_noise,
            "STEREONAV_SENSOR": c.sensor,
            "STEREONAV_CLOCK": c.clock,
            "STEREONAV_LOG_LEVEL": c.log_level,
            "STEREONAV_LOG_FORMAT": c.log_format,
            PARENT_PID_ENV: str(os.getpid()),  # the child stops when this process is gone
            "PYTHONUNBUFFERED": "1",
            **SERVICE_PROCESS_ENV,
        })
        if c.map_path:
            env["STEREONAV_MAP_PATH"] = str(c.map_path)
        env["STEREONAV_STATE_DIR"] = str(c.resolved_state_dir())
        env.update(c.extra_env)
        env.update(extra)
        return env

    def worker_ids(self) -> list[str]:
        """Worker instance ids: on a shared bus (workers only) unique to this host and launcher."""
        if not self.config.workers_only:
            return [f"worker-{k + 1}" for k in range(self.config.workers)]
        prefix = keys.validate_id(default_instance_prefix(), "worker id prefix")
        return [f"{prefix}-w{k + 1}" for k in range(self.config.workers)]

    def plan_children(self) -> list[Child]:
        c = self.config
        py = [sys.executable, "-m"]
        workers = [Child(f"recognition-{k + 1}", py + ["services.recognition"],
                         self._env("recognition", STEREONAV_INSTANCE=worker))
                   for k, worker in enumerate(self.worker_ids())]
        if c.workers_only:
            return workers
        kids = [] if c.zenoh_connect else [self.router_child()]
        if c.foxglove_port is not None or c.record_path:
            kids.append(self.viz_child(c.foxglove_port, c.record_path))
        kids.append(Child("planner", py + ["services.planner"],
                          self._env("planner", STEREONAV_INSTANCE="planner")))
        starts = c.start_nodes or [k * self.n_nodes // c.robots for k in range(c.robots)]
        for rid, start in zip(c.robot_ids(), starts, strict=False):
            kids.append(Child(f"base-{rid}", py + ["services.base"],
                              self._env("base", STEREONAV_ROBOT_ID=rid,
                                        STEREONAV_START_NODE=str(start), STEREONAV_INSTANCE=rid,
                                        # a restarted base resumes its robot (this run only)
                                        STEREONAV_SIM_STATE=str(self.log_dir / f"sim-{rid}.json"),
                                        **({"STEREONAV_START_UNKNOWN": "1"}
                                           if c.start_unknown else {}))))
            kids.append(Child(f"sensor-{rid}", py + ["services.sensor"],
                              self._env("sensor", STEREONAV_ROBOT_ID=rid, STEREONAV_INSTANCE=rid)))
            if c.sensor == "images":
                kids.append(Child(f"frontend-{rid}", py + ["services.frontend"],
                                  self._env("frontend", STEREONAV_ROBOT_ID=rid,
                                            STEREONAV_INSTANCE=rid,
                                            STEREONAV_FRAME_SOURCE="bus" if rid in
                                            c.ros_camera else "simulated")))
        kids += workers
        reset = ["--reset-state"] if c.reset_state else []
        kids.append(Child("controller", py + ["services.controller", *reset],
                          self._env("controller", STEREONAV_INSTANCE="controller")))
        viewer = os.environ.get("STEREONAV_VIEWER_TOKEN", "").strip()
        gateway_env = self._env(
            "gateway", STEREONAV_HTTP_PORT=str(c.port), STEREONAV_INSTANCE="gateway",
            STEREONAV_API_TOKEN=self.api_token,
            # workers=0: they all run on other hosts (a fleet); at least one must be there
            STEREONAV_EXPECTED_SERVICES=(f"recognition={max(c.workers, 1)},base={c.robots},"
                                         f"sensor={c.robots}"
                                         + (f",frontend={c.robots}" if c.sensor == "images"
                                            else "")),
            **({"STEREONAV_VIEWER_TOKEN": viewer} if viewer else {}))
        kids.append(Child("gateway", py + ["services.gateway"], gateway_env))
        if c.ros_domain is not None:
            kids.append(self.service_child("ros2", "services.ros2", STEREONAV_INSTANCE="ros2",
                                           STEREONAV_ROS_DOMAIN=str(c.ros_domain),
                                           STEREONAV_ROS_CAMERA=",".join(c.ros_camera)))
        return kids

    def router_child(self) -> Child:
        """The embedded router, ``python -m services.router`` on ``zenoh_listen``; on a secure
        bus with this run's users file (0600, in the log folder) and the per-role ACL."""
        c = self.config
        args = [sys.executable, "-m", "services.router", "--listen", c.zenoh_listen]
        if self.credentials:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            users = acl.write_users_file(self.log_dir / "zenoh-users", self.credentials)
            args += ["--users-file", str(users)]
        # not _env: its STEREONAV_ZENOH_CONNECT would make the router link to itself
        env = {k: v for k, v in os.environ.items() if not k.startswith("STEREONAV_")}
        env.update(STEREONAV_INSTANCE=ROUTER, STEREONAV_LOG_LEVEL=c.log_level,
                   STEREONAV_LOG_FORMAT=c.log_format, PYTHONUNBUFFERED="1")
        env[PARENT_PID_ENV] = str(os.getpid())
        return Child(ROUTER, args, env, stop_last=True)

    def service_child(self, name: str, module: str, **env: str) -> Child:
        """`python -m module` as child `name`, with this system's environment and `env`."""
        return Child(name, [sys.executable, "-m", module], self._env(module.rsplit(".", 1)[-1],
                                                                     **env))

    def viz_child(self, foxglove_port: int | None, record_path: str | None) -> Child:
        """The viz service: a Foxglove WebSocket server on `foxglove_port` and/or a recorder
        into `record_path`."""
        extra = {"STEREONAV_INSTANCE": "viz", "STEREONAV_FOXGLOVE_PORT":
                 "off" if foxglove_port is None else str(foxglove_port)}
        if record_path:
            extra["STEREONAV_RECORD_PATH"] = str(Path(record_path).resolve())
            if self.config.record_ros2:
                extra["STEREONAV_RECORD_ROS2"] = "1"
        return self.service_child("viz", "services.viz", **extra)

    def _popen(self, child: Child) -> subprocess.Popen:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        child.log_path = self.log_dir / f"{child.name}.log"
        with open(child.log_path, "ab") as out:  # appended to across restarts
            child.proc = subprocess.Popen(child.args, env=child.env, stdout=out,
                                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        return child.proc

    def spawn(self, child: Child) -> Child:
        """Start `child` once, unsupervised (replay and benchmarks add such children)."""
        self._popen(child)
        return child

    def _spec(self, child: Child) -> ChildSpec:
        """`child` as the supervisor restarts it (`child.proc` is its current process)."""
        child.supervised = True
        return ChildSpec(child.name, lambda: self._popen(child), tail=lambda: self.tail(child),
                         stop_last=child.stop_last)

    # -- lifecycle -------------------------------------------------------------------------

    def start(self, ready_timeout_s: float = 180.0) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.children = self.plan_children()
        self.supervisor = Supervisor([self._spec(c) for c in self.children],
                                     on_report=self._report)
        names = {c.name for c in self.children}
        if ROUTER in names:  # first: a service whose session finds no router exits
            self.supervisor.start_all(only=[ROUTER])
            self.wait_token(ROUTER, ready_timeout_s)
        if "viz" in names:  # recording from the first message
            self.supervisor.start_all(only=["viz"])
            self.wait_token("viz", ready_timeout_s)
        self.supervisor.start_all()
        self._stop_loop.clear()
        self._loop = threading.Thread(target=self.supervisor.run, args=(self._stop_loop,),
                                      name="supervisor", daemon=True)
        self._loop.start()
        if self.config.workers_only:
            self.wait_workers(ready_timeout_s)
        else:
            self.wait_ready(ready_timeout_s)

    @staticmethod
    def _report(name: str, message: str) -> None:
        print(f"stereonav: {message}", file=sys.stderr, flush=True)

    def start_router(self, timeout_s: float = 60.0) -> None:
        """The embedded router alone, unsupervised, once it serves (`stereonav replay`)."""
        self.children.append(self.spawn(self.router_child()))
        self.wait_token(ROUTER, timeout_s)

    def wait_workers(self, timeout_s: float) -> None:
        """Until every worker of this launcher has its liveliness token on the bus."""

        want = {keys.recognition_alive(w) for w in self.worker_ids()}
        deadline = time.monotonic() + timeout_s
        settings = self.bus_settings(connect_timeout_s=min(timeout_s, 30.0))
        seen: set[str] = set()

        def on_token(sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                seen.add(str(sample.key_expr))
            else:
                seen.discard(str(sample.key_expr))

        with open_session(settings) as session:
            sub = session.liveliness().declare_subscriber(keys.RECOGNITION_ALIVE_ALL, on_token,
                                                          history=True)
            try:
                while not want <= seen:
                    self.raise_if_dead("before it was ready")
                    if time.monotonic() > deadline:
                        raise LaunchError(f"workers not on the bus after {timeout_s:.0f} s: "
                                          f"missing {sorted(want - seen)}")
                    time.sleep(0.25)
            finally:
                sub.undeclare()

    def wait_token(self, service: str, timeout_s: float) -> None:
        """Wait until `service` declared its readiness token (LaunchError if it died); the
        router's own token says it serves, so a session to it may have to wait for it."""
        deadline = time.monotonic() + timeout_s
        session = None
        try:
            while time.monotonic() < deadline:
                self.raise_if_dead(f"before {service} was ready")
                if self.supervisor is not None and self._loop is None:
                    self.supervisor.poll()  # the loop thread is not running yet
                if session is None:
                    try:
                        session = open_session(self.bus_settings(connect_timeout_s=0.5))
                    except BusUnavailableError:
                        time.sleep(0.1)  # the router is not listening yet
                        continue
                replies = session.liveliness().get(keys.service_alive_all(service),
                                                   timeout=0.5)
                if any(r.ok is not None for r in replies):
                    return
                time.sleep(0.1)
        finally:
            if session is not None:
                session.close()
        raise LaunchError(f"{service} not ready after {timeout_s:.0f} s")

    def _spawned(self) -> list[tuple[Child, subprocess.Popen]]:
        """The unsupervised children `spawn` started, each with its process."""
        return [(c, c.proc) for c in self.children if not c.supervised and c.proc is not None]

    def _exited(self) -> list[tuple[Child, subprocess.Popen]]:
        """`dead_children`, each with the process that exited."""
        return [(c, proc) for c, proc in self._spawned() if proc.poll() is not None]

    def dead_children(self) -> list[Child]:
        """Unsupervised children that exited (a supervised one is restarted, never dead)."""
        return [c for c, _ in self._exited()]

    def raise_if_dead(self, when: str) -> None:
        """LaunchError naming the first unsupervised child that exited, or the first
        supervised one that keeps failing (and its log's tail), if any."""
        looping = self.supervisor.crash_looping() if self.supervisor is not None else []
        if looping:
            raise LaunchError(f"{looping[0]} keeps failing {when}:\n"
                              f"{self.tail(self.child(looping[0]))}")
        dead = self._exited()
        if dead:
            c, proc = dead[0]
            raise LaunchError(f"{c.name} exited with status {proc.returncode} {when}:\n"
                              f"{self.tail(c)}")

    def wait_ready(self, timeout_s: float) -> dict:
        deadline = time.monotonic() + timeout_s
        last: dict | str = "no answer"
        with httpx.Client(timeout=2.0) as http:
            while time.monotonic() < deadline:
                self.raise_if_dead("before the system was ready")
                try:
                    r = http.get(f"{self.gateway_url}/api/v1/system",
                                 headers=self.auth_headers())
                    if r.status_code == 200:
                        return r.json()
                    last = r.json()
                except (httpx.HTTPError, ValueError) as e:
                    last = str(e)
                self._stop_loop.wait(0.25)
        raise LaunchError(f"not ready after {timeout_s:.0f} s: {last}")

    def child(self, name: str) -> Child:
        return next(c for c in self.children if c.name == name)

    def tail(self, child: Child | str, lines: int = 15) -> str:
        if isinstance(child, str):
            child = self.child(child)
        try:
            text = (child.log_path.read_text(errors="replace").splitlines()
                    if child and child.log_path else [])
        except OSError:
            return ""
        return "\n".join(f"  | {line}" for line in text[-lines:])

    def pid(self, name: str) -> int | None:
        return self.supervisor.pid(name) if self.supervisor else None

    def kill(self, name: str, sig: int = signal.SIGKILL) -> int:
        """Signal the child `name` (the supervisor restarts it); returns the pid signalled."""
        pid = self.pid(name)
        if pid is None:
            raise LaunchError(f"{name} is not running")
        os.kill(pid, sig)
        return pid

    def restarts(self, name: str) -> int:
        return self.supervisor.children[name].restarts if self.supervisor else 0

    def stop(self, grace_s: float | None = None) -> dict[str, int | None]:
        """Stop supervising, SIGTERM every child, SIGKILL what is left after `grace_s`."""
        if grace_s is not None:
            self.grace_s = grace_s
        if self.supervisor is not None:
            self.supervisor.grace_s = self.grace_s
        self._stop_loop.set()
        if self._loop is not None:  # the loop stops the children it forked (see Supervisor.run)
            self._loop.join(timeout=self.grace_s + 10.0)
            self._loop = None
        codes = self.supervisor.stop(self.grace_s) if self.supervisor is not None else {}
        codes.update(self._stop_unsupervised())
        return codes

    def _stop_unsupervised(self) -> dict[str, int | None]:
        """SIGTERM, then SIGKILL after grace_s, the children `spawn` started."""
        own = self._spawned()
        for last in (False, True):  # the router after the services that talk through it
            terminate([(c.name, proc) for c, proc in own
                       if c.stop_last == last and proc.poll() is None], self.grace_s)
        return {c.name: proc.returncode for c, proc in own}

    def __enter__(self) -> LocalSystem:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def default_instance_prefix() -> str:
    """``<hostname>-<pid>`` of this launcher, key-safe (as a service's default instance)."""
    from services.common import default_instance

    return default_instance("launcher")


def prepare_map(config: SystemConfig, progress=None) -> tuple[str, int]:
    """The map the planner will serve: validated if given, else built once and cached."""
    from shared.sim.mapbuild import cached_map_path, load_or_build

    tmap = load_or_build(config.world_seed, config.profile, map_path=config.map_path,
                         base_noise=config.base_noise, progress=progress)
    path = config.map_path or str(cached_map_path(config.world_seed, config.profile,
                                                  config.base_noise))
    return path, len(tmap.nodes)


@contextlib.contextmanager
def install_stop_signals(stop: threading.Event):
    """SIGTERM and SIGINT set `stop` inside the block (the old handlers come back after)."""
    old = {s: signal.signal(s, lambda signum, frame: stop.set())
           for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def wait_for_signal(system: LocalSystem, extra: Mapping[str, str] | None = None) -> int:
    """Block until SIGTERM or SIGINT; children that die meanwhile are restarted by the
    supervisor, never a reason to stop. Returns the exit status (0)."""
    stop = threading.Event()

    def handler(signum, _frame):
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        while not stop.wait(0.5):
            pass
        return 0
    finally:
        for s, h in old.items():
            signal.signal(s, h)
