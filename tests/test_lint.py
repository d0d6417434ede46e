"""`make lint` as part of the quick suite: ruff and mypy, as the Makefile and pyproject.toml
configure them, each failing the test with its own report.

They run from the interpreter running the tests (the project's .venv under `make test`), in the
project root so that pyproject.toml's [tool.ruff] and [tool.mypy] apply. mypy over its files
(shared/ and services/) takes ~12 s from a cold cache on this project (2 busy cores), under a
second warm.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUFF_PATHS = ("shared", "services", "tests")  # as `make lint`


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=240)


def test_ruff_reports_nothing():
    out = _run("ruff", "check", "--no-fix", *RUFF_PATHS)
    assert out.returncode == 0, f"ruff check {' '.join(RUFF_PATHS)}:\n{out.stdout}{out.stderr}"


def test_mypy_reports_nothing():
    out = _run("mypy")  # its files and options from pyproject.toml
    assert out.returncode == 0, f"mypy:\n{out.stdout}{out.stderr}"
    # a configuration that checked no file would pass too
    checked = re.search(r"no issues found in (\d+) source files", out.stdout)
    assert checked is not None and int(checked.group(1)) > 0, out.stdout
