"""docker-compose.yml stays valid and keeps the shape the deployment relies on."""

from __future__ import annotations

import os
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("planner", "sensor", "base", "recognition", "controller", "gateway")


@pytest.fixture(scope="module")
def compose() -> dict:
    exe = shutil.which("docker-compose")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("docker-compose is not installed (.ci/run installs Debian's package)")
        pytest.skip("docker-compose not installed (apt-get install docker-compose)")
    out = subprocess.run([exe, "config"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return yaml.safe_load(out.stdout)


def test_every_service_runs_its_module_with_a_healthcheck(compose):
    services = compose["services"]
    # optional services sit behind a profile (`--profile viz`)
    assert set(SERVICES) | {"zenoh"} == {n for n, s in services.items() if not s.get("profiles")}
    for name in SERVICES:
        svc = services[name]
        assert svc["command"][:3] == ["python", "-m", f"services.{name}"]
        assert (ROOT / "services" / name / "__main__.py").exists()
        assert "healthcheck" in svc
        assert svc["depends_on"]["zenoh"]["condition"] == "service_healthy"
        assert svc["environment"]["STEREONAV_ZENOH_CONNECT"] == "tcp/zenoh:7447"


def test_every_container_restarts_and_has_a_healthcheck(compose):
    # what `stereonav up`'s supervisor gives locally, compose's restart policy gives here
    for name, svc in compose["services"].items():
        assert svc.get("restart") in ("unless-stopped", "always", "on-failure"), name
        assert svc.get("healthcheck", {}).get("test"), name


def test_router_is_pinned_to_the_python_binding(compose):
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    pin = next(d for d in pyproject["project"]["dependencies"] if d.startswith("eclipse-zenoh"))
    assert compose["services"]["zenoh"]["image"] == f"eclipse/zenoh:{pin.split('==')[1]}"
    assert (ROOT / "deploy" / "zenoh-router.json5").exists()


def test_recognition_scales_and_gateway_is_published(compose):
    rec = compose["services"]["recognition"]
    assert "container_name" not in rec and "ports" not in rec  # --scale recognition=N works
    ports = compose["services"]["gateway"]["ports"]
    # long syntax, or the short "[HOST:]PUBLISHED:TARGET[/tcp]" docker-compose 1.29 prints
    published = [(str(p.get("published", "")), int(p["target"])) if isinstance(p, dict)
                 else tuple(p.split("/")[0].split(":")[-2:]) for p in ports]
    assert [(pub, int(target)) for pub, target in published] == [("8000", 8000)], ports
    assert (ROOT / "deploy" / "Dockerfile").exists()


def test_the_viz_service_is_an_optional_profile(compose):
    viz = compose["services"]["viz"]
    assert viz["profiles"] == ["viz"]  # `docker compose up` alone leaves it out
    assert viz["command"] == ["python", "-m", "services.viz"]
    assert (ROOT / "services" / "viz" / "__main__.py").exists()
    assert viz["environment"]["STEREONAV_FOXGLOVE_HOST"] == "0.0.0.0"
    assert any(int(p["target"]) == 8765 for p in viz["ports"])
    assert viz["depends_on"]["zenoh"]["condition"] == "service_healthy"


def _config(*files: str, env: dict[str, str] | None = None) -> dict:
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.skip("docker-compose not installed (apt-get install docker-compose)")
    args = [exe]
    for f in files:
        args += ["-f", f]
    out = subprocess.run([*args, "config"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60, env={**os.environ, **(env or {})})
    assert out.returncode == 0, out.stderr
    return yaml.safe_load(out.stdout)


def test_the_ros2_bridge_is_an_optional_profile(compose):
    ros2 = compose["services"]["ros2"]
    assert ros2["profiles"] == ["ros2"]
    assert ros2["command"] == ["python", "-m", "services.ros2"]
    assert (ROOT / "services" / "ros2" / "__main__.py").exists()
    assert ros2["environment"]["STEREONAV_ROS_DOMAIN"] == "0"  # ROS_DOMAIN_ID unset


def test_sensor_mode_images_is_a_setting_and_the_front_end_a_profile(compose):
    frontend = compose["services"]["frontend"]
    assert frontend["profiles"] == ["images"]
    assert frontend["command"] == ["python", "-m", "services.frontend"]
    assert (frontend["environment"]["STEREONAV_ROBOT_ID"],
            frontend["environment"]["STEREONAV_FRAME_SOURCE"]) == ("robot-1", "simulated")
    assert compose["services"]["sensor"]["environment"]["STEREONAV_SENSOR"] == "lines"
    images = _config("docker-compose.yml", env={"STEREONAV_SENSOR": "images"})["services"]
    assert images["sensor"]["environment"]["STEREONAV_SENSOR"] == "images"


def test_offline_override_runs_the_router_from_the_project_image() -> None:
    zenoh = _config("docker-compose.yml", "deploy/compose.offline.yml")["services"]["zenoh"]
    assert zenoh["image"] == "stereonav:latest"
    assert zenoh["command"][:3] == ["python", "-m", "services.router"]
    assert (ROOT / "services" / "router" / "__main__.py").exists()


def test_fleet_layout_core_host_and_worker_hosts() -> None:
    core = _config("docker-compose.yml", "deploy/fleet/core.yml")["services"]
    assert core["zenoh"]["command"][:3] == ["python", "-m", "services.router"]
    # reachable by the worker hosts' routers on the TLS endpoint only, mutual TLS on
    assert [str(p).split(":")[-1].split("/")[0] if not isinstance(p, dict) else str(p["target"])
            for p in core["zenoh"]["ports"]] == ["7448"]
    cmd = core["zenoh"]["command"]
    assert cmd[cmd.index("--tls-listen") + 1] == "tls/0.0.0.0:7448"
    workers = _config("deploy/fleet/workers.yml",
                      env={"STEREONAV_CORE_ROUTER": "tls/core.example:7448"})["services"]
    assert set(workers) == {"zenoh", "recognition"}
    cmd = workers["zenoh"]["command"]
    assert cmd[cmd.index("--connect") + 1] == "tls/core.example:7448"
    for router in (core["zenoh"], workers["zenoh"]):
        assert router["environment"]["STEREONAV_ZENOH_TLS_MTLS"] == "on"
        mounted = {v["target"] if isinstance(v, dict) else v.split(":")[1]
                   for v in router["volumes"]}
        assert "/run/secrets/stereonav-tls" in mounted
        assert router["environment"]["STEREONAV_ZENOH_TLS_KEY"].startswith(
            "/run/secrets/stereonav-tls/")
    assert workers["recognition"]["environment"]["STEREONAV_ZENOH_CONNECT"] == "tcp/zenoh:7447"
    assert "container_name" not in workers["recognition"]
    # without the core router's address the worker file refuses to render
    exe = shutil.which("docker-compose")
    env = {k: v for k, v in os.environ.items() if k != "STEREONAV_CORE_ROUTER"}
    bad = subprocess.run([exe, "-f", "deploy/fleet/workers.yml", "config"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "STEREONAV_CORE_ROUTER" in bad.stderr


def test_secure_override_gives_every_service_its_role(tmp_path) -> None:
    from shared.bus import acl

    _, env_file = acl.write_credentials(tmp_path)
    env = dict(line.split("=", 1) for line in env_file.read_text().splitlines())
    services = _config("docker-compose.yml", "deploy/compose.secure.yml",
                       env={**env, "STEREONAV_SECRETS_DIR": str(tmp_path)})["services"]
    for name in SERVICES:
        e = services[name]["environment"]
        assert e["STEREONAV_ZENOH_USER"] == name and name in acl.ROLES
        assert e["STEREONAV_ZENOH_PASSWORD"] == env[f"STEREONAV_ZENOH_PASSWORD_{name.upper()}"]
    assert "--users-file" in services["zenoh"]["command"]
    assert services["frontend"]["environment"]["STEREONAV_ZENOH_USER"] == "frontend"
