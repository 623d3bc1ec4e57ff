# tripteron-rps: `make help` lists the targets.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Exact versions of every dependency (`make lock` writes it; pyproject.toml keeps the ranges)
LOCK := requirements.lock
LOCK_VENV := .lock-venv
LOCK_HEADER := \# Exact versions that `make` and CI install: pip install -c requirements.lock -e ".[dev]".\n\# pyproject.toml keeps the lower bounds for users. Regenerate with `make lock` (a fresh venv,\n\# the newest versions pyproject.toml allows, Python 3.11 on Linux x86_64); commit both files.
# Single-threaded BLAS: the models use small matrices, and on 2 shared cores a multithreaded
# OpenBLAS call is 10-100x slower when the other core is busy (the harness runs cases in
# parallel processes instead, `--jobs`). The library limits its own solves the same way
# (tripteron_rps/blas.py); this covers the rest of the harness.
export OPENBLAS_NUM_THREADS ?= 1

.DEFAULT_GOAL := help

$(STAMP): pyproject.toml setup.py $(LOCK)
	@$(PYTHON) -c "import sys; sys.exit(sys.version_info < (3, 11))" || { echo "error: Python 3.11 or newer is required"; exit 2; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -c $(LOCK) -e ".[dev]"
	@touch $(STAMP)

.PHONY: help venv lock test lint validate check models bench clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  make %-10s %s\n", $$1, $$2}'

venv: $(STAMP) ## create .venv and install the package (editable) with its dev tools, as locked

lock: ## rewrite requirements.lock: the newest versions pyproject.toml allows, from a fresh venv
	rm -rf $(LOCK_VENV)
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install -q ".[dev]"
	{ printf '%b\n' '$(LOCK_HEADER)'; $(LOCK_VENV)/bin/python -m pip freeze --all --exclude pip --exclude tripteron-rps; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf $(LOCK_VENV) build

lint: $(STAMP) ## run ruff on the package, harness and tests
	$(VENV)/bin/ruff check tripteron_rps validate tests

test: $(STAMP) lint ## lint, then run the test suite
	$(PY) -m pytest

validate: $(STAMP) ## run every trajectory through every model, write reports/, exit 1 if a gate fails
	$(PY) -m validate

check: $(STAMP) ## fail when the committed reports/ are stale
	$(PY) -m validate --check

models: $(STAMP) ## regenerate models/<mech>/generated/ (URDF, MJCF) and the papers' section-9 folders from the yaml files
	$(PY) -m tripteron_rps.engines.modelgen

bench: $(STAMP) ## time the models (Python API and make's environment), write reports/bench.md
	$(PY) -m validate.bench

clean: ## remove the virtual environments and caches
	rm -rf $(VENV) $(LOCK_VENV) .pytest_cache .ruff_cache .hypothesis *.egg-info build
