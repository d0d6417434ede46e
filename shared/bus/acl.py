"""Who may use which key on the bus: the router's user/password roles and access control (#7).

On a secure bus every service authenticates to the router as the user named after its role
(``planner``, ``sensor``, ``base``, ``recognition``, ``controller``, ``gateway``), and the router
lets each role use only its own key expressions, all taken from :mod:`shared.bus.keys`:
only a base publishes odometry, compass and the true pose, only the controller sends velocity
commands, only a worker serves recognition jobs and so on. Everything else is denied: a denied
put or query is dropped by the router, not answered with an error (Zenoh's ACL filters
messages), so a subscriber simply never sees it.

In Zenoh's ``access_control`` terms, seen from the router: what a role *sends* is ``ingress``
on its session's face, what it *receives* is ``egress`` to it. ``access_control()`` builds one
rule per role and kind of use, one subject per role (matched on the user name), one policy
joining them, and denies what no rule allows. ``python -m shared.bus.acl`` prints a router
configuration with it (deploy/zenoh-router-secure.json5 is that output).
"""

from __future__ import annotations

import json
import secrets
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from shared.bus import keys

_PLACEHOLDER = "acl-any-id"


def every(key_fn: Callable[[str], str]) -> str:
    """The key expression matching ``key_fn(id)`` for every id (its id chunk made ``*``)."""
    key = key_fn(_PLACEHOLDER)
    return "/".join("*" if chunk == _PLACEHOLDER else chunk for chunk in key.split("/"))


@dataclass(frozen=True)
class Grants:
    """The key expressions a role may use, by kind of use."""

    publishes: tuple[str, ...] = ()
    """put (and delete) samples"""
    subscribes: tuple[str, ...] = ()
    """declare subscribers and receive the samples"""
    serves: tuple[str, ...] = ()
    """declare queryables, receive the queries, reply"""
    asks: tuple[str, ...] = ()
    """send queries and receive the replies"""
    tokens: tuple[str, ...] = ()
    """declare liveliness tokens"""
    watches: tuple[str, ...] = ()
    """subscribe to and query liveliness tokens"""


# (messages, flow) per kind of use: what the router lets through for a role's session
_MESSAGES: dict[str, list[tuple[list[str], str]]] = {
    "publishes": [(["put", "delete"], "ingress")],
    "subscribes": [(["declare_subscriber"], "ingress"), (["put", "delete"], "egress")],
    "serves": [(["declare_queryable", "reply"], "ingress"), (["query"], "egress")],
    "asks": [(["query"], "ingress"), (["reply"], "egress")],
    "tokens": [(["liveliness_token"], "ingress")],
    "watches": [
        (["declare_liveliness_subscriber", "liveliness_query"], "ingress"),
        (["liveliness_token", "reply"], "egress"),
    ],
}

_SERVICES_ALIVE = keys.service_alive_all()
_PLANNER_ALL = (keys.PLANNER_MAP, keys.PLANNER_NODES, keys.PLANNER_NODE_ALL,
                keys.PLANNER_MODEL_ALL, keys.PLANNER_PLAN, keys.PLANNER_FLOORPLAN,
                keys.PLANNER_MAPS)
#: what changes the planner's stored maps: the controller's alone (it checks for goals)
_PLANNER_STORE = (keys.PLANNER_MAP_STORE, keys.PLANNER_MAP_ACTIVATE)
_GOALS = (keys.CONTROLLER_GOAL_SUBMIT, keys.CONTROLLER_GOAL_CANCEL, keys.CONTROLLER_GOAL_PAUSE,
          keys.CONTROLLER_GOAL_RESUME, keys.CONTROLLER_GOAL_LIST, keys.CONTROLLER_GOAL_GET,
          keys.CONTROLLER_ROBOT_LOCALIZE, keys.CONTROLLER_ROBOT_LOCALISATIONS,
          keys.CONTROLLER_TEACH_START, keys.CONTROLLER_TEACH_GET, keys.CONTROLLER_TEACH_CANCEL,
          keys.CONTROLLER_MAP_ACTIVATE, keys.CONTROLLER_TRAFFIC)


def _own_token(role: str) -> tuple[str, ...]:
    return (keys.service_alive_all(role),)


def _own_metrics(role: str) -> str:
    """The MetricsReports of the role's instances (services.common.telemetry)."""
    return every(lambda instance: keys.service_metrics(role, instance))


ROLES: dict[str, Grants] = {
    "planner": Grants(publishes=(_own_metrics("planner"),),
                      serves=(*_PLANNER_ALL, *_PLANNER_STORE),
                      tokens=_own_token("planner")),
    "base": Grants(
        publishes=(every(keys.robot_odom), every(keys.robot_compass), every(keys.sim_truth),
                   _own_metrics("base")),
        serves=(every(keys.robot_cmd), every(keys.sim_truth), keys.SIM_CAPTURE_TRUTH),
        asks=(keys.PLANNER_NODE_ALL,),  # its start node
        tokens=_own_token("base"),
    ),
    "sensor": Grants(
        # a camera's stereo frames (stereonav camera runs as the sensor's user)
        publishes=(_own_metrics("sensor"), every(keys.robot_stereo_frames)),
        # sensor mode images: pairs rendered for the front end, and the rig they are taken
        # with (a camera serves its calibration)
        serves=(every(keys.robot_capture), every(keys.robot_stereo_render),
                every(keys.camera_calibration)),
        asks=(every(keys.sim_truth),),  # renders from the true pose
        tokens=_own_token("sensor"),
    ),
    "frontend": Grants(  # sensor mode images (issue #24): captures made from stereo frames
        publishes=(_own_metrics("frontend"),),
        subscribes=(every(keys.robot_stereo_frames),),
        serves=(every(keys.robot_capture), every(keys.robot_stereo_view)),
        asks=(every(keys.robot_stereo_render), every(keys.camera_calibration)),
        tokens=_own_token("frontend"),
    ),
    "recognition": Grants(
        publishes=(_own_metrics("recognition"),),
        serves=(every(keys.recognition_job),),
        asks=(keys.PLANNER_MODEL_ALL,),
        tokens=(keys.RECOGNITION_ALIVE_ALL, *_own_token("recognition")),
    ),
    "controller": Grants(
        publishes=(keys.CONTROLLER_STATUS_ALL, keys.CONTROLLER_STEP_ALL,
                   _own_metrics("controller")),
        # the odometry says when a base started in an unknown frame (relocalisation)
        subscribes=(keys.ROBOT_ODOM_ALL,),
        serves=_GOALS,
        asks=(*_PLANNER_ALL, *_PLANNER_STORE, every(keys.robot_capture), every(keys.robot_cmd),
              every(keys.sim_truth), keys.SIM_CAPTURE_TRUTH, every(keys.recognition_job)),
        tokens=_own_token("controller"),
        watches=(keys.RECOGNITION_ALIVE_ALL,),
    ),
    "gateway": Grants(
        # its own metrics key too, though it exports its counters itself (GET /metrics)
        publishes=(_own_metrics("gateway"),),
        # the console's camera: the step reports of the robot looked at, and its view
        subscribes=(keys.ROBOT_ODOM_ALL, keys.CONTROLLER_STATUS_ALL, keys.SERVICE_METRICS_ALL,
                    keys.CONTROLLER_STEP_ALL),
        asks=(*_GOALS, *_PLANNER_ALL, every(keys.robot_stereo_view)),
        tokens=_own_token("gateway"),
        watches=(keys.RECOGNITION_ALIVE_ALL,),
    ),
    # healthchecks and monitoring: sees which services are up, nothing else
    "observer": Grants(watches=(keys.RECOGNITION_ALIVE_ALL,)),
}
"""Every role's grants. Each role may also watch every service's readiness token (the
healthcheck of each container does, with that service's credentials)."""


def grants(role: str) -> Grants:
    """``ROLES[role]`` plus what every role may do (watch the services' readiness tokens)."""
    g = ROLES[role]
    return Grants(**{f.name: getattr(g, f.name) for f in fields(Grants)}
                  | {"watches": (*g.watches, _SERVICES_ALIVE)})


def access_control(roles: Iterable[str] | None = None) -> dict[str, Any]:
    """Zenoh's ``access_control`` section: default deny, each role allowed its grants."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for role in roles if roles is not None else ROLES:
        g = grants(role)
        ids = []
        for use, plan in _MESSAGES.items():
            key_exprs = list(dict.fromkeys(getattr(g, use)))
            if not key_exprs:
                continue
            for messages, flow in plan:
                rule_id = f"{role}-{use}-{flow}"
                rules.append({"id": rule_id, "permission": "allow", "flows": [flow],
                              "messages": messages, "key_exprs": key_exprs})
                ids.append(rule_id)
        subjects.append({"id": role, "usernames": [role]})
        policies.append({"id": role, "rules": ids, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def generate_credentials(roles: Iterable[str] | None = None) -> dict[str, str]:
    """A fresh random password per role."""
    return {role: secrets.token_urlsafe(24) for role in (roles if roles is not None else ROLES)}


def _write_private(path: Path, text: str) -> Path:
    """``text`` into ``path``, readable by its owner only (0600 before a byte is written)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.touch(mode=0o600)
    tmp.chmod(0o600)
    tmp.write_text(text)
    tmp.replace(path)
    return path


def write_users_file(path: Path, credentials: Mapping[str, str]) -> Path:
    """The router's ``user:password`` dictionary, readable by its owner only (mode 0600)."""
    return _write_private(path, "".join(f"{u}:{pw}\n" for u, pw in credentials.items()))


def write_credentials(folder: Path, uid: int | None = None) -> tuple[Path, Path]:
    """Fresh credentials for a deployment: ``zenoh-users`` (the router's) and ``zenoh.env``
    (``STEREONAV_ZENOH_PASSWORD_<ROLE>=...`` for ``docker-compose --env-file``), both 0600
    and, given ``uid``, owned by it (the image's service user reads the users file)."""
    import os

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    creds = generate_credentials()
    users = write_users_file(folder / "zenoh-users", creds)
    env = _write_private(folder / "zenoh.env", "".join(
        f"STEREONAV_ZENOH_PASSWORD_{role.upper()}={pw}\n" for role, pw in creds.items()))
    if uid is not None:
        os.chown(users, uid, -1)
    return users, env


def router_config(listen: str, users_file: str) -> dict[str, Any]:
    """A standalone router's whole configuration: authentication and access control on."""
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": users_file}}},
        "access_control": access_control(),
    }


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m shared.bus.acl", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen", default="tcp/0.0.0.0:7447")
    p.add_argument("--users-file", default="/run/secrets/zenoh-users")
    p.add_argument("--write-credentials", type=Path, metavar="DIR",
                   help="write fresh credentials (zenoh-users, zenoh.env) to DIR instead")
    p.add_argument("--owner-uid", type=int, default=None,
                   help="with --write-credentials: chown zenoh-users to this uid")
    args = p.parse_args(argv)
    if args.write_credentials:
        users, env = write_credentials(args.write_credentials, args.owner_uid)
        print(f"wrote {users} and {env}")
        return 0
    print("// Generated by `python -m shared.bus.acl` from shared/bus/acl.py: do not edit.")
    print(json.dumps(router_config(args.listen, args.users_file), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
