# vmatch developer entry points. `make run` and `make test` work on a fresh Debian machine.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: run worker test test-queue setup system-deps test-deps lint bench clean

# System packages: Mesa's EGL for headless rendering (installed only when missing).
system-deps:
	@bash scripts/system-deps.sh

# ... plus Debian's Chromium for the browser tests (`make test` runs them all: a missing
# browser fails them instead of skipping them).
test-deps:
	@bash scripts/system-deps.sh chromium

$(BIN)/vmatch: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	@touch $(BIN)/vmatch

setup: system-deps $(BIN)/vmatch

run: setup
	$(BIN)/vmatch serve --host $(HOST) --port $(PORT)

# A queue worker for VMATCH_JOB_BACKEND=celery (Redis at VMATCH_BROKER_URL; docs/SCALING.md).
worker: setup
	VMATCH_JOB_BACKEND=celery $(BIN)/vmatch worker

# The queue tests against a throw-away Redis and real workers, then the PostgreSQL run.
test-queue: setup
	PYTHON=$(BIN)/python bash scripts/ci-celery.sh

# ruff check, ruff format --check and mypy (scripts/lint.sh; configured in pyproject.toml).
lint: setup
	PYTHON=$(BIN)/python bash scripts/lint.sh

test: setup test-deps
	VMATCH_REQUIRE_BROWSER=1 $(BIN)/python -m pytest -n 2 -q tests

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) *.egg-info vmatch-data
