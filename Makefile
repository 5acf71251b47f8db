# reachcast: `make repro` builds everything from a fresh clone, `make test` runs the test suite.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
DVC := $(VENV)/bin/dvc
REMOTE ?= storage
export DVC_SITE_CACHE_DIR := $(CURDIR)/.dvc/site-cache
export DVC_NO_ANALYTICS := 1
# dvc.yaml commands say `python`: make it the project environment's.
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
ASSETS := .assets/.ok

.PHONY: setup ray repro test test-fast lint bench compare determinism determinism-small clean-venv remote-local remote-ssh remote-s3 push pull plots-template

$(VENV)/.installed: pyproject.toml requirements.lock
	python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c requirements.lock -e '.[dev,ray]'
	touch $@

$(ASSETS): $(VENV)/.installed stages/core/assets.py
	$(PY) -m stages.core.assets fetch
	touch $@

setup: $(VENV)/.installed $(ASSETS)

# Ray for cluster.executor: ray (make setup installs it too; this is for an existing venv).
ray: $(VENV)/.installed
	$(PIP) install -q -c requirements.lock -e '.[ray]'

# dvc repro, timed per stage into reports/perf/repro.json (`make bench` puts it in bench.json).
repro: setup
	$(PY) -m stages.tools.repro_timed

test: setup
	$(VENV)/bin/pytest

# the edit-test loop: every test not marked slow (make test, and CI, still run them all)
test-fast: setup
	$(VENV)/bin/pytest -m "not slow"

lint: setup
	$(VENV)/bin/ruff check stages tests
	$(VENV)/bin/mypy

# every benchmark into reports/bench.json, then the README's scale table from those figures
bench: setup
	$(PY) -m stages.bench.run -o reports/bench.json
	$(PY) -m stages.bench.scale --readme README.md

# This run's metrics against the committed ones (REV=HEAD), each within tolerance or not: for a
# run whose bytes cannot match (another CPU family or architecture, other library versions).
REV ?= HEAD
compare: setup
	$(PY) -m stages.tools.compare $(REV)

# Run the whole pipeline twice from scratch and compare every output byte for byte (full size).
determinism: setup
	$(PY) -m stages.tools.determinism
# The same on a small sample in a temporary copy (a few minutes; `make test` runs it too).
determinism-small: setup
	$(PY) -m stages.tools.determinism --small

# Sharing datasets through a DVC remote (README, "Sharing data").
remote-local: setup   ## make remote-local DIR=/mnt/share/reachcast-dvc
	$(DVC) remote add --force -d $(REMOTE) $(abspath $(DIR))
remote-ssh: setup     ## make remote-ssh URL=ssh://user@host/srv/reachcast-dvc
	$(PIP) install -q -c requirements.lock dvc-ssh
	$(DVC) remote add --force --local -d $(REMOTE) $(URL)
remote-s3: setup      ## make remote-s3 URL=s3://bucket/reachcast (credentials from the AWS env/profile)
	$(PIP) install -q -c requirements.lock -e '.[s3]'
	$(DVC) remote add --force --local -d $(REMOTE) $(URL)
push: setup
	$(DVC) push
pull: setup
	$(DVC) pull
plots-template: setup  ## regenerate the offline dvc plots template (needs npm)
	$(PY) -m stages.plots.dvc_template -o reports/plots_template.html

clean-venv:
	rm -rf $(VENV) .assets
