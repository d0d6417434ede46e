"""`stereonav map build/info/show` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run_cli(*args, check=True):
    out = subprocess.run([sys.executable, "-m", "services.cli", *args], capture_output=True,
                         text=True, timeout=240)
    if check:
        assert out.returncode == 0, out.stderr
    return out


@pytest.fixture(scope="module")
def built_map(tmp_path_factory):
    path = tmp_path_factory.mktemp("map") / "default.snmap"
    run_cli("map", "build", "--world-seed", "0", "--out", str(path))
    return path


def test_map_info_json(built_map):
    info = json.loads(run_cli("map", "info", str(built_map), "--json").stdout)
    assert info["nodes"] == 72 and info["models_per_node"] == 12
    assert info["segments"] >= 7000 and len(info["bounds_m"]) == 3
    assert info["edges"] >= 71


def test_map_show_png(built_map, tmp_path):
    png = tmp_path / "map.png"
    run_cli("map", "show", str(built_map), "--png", str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_corrupt_map_is_a_clear_error_not_a_traceback(built_map, tmp_path):
    bad = tmp_path / "bad.snmap"
    bad.write_bytes(built_map.read_bytes()[:5000])
    out = run_cli("map", "info", str(bad), check=False)
    assert out.returncode == 2
    assert "not a stereonav map file" in out.stderr and "Traceback" not in out.stderr
