# reachcast: `make repro` builds everything from a fresh clone, `make test` runs the test suite.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
export DVC_SITE_CACHE_DIR := $(CURDIR)/.dvc/site-cache
export DVC_NO_ANALYTICS := 1
ASSETS := .assets/.ok

.PHONY: setup repro test lint bench clean-venv

$(VENV)/.installed: pyproject.toml requirements.lock
	python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c requirements.lock -e '.[dev]'
	touch $@

$(ASSETS): $(VENV)/.installed stages/core/assets.py
	$(PY) -m stages.core.assets fetch
	touch $@

setup: $(VENV)/.installed $(ASSETS)

repro: setup
	$(VENV)/bin/dvc repro

test: setup
	$(VENV)/bin/pytest

lint: setup
	$(VENV)/bin/ruff check stages tests
	$(VENV)/bin/mypy

bench: setup
	$(PY) -m stages.bench -o reports/bench.json

clean-venv:
	rm -rf $(VENV) .assets
