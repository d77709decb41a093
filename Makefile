# Set-up, run and test. Every target creates .venv itself on a fresh machine, and installs
# exactly what the checked-in locks hold (hashes checked): requirements.lock is the console's
# runtime (the Docker image installs it), requirements-dev.lock adds the research extras and
# the tools. `make lock` refreshes both from pyproject.toml's ranges to today's releases.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# The bootstrap: pip and pip-tools themselves (the lock holds pip and setuptools too).
PIP_VERSION := 26.3.1
PIP_TOOLS_VERSION := 7.7.0
COMPILE := $(VENV)/bin/pip-compile --quiet --generate-hashes --allow-unsafe --strip-extras \
	--no-emit-index-url --no-emit-find-links --upgrade

.PHONY: setup run test test-fast lint lock format bench clean

$(VENV)/bin/pip-compile:
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet pip==$(PIP_VERSION) pip-tools==$(PIP_TOOLS_VERSION)

$(STAMP): requirements-dev.lock pyproject.toml | $(VENV)/bin/pip-compile
	# torch comes from the lock as its CPU build (2.13.0+cpu): no CUDA build is ever pulled.
	$(PY) -m pip install --quiet --require-hashes -r requirements-dev.lock
	# The project itself, against the locked setuptools, adding nothing.
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

setup: $(STAMP)

run: setup
	$(PY) -m app

# Refresh both locks to today's releases within pyproject.toml's ranges; then run `make test`.
# The runtime lock is compiled first and constrains the dev lock, so the two agree.
lock: | $(VENV)/bin/pip-compile
	$(COMPILE) --output-file requirements.lock pyproject.toml
	$(COMPILE) --extra research --extra dev --constraint requirements.lock \
		--output-file requirements-dev.lock pyproject.toml

# ruff, mypy, and the import rule (sim, models and db import none of each other and never
# app: [tool.importlinter] in pyproject.toml).
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# Every lane (fast, slow, browser), as CI runs it.
test: lint
	$(VENV)/bin/pytest --durations=20

# The fast lane alone: in-process tests, no servers, browsers or long fits.
test-fast: setup
	$(VENV)/bin/pytest -m "not slow and not browser" --durations=15

bench: setup
	$(PY) -m models.research.bench --json
	$(PY) -m sim.bench --json

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
