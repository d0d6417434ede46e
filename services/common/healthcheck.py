"""``python -m services.common.healthcheck <service>``: is this instance of ``<service>`` ready?

A container probe must check its own instance: with ``--scale recognition=3`` a probe that
accepted any worker's token would call a dead worker healthy while the others live. The
instance probed is, in order:

- ``--instance ID``;
- ``STEREONAV_INSTANCE`` (the same variable the service reads);
- a base or a sensor: the robot id (``STEREONAV_ROBOT_ID``, default ``robot-1``), as the
  service names itself;
- else the instances whose default id ``<hostname>-<pid>`` names this host: in a container the
  hostname is the container's, so that is the service of this container (the probe's own pid
  differs from the service's, hence a prefix).

Exit 0 when its liveliness token ``keys.service_alive`` shows up within ``--timeout-s``
(default 3 s), 1 when it does not or the bus cannot be reached, 2 for bad arguments or
settings. docker-compose.yml probes every bus service with it; the bus settings come from the
same ``STEREONAV_ZENOH_*`` variables as the service's.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import threading
from collections.abc import Mapping, Sequence

from services.common.entry import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK
from services.common.settings import env_id, instance_host
from shared.bus import keys
from shared.bus.session import BusSettings, BusUnavailableError, ConfigError, open_session

#: a default instance id keeps at most this much of the hostname (63 - a 7-digit pid - "-")
_HOST_KEPT = 55


def service_visible(settings: BusSettings, key_expr: str, timeout_s: float) -> bool:
    """Whether a token matching ``key_expr`` is (or becomes) visible within ``timeout_s``."""
    settings = dataclasses.replace(
        settings, connect_timeout_s=min(settings.connect_timeout_s, timeout_s)
    )
    seen = threading.Event()
    with open_session(settings) as session:
        sub = session.liveliness().declare_subscriber(
            key_expr, lambda sample: seen.set(), history=True
        )
        try:
            return seen.wait(timeout_s)
        finally:
            sub.undeclare()


def own_instance_key(service: str, environ: Mapping[str, str], instance: str | None) -> str:
    """The key expression of the instance this probe checks (see the module doc)."""
    if instance is None and environ.get("STEREONAV_INSTANCE", "").strip():
        instance = env_id(environ, "STEREONAV_INSTANCE", "")
    if instance is None and service in ("base", "sensor", "frontend"):
        instance = env_id(environ, "STEREONAV_ROBOT_ID", "robot-1")
    if instance is not None:
        return keys.service_alive(service, instance)
    host = instance_host(service)
    prefix = f"{host}-" if len(host) <= _HOST_KEPT else host[:_HOST_KEPT]
    return keys.service_alive_prefixed(service, prefix)


def main(argv: Sequence[str] | None = None, environ: Mapping[str, str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.common.healthcheck",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("service", help="service name, e.g. planner, base, recognition")
    parser.add_argument("--instance", help="the instance id to probe (default: see above)")
    parser.add_argument("--timeout-s", type=float, default=3.0)
    args = parser.parse_args(argv)
    env = os.environ if environ is None else environ
    try:
        keys.validate_id(args.service, "service name")
        key_expr = own_instance_key(args.service, env, args.instance)
        settings = BusSettings.from_env(env)
    except (ConfigError, keys.InvalidIdError) as e:
        print(f"healthcheck: {e}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        ok = service_visible(settings, key_expr, args.timeout_s)
    except BusUnavailableError as e:
        print(f"healthcheck: {e}", file=sys.stderr)
        return EXIT_FAILURE
    if not ok:
        print(f"healthcheck: {key_expr} not ready on the bus within {args.timeout_s} s",
              file=sys.stderr)
    return EXIT_OK if ok else EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
