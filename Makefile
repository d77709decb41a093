# Set-up, run and test. Every target creates .venv itself on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: setup run test test-fast lint format bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned: an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

run: setup
	$(PY) -m app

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
	$(VENV)/bin/pytest

# The fast lane alone: in-process tests, no servers, browsers or long fits.
test-fast: setup
	$(VENV)/bin/pytest -m "not slow and not browser" --durations=15

bench: setup
	$(PY) -m models.research.bench --json
	$(PY) -m sim.bench --json

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
