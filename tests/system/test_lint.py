"""`make lint` as part of the quick suite: ruff, mypy and import-linter's contracts, as the
Makefile and pyproject.toml configure them, each failing the test with its own report.

They run from the interpreter running the tests (the project's .venv under `make test`), in the
project root so that pyproject.toml's [tool.ruff] and [tool.mypy] apply. mypy over its files
(shared/ and services/) takes ~12 s from a cold cache on this project (2 busy cores), under a
second warm.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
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


LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
#: the contracts of pyproject.toml's [tool.importlinter] (a configuration that named none
#: would pass too)
N_CONTRACTS = 6


def _lint_imports(root: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=root, capture_output=True,
                          text=True, timeout=240, env={"PYTHONPATH": str(root), "PATH": ""})


def test_import_contracts_are_kept():
    out = _lint_imports(ROOT)
    assert out.returncode == 0, f"lint-imports:\n{out.stdout}{out.stderr}"
    assert f"Contracts: {N_CONTRACTS} kept, 0 broken." in out.stdout, out.stdout


def test_import_contracts_break_on_the_method_importing_the_simulator(tmp_path):
    """The contracts fail the build: the same tree with one forbidden import breaks them."""
    for package in ("shared", "services"):
        shutil.copytree(ROOT / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    with open(tmp_path / "shared" / "method" / "pgh.py", "a") as f:
        f.write("\nfrom shared.sim.world import World  # noqa: E402,F401\n")
    out = _lint_imports(tmp_path)
    assert out.returncode != 0, out.stdout
    assert "shared.method.pgh -> shared.sim.world" in out.stdout, out.stdout
    assert f"Contracts: {N_CONTRACTS - 3} kept, 3 broken." in out.stdout, out.stdout
