"""The secure bus: user/password authentication and each role's access control (loopback only).

A router with ``shared.bus.acl``'s users and rules refuses sessions with wrong credentials, and
drops what a role may not send: a denied put never reaches a subscriber and a denied query or
queryable gets no answer, while the same message from the role that owns the key does. Every
check pairs the denied message with an allowed one sent after it on the same session, so the
allowed one arriving proves the denied one would have arrived by then.
"""

from __future__ import annotations

import inspect
import json
import stat
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest
import zenoh

from shared.bus import acl, keys
from shared.bus.session import (
    BusSettings,
    BusUnavailableError,
    ConfigError,
    Router,
    open_session,
    start_router,
)

ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 10.0
ROBOT = "robot-1"


@pytest.fixture(scope="module")
def credentials() -> dict[str, str]:
    return acl.generate_credentials()


@pytest.fixture(scope="module")
def router(tmp_path_factory, credentials) -> Iterator[Router]:
    users = acl.write_users_file(tmp_path_factory.mktemp("bus") / "users", credentials)
    with start_router(users_file=users, access_control=acl.access_control()) as r:
        yield r


@pytest.fixture
def sessions(router, credentials):
    """``open(role)``: a client session of the secure router as ``role``."""
    with ExitStack() as stack:

        def open_as(role: str) -> zenoh.Session:
            settings = router.client_settings(user=role, password=credentials[role])
            return stack.enter_context(open_session(settings))

        yield open_as
        _held.clear()


_held: list[object] = []  # tokens stay declared while referenced


def ready(announcer: zenoh.Session, role: str, watcher: zenoh.Session) -> None:
    """Declare ``role``'s readiness token on ``announcer`` and wait until ``watcher`` sees it:
    the announcer's earlier declarations have then reached the router."""
    seen = threading.Event()
    sub = watcher.liveliness().declare_subscriber(
        keys.service_alive(role, "t"), lambda s: seen.set(), history=True)
    _held.append(announcer.liveliness().declare_token(keys.service_alive(role, "t")))
    assert seen.wait(WAIT_S), f"{role}'s readiness token never reached the router"
    sub.undeclare()


def test_wrong_or_missing_credentials_are_refused(router, credentials) -> None:
    for user, password in [("base", "wrong"), ("nobody", "x"), ("", "")]:
        settings = router.client_settings(user=user, password=password, connect_timeout_s=1.0)
        with pytest.raises(BusUnavailableError):
            open_session(settings)
    with open_session(router.client_settings(user="base", password=credentials["base"])):
        pass


def test_only_a_base_publishes_odometry(sessions) -> None:
    gateway, base, controller = sessions("gateway"), sessions("base"), sessions("controller")
    odometry: list[bytes] = []
    status, real = threading.Event(), threading.Event()

    def on_odometry(sample: zenoh.Sample) -> None:
        odometry.append(sample.payload.to_bytes())
        real.set()

    with (
        gateway.declare_subscriber(keys.ROBOT_ODOM_ALL, on_odometry),
        gateway.declare_subscriber(keys.CONTROLLER_STATUS_ALL, lambda s: status.set()),
    ):
        ready(gateway, "gateway", base)
        ready(gateway, "gateway", controller)
        controller.put(keys.robot_odom(ROBOT), b"forged")
        controller.put(keys.controller_status("g1"), b"allowed after the forged one")
        assert status.wait(WAIT_S)  # the controller's own key goes through ...
        assert odometry == []       # ... and the odometry sent before it was dropped
        base.put(keys.robot_odom(ROBOT), b"real")
        assert real.wait(WAIT_S)
        assert odometry == [b"real"]


def _answer(session: zenoh.Session, key: str, payload: bytes):
    def on_query(query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, payload)

    return session.declare_queryable(key, on_query)


def _replies(session: zenoh.Session, key: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, timeout=2.0) if r.ok is not None]


def test_only_the_controller_sends_velocity_commands(sessions) -> None:
    base, controller, gateway = sessions("base"), sessions("controller"), sessions("gateway")
    with _answer(base, keys.robot_cmd(ROBOT), b"applied"):
        ready(base, "base", controller)
        assert _replies(gateway, keys.robot_cmd(ROBOT)) == []  # dropped, no error either
        assert _replies(controller, keys.robot_cmd(ROBOT)) == [b"applied"]


def test_only_workers_serve_jobs(sessions) -> None:
    controller, gateway, worker = sessions("controller"), sessions("gateway"), sessions(
        "recognition")
    job = keys.recognition_job("w1")
    with _answer(gateway, job, b"impostor"):
        ready(gateway, "gateway", controller)
        assert _replies(controller, job) == []  # the gateway's queryable was never declared
        with _answer(worker, job, b"scored"):
            ready(worker, "recognition", controller)
            assert _replies(controller, job) == [b"scored"]


def _key_samples() -> list[tuple[str, str]]:
    """Every key ``shared.bus.keys`` defines, as (name, a concrete key or key expression)."""
    out = []
    for name, obj in vars(keys).items():
        if isinstance(obj, str) and name.isupper() and obj.startswith(keys.ROOT + "/"):
            out.append((name, obj))
        elif (inspect.isfunction(obj) and obj.__module__ == keys.__name__
              and not name.startswith(("_", "validate", "parse", "worker_id", "robot_id"))):
            params = inspect.signature(obj).parameters.values()
            args = [3 if p.annotation in (int, "int") else "gateway" for p in params
                    if p.default is inspect.Parameter.empty]
            out.append((name, obj(*args)))
    return out


def test_sensor_mode_images_runs_on_the_secure_bus(sessions) -> None:
    """The front end serves the captures from the sensor's renders and a camera's frames;
    the gateway may look at its view; a base may neither render nor serve captures."""
    sensor, front, controller = sessions("sensor"), sessions("frontend"), sessions("controller")
    gateway, base = sessions("gateway"), sessions("base")
    frames: list[bytes] = []
    got = threading.Event()

    def on_frame(sample: zenoh.Sample) -> None:
        frames.append(sample.payload.to_bytes())
        got.set()

    with (
        _answer(sensor, keys.robot_stereo_render(ROBOT), b"a pair"),
        _answer(sensor, keys.camera_calibration("sim-nominal"), b"the rig"),
        _answer(base, keys.robot_stereo_render(ROBOT), b"forged pair"),
        _answer(front, keys.robot_capture(ROBOT), b"a scene"),
        _answer(front, keys.robot_stereo_view(ROBOT), b"a view"),
        front.declare_subscriber(keys.robot_stereo_frames(ROBOT), on_frame),
    ):
        ready(sensor, "sensor", front)
        ready(base, "base", front)
        ready(front, "frontend", controller)
        ready(front, "frontend", sensor)
        assert _replies(front, keys.robot_stereo_render(ROBOT)) == [b"a pair"]
        assert _replies(front, keys.camera_calibration("sim-nominal")) == [b"the rig"]
        assert _replies(controller, keys.robot_capture(ROBOT)) == [b"a scene"]
        assert _replies(gateway, keys.robot_stereo_view(ROBOT)) == [b"a view"]
        base.put(keys.robot_stereo_frames(ROBOT), b"forged frame")
        sensor.put(keys.robot_stereo_frames(ROBOT), b"a frame")  # stereonav camera's user
        assert got.wait(WAIT_S)
        assert frames == [b"a frame"]


def test_every_key_belongs_to_some_role() -> None:
    granted = [zenoh.KeyExpr(e) for role in acl.ROLES for g in [acl.grants(role)]
               for use in ("publishes", "serves", "tokens") for e in getattr(g, use)]
    samples = _key_samples()
    assert len(samples) >= 20, samples  # the introspection found the module's keys
    missing = [(name, key) for name, key in samples
               if not any(g.intersects(zenoh.KeyExpr(key)) for g in granted)]
    assert missing == [], f"keys no role may publish, serve or declare: {missing}"


def test_deploy_router_config_is_the_generated_one() -> None:
    out = subprocess.run([sys.executable, "-m", "shared.bus.acl"], capture_output=True,
                         text=True, check=True, cwd=ROOT)
    assert (ROOT / "deploy" / "zenoh-router-secure.json5").read_text() == out.stdout, (
        "regenerate it: python -m shared.bus.acl > deploy/zenoh-router-secure.json5")
    body = json.loads(out.stdout.split("\n", 1)[1])
    assert body["access_control"]["default_permission"] == "deny"
    assert zenoh.Config.from_json5(out.stdout.split("\n", 1)[1]) is not None


def test_users_file_is_private(tmp_path) -> None:
    path = acl.write_users_file(tmp_path / "users", {"base": "p1", "gateway": "p2"})
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert path.read_text() == "base:p1\ngateway:p2\n"


@pytest.mark.parametrize(("user", "password", "match"), [
    ("base", "", "both"), ("", "pw", "both"), ("a:b", "pw", "zenoh user"),
    ("base", "two\nlines", "one line"),
])
def test_bad_credentials_are_config_errors(user, password, match) -> None:
    with pytest.raises(ConfigError, match=match):
        BusSettings(user=user, password=password)


def test_credentials_come_from_the_environment_and_stay_out_of_repr() -> None:
    s = BusSettings.from_env({"STEREONAV_ZENOH_USER": "base",
                              "STEREONAV_ZENOH_PASSWORD": "s3cret"})
    assert (s.user, s.password) == ("base", "s3cret")
    assert "s3cret" not in repr(s)
    assert s.to_config().get_json("transport/auth/usrpwd/user") == '"base"'
