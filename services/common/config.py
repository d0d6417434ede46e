"""Where every service's settings come from, and the one list of them.

A setting is a ``STEREONAV_*`` variable. A service takes each from, first to last:

1. its environment;
2. a secrets directory, ``STEREONAV_SECRETS_DIR`` (e.g. ``/run/secrets``): one file per
   setting, named as the variable (``STEREONAV_API_TOKEN``), holding its value: tokens and
   passwords kept out of the environment, where ``docker inspect`` shows them;
3. a TOML file, ``STEREONAV_CONFIG`` (``stereonav up --config FILE`` passes it on): keys are
   the variables' names without the prefix, in lower case (``http_port = 8080``); one file may
   serve every service (a key no service knows is refused, a key of another service's is
   left to it).

The pydantic-settings classes below, one per service, declare every setting with its default
and meaning, merge the three sources and check each value's type (`resolve`); the service's
own settings (`ServiceSettings`, `GatewaySettings`, `BusSettings`, `RouterSettings`,
`viz_settings`) then read the merged variables and check what they mean. ``stereonav settings
--markdown`` writes docs/configuration.md from these classes.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from pydantic import Field, SecretStr, ValidationError
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SecretsSettingsSource,
    SettingsConfigDict,
)

from shared.bus.session import ConfigError

PREFIX = "STEREONAV_"
CONFIG_ENV = "STEREONAV_CONFIG"
SECRETS_DIR_ENV = "STEREONAV_SECRETS_DIR"


def setting(description: str, default: str = "none") -> Any:
    """A setting: unset (None) means the service's default, ``default`` says what that is."""
    return Field(None, description=description, json_schema_extra={"default_doc": default})


class Settings(BaseSettings):
    """The sources of every service's settings (see the module doc)"""

    model_config = SettingsConfigDict(env_prefix=PREFIX, extra="ignore", case_sensitive=False)

    @classmethod
    def settings_customise_sources(
        cls, settings_cls: type[BaseSettings], init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource, dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        # `resolve` merges the three sources in their order and passes the values in, so that
        # a service given an environ mapping never reads os.environ
        return (init_settings,)


class ZenohFileSettingsSpec(Settings):
    """The bus's Zenoh config file and TLS (shared.bus.session, shared.bus.tls)"""

    zenoh_config: str | None = setting(
        "a Zenoh config file (JSON5): the base the other zenoh_* settings are applied over",
        "Zenoh's defaults")
    zenoh_tls_root_ca: str | None = setting(
        "CA certificate (PEM file) that the other end of a tls/ link is checked against")
    zenoh_tls_cert: str | None = setting(
        "this process's certificate (PEM file) for tls/ links (with zenoh_tls_key)")
    zenoh_tls_key: SecretStr | None = setting(
        "its private key: a PEM file's path, or the PEM itself (a secret)")
    zenoh_tls_mtls: Literal["on", "off"] | None = setting(
        "on: mutual TLS, a link or session without a certificate from the CA is refused", "off")


class BusSettingsSpec(ZenohFileSettingsSpec):
    """The bus session (shared.bus.session)"""

    zenoh_mode: Literal["peer", "client"] | None = setting(
        "peer, or client of a router", "peer")
    zenoh_connect: str | None = setting(
        "comma-separated endpoints to connect to, e.g. tcp/zenoh:7447")
    zenoh_listen: str | None = setting("comma-separated endpoints to listen on")
    zenoh_multicast: str | None = setting("on / off: multicast scouting", "off")
    zenoh_connect_timeout_s: float | None = setting(
        "how long a client waits for its router [s]", "10")
    zenoh_user: str | None = setting(
        "user name for a router that authenticates (with zenoh_password)")
    zenoh_password: SecretStr | None = setting("its password (a secret)")


class ServiceSettingsSpec(BusSettingsSpec):
    """The services of the method and the simulated robot (services.common.settings)"""

    robot_id: str | None = setting("the robot this service simulates or drives", "robot-1")
    map_path: str | None = setting("a map file for the planner", "the cached default map")
    world_seed: int | None = setting("seed of the generated world, >= 0", "0")
    profile: Literal["none", "paper", "double", "crowded"] | None = setting(
        "perturbation profile", "paper")
    base_noise: Literal["biased", "white"] | None = setting(
        "the simulated base's noise model", "biased")
    sensor: Literal["lines", "images"] | None = setting(
        "lines: the sensor gives perturbed line segments (DESIGN §3); images: stereo pairs, "
        "and the front end service makes the scene and models from them", "lines")
    clock: Literal["lockstep", "realtime"] | None = setting("simulated time", "lockstep")
    log_level: str | None = setting("DEBUG, INFO, WARNING, ERROR or CRITICAL", "INFO")
    log_format: Literal["text", "json"] | None = setting(
        "text, or json: one object a line with the service and instance ids", "text")
    instance: str | None = setting(
        "this process's instance id", "the robot id (base, sensor), else <hostname>-<pid>")
    start_node: int | None = setting("map node the simulated robot starts at, >= 0", "0")
    start_pose: str | None = setting("x,y,theta [m, m, rad]: a start pose instead")
    start_unknown: Literal["0", "1"] | None = setting(
        "1: the simulated base reports odometry in an arbitrary frame", "0")
    state_dir: str | None = setting(
        "directory of the state worth keeping (the controller's goal store)",
        "$XDG_STATE_HOME/stereonav, else ~/.local/state/stereonav")
    sim_state: str | None = setting(
        "a file where the simulated base keeps its robot's pose across restarts")


class PlannerSettingsSpec(ServiceSettingsSpec):
    """The planner"""

    cache_dir: str | None = setting("where built maps are cached",
                                    "$XDG_CACHE_HOME/stereonav, else ~/.cache/stereonav")


class VizSettingsSpec(ServiceSettingsSpec):
    """The Foxglove view and recorder (services.viz)"""

    foxglove_port: str | None = setting("WebSocket port, or off", "8765")
    foxglove_host: str | None = setting("address to listen on", "127.0.0.1")
    record_path: str | None = setting("MCAP file to record the bus into")
    record_ros2: str | None = setting(
        "1: also write the recording's ROS 2 twin, <name>.ros2.mcap", "0")


class Ros2SettingsSpec(ServiceSettingsSpec):
    """The ROS 2 bridge (services.ros2, `stereonav up --ros2`)"""

    ros_domain: str | None = setting("the ROS 2 domain id to join, 0..232",
                                     "$ROS_DOMAIN_ID, else 0")
    ros_camera: str | None = setting(
        "comma-separated robots whose stereo camera publishes sensor_msgs/Image and "
        "CameraInfo on ROS 2: the bridge republishes it as their StereoFrames")
    ros_left_image: str | None = setting("the left image topic ({ns}: the robot's ROS name)",
                                         "/{ns}/stereo/left/image_rect")
    ros_right_image: str | None = setting("the right image topic",
                                          "/{ns}/stereo/right/image_rect")
    ros_left_info: str | None = setting("the left camera_info topic",
                                        "/{ns}/stereo/left/camera_info")
    ros_right_info: str | None = setting("the right camera_info topic",
                                         "/{ns}/stereo/right/camera_info")


class FrontendSettingsSpec(ServiceSettingsSpec):
    """The stereo front end (services.frontend, sensor mode images)"""

    frame_source: Literal["simulated", "bus"] | None = setting(
        "simulated: the simulated sensor renders each capture; bus: the latest frame a camera "
        "published on the robot's stereo key (stereonav camera, the ROS 2 camera)", "simulated")
    calibration_files: str | None = setting(
        "comma-separated OpenCV calibration files (YAML/XML) to know frames by, besides the "
        "calibrations their cameras serve")


class GatewaySettingsSpec(BusSettingsSpec):
    """The REST gateway (services.gateway)"""

    http_host: str | None = setting("address to listen on", "127.0.0.1")
    http_port: int | None = setting("TCP port, 1-65535", "8000")
    log_level: str | None = setting("DEBUG, INFO, WARNING, ERROR or CRITICAL", "INFO")
    log_format: Literal["text", "json"] | None = setting(
        "text, or json: one object a line with the service and instance ids", "text")
    instance: str | None = setting("this gateway's instance id in its logs",
                                   "<hostname>-<pid>")
    bus_timeout_s: float | None = setting(
        "how long a request waits for the controller or planner [s]", "5")
    sse_heartbeat_s: float | None = setting(
        "a comment on an idle event stream every so often [s]", "15")
    expected_services: str | None = setting(
        "instances /api/v1/system waits for, e.g. recognition=3,base=2", "one of each")
    api_token: SecretStr | None = setting(
        "the operator's token (a secret)", "the one kept in the state directory")
    viewer_token: SecretStr | None = setting("a token that may only read (a secret)")
    state_dir: str | None = setting("where the gateway keeps its token",
                                    "$XDG_STATE_HOME/stereonav, else ~/.local/state/stereonav")


class RouterSettingsSpec(ZenohFileSettingsSpec):
    """The Zenoh router (services.router, `stereonav router`)"""

    zenoh_listen: str | None = setting("endpoint to listen on", "tcp/0.0.0.0:7447")
    zenoh_connect: str | None = setting("comma-separated routers to link to")
    zenoh_users_file: str | None = setting("user/password file: authenticate every session")
    zenoh_tls_listen: str | None = setting(
        "a second endpoint, tls/, for other hosts' routers (the link between hosts)")
    instance: str | None = setting("this router's instance id", "<hostname>-<pid>")
    log_level: str | None = setting("DEBUG, INFO, WARNING, ERROR or CRITICAL", "INFO")
    log_format: Literal["text", "json"] | None = setting("text or json", "text")


#: each service's settings class, by the name it runs under
SERVICES: dict[str, type[Settings]] = {
    "router": RouterSettingsSpec, "planner": PlannerSettingsSpec,
    "sensor": ServiceSettingsSpec, "base": ServiceSettingsSpec,
    "recognition": ServiceSettingsSpec, "controller": ServiceSettingsSpec,
    "viz": VizSettingsSpec, "gateway": GatewaySettingsSpec, "ros2": Ros2SettingsSpec,
    "frontend": FrontendSettingsSpec,
}
_KNOWN = frozenset(name for cls in SERVICES.values() for name in cls.model_fields)


def _read_config(path: str) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"{CONFIG_ENV}={path!r}: cannot be read: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{CONFIG_ENV}={path!r}: not TOML: {e}") from None
    unknown = sorted(k for k in data if k.lower() not in _KNOWN)
    if unknown:
        raise ConfigError(f"{CONFIG_ENV}={path!r}: unknown settings {', '.join(unknown)}")
    return {k.lower(): v for k, v in data.items()}


def resolve_process_environ(service: str) -> dict[str, str]:
    """`resolve` of this process's environment, written back into it: what the file and the
    secrets gave also reaches code that reads os.environ itself (the map cache)."""
    merged = resolve(service, os.environ)
    os.environ.update(merged)
    return merged


def resolve(service: str, environ: Mapping[str, str]) -> dict[str, str]:
    """``environ`` with the settings of ``service`` that the secrets directory and the config
    file give (where the environment gives none) added as ``STEREONAV_*`` variables; each
    value's type checked. Raises ConfigError naming the setting."""
    cls = SERVICES.get(service, ServiceSettingsSpec)  # a service of another's making: common
    config = environ.get(CONFIG_ENV, "").strip()
    secrets = environ.get(SECRETS_DIR_ENV, "").strip()
    if secrets and not Path(secrets).is_dir():
        raise ConfigError(f"{SECRETS_DIR_ENV}={secrets!r}: not a directory")
    values = {k: v for k, v in (_read_config(config) if config else {}).items()
              if k in cls.model_fields}
    if secrets:  # over the file: one file per setting, named as the variable
        found = SecretsSettingsSource(cls, secrets_dir=secrets)()
        values.update({k: v.strip() if isinstance(v, str) else v for k, v in found.items()})
    for name in cls.model_fields:  # the environment over both; an empty value is unset
        raw = environ.get(PREFIX + name.upper(), "").strip()
        if raw:
            values[name] = raw
    try:
        settings = cls(**values)
    except ValidationError as e:
        problems = "; ".join(f"{PREFIX}{'.'.join(map(str, err['loc'])).upper()}: {err['msg']}"
                             for err in e.errors())
        raise ConfigError(problems) from None
    merged = dict(environ)
    for name in settings.model_fields_set:
        value = getattr(settings, name)
        if value is not None and not environ.get(PREFIX + name.upper(), "").strip():
            text = value.get_secret_value() if isinstance(value, SecretStr) else value
            merged[PREFIX + name.upper()] = str(text)
    return merged


#: the page's sections: each class with the settings it adds to its base, and who reads them
_SECTIONS: tuple[tuple[type[Settings], str], ...] = (
    (ZenohFileSettingsSpec, "every service and the router"),
    (BusSettingsSpec, "every service but the router"),
    (ServiceSettingsSpec,
     "planner, sensor, base, recognition, controller, viz, ros2, frontend"),
    (PlannerSettingsSpec, "planner"),
    (FrontendSettingsSpec, "frontend"),
    (VizSettingsSpec, "viz"),
    (Ros2SettingsSpec, "ros2"),
    (GatewaySettingsSpec, "gateway"),
    (RouterSettingsSpec, "router"),
)


def markdown() -> str:
    """docs/configuration.md: every setting of every service, from the classes above."""
    out = ["# Configuration", "",
           "<!-- generated by `stereonav settings --markdown`; do not edit by hand -->", "",
           "Every setting is a `STEREONAV_*` variable. A service takes each from its "
           "environment, else from a secrets directory (`STEREONAV_SECRETS_DIR`: one file per "
           "setting, named as the variable, holding its value), else from a TOML file "
           "(`STEREONAV_CONFIG`, or `stereonav up --config FILE`: keys are the names below "
           "without the prefix, in lower case, e.g. `http_port = 8080`), else the default. "
           "One file may serve every service: a key no service knows is refused.", ""]
    for cls, readers in _SECTIONS:
        base = cls.__mro__[1]
        inherited = getattr(base, "model_fields", {}) if base is not Settings else {}
        out += [f"## {(cls.__doc__ or '').strip()}", "", f"Read by: {readers}.", "",
                "| variable | type | default | meaning |", "|---|---|---|---|"]
        for name, field in cls.model_fields.items():
            if name in inherited:
                continue
            extra = field.json_schema_extra if isinstance(field.json_schema_extra, dict) else {}
            default = str(extra.get("default_doc", "none"))
            shown = default if default == "none" else f"`{default}`"
            out.append(f"| `{PREFIX}{name.upper()}` | {_type_name(field.annotation)} | {shown} "
                       f"| {field.description or ''} |")
        out.append("")
    return "\n".join(out)


_TYPE_NAMES: dict[Any, str] = {str: "text", int: "integer", float: "number",
                               SecretStr: "secret"}


def _type_name(annotation: Any) -> str:
    inner = next((a for a in get_args(annotation) if a is not type(None)), annotation)
    if get_origin(inner) is Literal:
        return " / ".join(f"`{v}`" for v in get_args(inner))
    return _TYPE_NAMES.get(inner, str(inner))
