"""requirements.lock and pyproject.toml agree: every dependency the project declares (runtime,
the dev and tune extras and the build backend) is pinned in the lock at a version its range admits, and
the image's runtime lock holds the same versions. `make lock` mends a failure here."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
from packaging.markers import Marker, default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements.lock"
RUNTIME_LOCK = ROOT / "deploy" / "requirements-runtime.lock"
#: a pinned line as uv writes it: `name==version [; marker] \`
PIN = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>[^\s;\\]+)\s*(?:;(?P<marker>[^\\]+))?")


def pins(path: Path) -> dict[str, list[tuple[Version, str]]]:
    """name -> [(version, marker)] of every pin (a universal lock may pin a package twice,
    under exclusive markers: one numpy for Python 3.11, another for 3.12+)."""
    out: dict[str, list[tuple[Version, str]]] = {}
    for line in path.read_text().splitlines():
        m = PIN.match(line)
        if m:
            out.setdefault(canonicalize_name(m["name"]), []).append(
                (Version(m["version"]), (m["marker"] or "").strip()))
    return out


def hashed(path: Path) -> bool:
    """Every pin is followed by at least one --hash (pip's --require-hashes needs them all)."""
    text = path.read_text()
    blocks = re.split(r"\n(?=[A-Za-z0-9])", text)
    return all("--hash=sha256:" in b for b in blocks if PIN.match(b))


def declared() -> tuple[list[Requirement], list[Requirement]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    runtime = [Requirement(r) for r in project["project"]["dependencies"]]
    extras = project["project"]["optional-dependencies"]
    # make setup installs the dev and tune extras (the Makefile's lock target names them)
    dev = [Requirement(r) for name in ("dev", "tune") for r in extras[name]]
    build = [Requirement(r) for r in project["build-system"]["requires"]]
    return runtime, dev + build


def applies(marker: str, python: str) -> bool:
    if not marker:
        return True
    env = default_environment() | {"python_version": python, "python_full_version": python + ".0"}
    return Marker(marker).evaluate(env)


def assert_pinned_within_range(requirements: list[Requirement], locked: dict) -> None:
    for req in requirements:
        name = canonicalize_name(req.name)
        assert name in locked, f"{req} is declared in pyproject.toml but not in the lock: make lock"
        for python in ("3.11", "3.12", "3.13"):
            chosen = [v for v, marker in locked[name] if applies(marker, python)]
            assert chosen, f"{name}: no pin applies on Python {python}: make lock"
            assert all(req.specifier.contains(v, prereleases=True) for v in chosen), (
                f"{name}=={chosen[0]} in the lock is outside pyproject's {req}: make lock")


@pytest.mark.parametrize("path", [LOCK, RUNTIME_LOCK], ids=lambda p: p.name)
def test_every_pin_carries_its_hashes(path: Path) -> None:
    assert pins(path), f"{path} pins nothing"
    assert hashed(path), f"{path}: a pin without --hash (make lock writes them)"


def test_the_lock_pins_every_declared_dependency_within_its_range() -> None:
    runtime, dev_and_build = declared()
    assert_pinned_within_range(runtime + dev_and_build, pins(LOCK))


def test_the_runtime_lock_is_the_runtime_part_of_the_same_resolution() -> None:
    runtime, _ = declared()
    full, part = pins(LOCK), pins(RUNTIME_LOCK)
    assert_pinned_within_range(runtime, part)
    for name, versions in part.items():
        assert sorted(versions) == sorted(full.get(name, [])), (
            f"{name}: runtime lock {versions} vs full lock {full.get(name)}: make lock")
    # nothing but runtime needs: the dev tools stay out of the image
    for dev_only in ("mypy", "ruff", "pytest", "uv", "ray", "optuna"):
        assert dev_only not in part


def test_a_range_the_lock_does_not_meet_is_caught(tmp_path: Path) -> None:
    """The check itself: a pyproject range that excludes the locked version fails."""
    locked = pins(LOCK)
    numpy = max(v for v, _ in locked["numpy"])
    with pytest.raises(AssertionError, match="outside pyproject"):
        assert_pinned_within_range([Requirement(f"numpy>{numpy}")], locked)
    with pytest.raises(AssertionError, match="not in the lock"):
        assert_pinned_within_range([Requirement("no-such-dependency>=1")], locked)
