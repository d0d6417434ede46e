# Every target that needs the project creates .venv on first use, with the exact versions of
# requirements.lock (hashes checked); the stamp makes a second run fast (it is redone when
# pyproject.toml or the lock changes). `make lock` resolves the lock anew from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
LOCK   := requirements.lock
# what the image's wheelhouse holds: the runtime part of the same resolution
RUNTIME_LOCK := deploy/requirements-runtime.lock
UV_COMPILE = $(BIN)/uv pip compile pyproject.toml --universal --python-version 3.11 \
	--generate-hashes --quiet --custom-compile-command 'make lock'

.PHONY: setup lock test test-slow lint demo bench eval clean image compose-up compose-down compose-test

# --no-deps: the lock is the whole environment, and pip check proves it is complete;
# --no-build-isolation: the project builds with the locked setuptools, nothing fetched unpinned
$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	touch $(STAMP)

# The lock is made with the uv it pins (or, before there is a venv, the newest uv); the runtime
# lock is constrained to the full one, so both hold the same versions.
lock:
	@test -x $(BIN)/uv || { $(PYTHON) -m venv $(VENV) && $(BIN)/python -m pip install --quiet uv; }
	$(UV_COMPILE) --extra dev --extra tune -o $(LOCK)
	$(UV_COMPILE) -c $(LOCK) -o $(RUNTIME_LOCK)

setup: $(STAMP)

test: setup
	$(BIN)/python -m pytest -q

test-slow: setup
	$(BIN)/python -m pytest -q -m slow

lint: setup
	$(BIN)/ruff check shared services tests
	$(BIN)/mypy
	$(BIN)/lint-imports

demo: setup
	$(BIN)/stereonav demo

bench: setup
	$(BIN)/stereonav bench --json bench.json

eval: setup
	$(BIN)/stereonav eval --world-seed 0 --experiments 4 --profile paper --json eval.json

# Docker: the image built offline (debootstrap base, host wheelhouse), compose on this host.
image: setup
	bash deploy/image.sh

compose-up: setup
	bash deploy/compose.sh up $(or $(WORKERS),2)

compose-down:
	bash deploy/compose.sh down $(if $(CLEAN),-v)

# the image first (its build is not the test's to time); no engine: the test skips, saying so
compose-test: setup
	-bash deploy/compose.sh image
	$(BIN)/python -m pytest -q -m compose --durations=0 tests/system/test_compose_up.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache build *.egg-info
