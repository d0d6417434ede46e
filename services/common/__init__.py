"""What every stereonav service shares: settings from the environment, the entry point, the
readiness token, and serving queries so that a bad payload never takes a service down.

``ServiceSettings.from_env(environ, service=name)`` reads (besides ``STEREONAV_ZENOH_*``, see
:mod:`shared.bus.session`):

  STEREONAV_ROBOT_ID     robot this service simulates or drives (default ``robot-1``)
  STEREONAV_MAP_PATH     a map file for the planner (default: the cached default map)
  STEREONAV_WORLD_SEED   seed of the generated world, int >= 0 (default 0)
  STEREONAV_PROFILE      perturbation profile: none | paper | double (default paper)
  STEREONAV_CLOCK        lockstep | realtime (default lockstep)
  STEREONAV_LOG_LEVEL    DEBUG | INFO | WARNING | ERROR | CRITICAL (default INFO)
  STEREONAV_LOG_FORMAT   text | json (default text; json: one object a line, with the service
                         and instance ids)
  STEREONAV_INSTANCE     this process's instance id (default: the robot id for a base or a
                         sensor, ``<hostname>-<pid>`` otherwise)
  STEREONAV_START_NODE   map node the simulated robot starts at, int >= 0 (default 0)
  STEREONAV_START_POSE   ``x,y,theta`` (m, m, rad): start pose overriding the start node
  STEREONAV_STATE_DIR    directory of the state worth keeping (the controller's goal store;
                         the gateway's token); default ``$XDG_STATE_HOME/stereonav``, else
                         ``~/.local/state/stereonav``. Settings built in code keep none.
  STEREONAV_SIM_STATE    a file where the simulated base keeps its robot's pose, odometry and
                         clock, so that a restarted base resumes them (`stereonav up` sets one
                         per robot in its run folder); unset: a restart begins at the start node

A service package's ``__main__.py`` is one line, ``main_entry("base", run)``; ``run(settings,
stop_event)`` opens its session with ``with open_session(settings.bus)`` and returns once
``stop_event`` is set. It never reads ``os.environ``.

Queries are served by :class:`QueryServer`: Zenoh's callback only queues the query, the
service's own thread decodes it (a bad payload is logged, counted and answered with an
``ErrorReply``), runs the handler and replies. One slow handler therefore never blocks the
session's other callbacks, and a handler may itself query other services. Each service's
metrics go on the bus through :mod:`services.common.telemetry`.
"""

from services.common.counters import MessageCounters
from services.common.entry import (
    EXIT_CONFIG,
    EXIT_FAILURE,
    RunFn,
    StartupError,
    configure_logging,
    declare_service_token,
    install_stop_handlers,
    main_entry,
)
from services.common.queries import (
    QueryHandler,
    QueryServer,
    ServiceError,
    StopFlag,
    accept_payload,
    decode_or_reject,
    reply_error,
    request,
    serving,
)
from services.common.settings import (
    CLOCKS,
    LOG_FORMATS,
    LOG_LEVELS,
    PROFILES,
    SERVICE_PROCESS_ENV,
    ServiceSettings,
    default_instance,
    default_state_dir,
    env_choice,
    env_id,
    env_int,
    env_pose,
    env_state_dir,
    service_rng,
)
from shared.bus.session import ConfigError

__all__ = [
    "CLOCKS",
    "EXIT_CONFIG",
    "EXIT_FAILURE",
    "LOG_FORMATS",
    "LOG_LEVELS",
    "PROFILES",
    "SERVICE_PROCESS_ENV",
    "ConfigError",
    "MessageCounters",
    "QueryHandler",
    "QueryServer",
    "RunFn",
    "ServiceError",
    "ServiceSettings",
    "StartupError",
    "StopFlag",
    "accept_payload",
    "configure_logging",
    "declare_service_token",
    "decode_or_reject",
    "default_instance",
    "default_state_dir",
    "env_choice",
    "env_id",
    "env_int",
    "env_pose",
    "env_state_dir",
    "install_stop_handlers",
    "main_entry",
    "reply_error",
    "request",
    "service_rng",
    "serving",
]
