# Every target that needs the project creates .venv on first use; the stamp
# makes a second run fast (it is redone only when pyproject.toml changes).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup test test-slow lint demo bench eval clean image compose-up compose-down compose-test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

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
