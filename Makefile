# vmatch developer entry points. `make run` and `make test` work on a fresh Debian machine.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: run worker test test-queue setup system-deps test-deps lint test-fast bench bench-full bench-cluster clean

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

# The quick loop: every test not marked slow (nor browser), under a minute on 2 cores.
test-fast: setup
	$(BIN)/python -m pytest -n 2 -q -m "not slow and not browser" tests

test: setup test-deps
	VMATCH_REQUIRE_BROWSER=1 $(BIN)/python -m pytest -n 2 -q tests

# Benchmarks (bench/README.md: what each measures, its data and time, the figure it backs).
# Each writes $(BENCH_OUT)/<name>.json (--json) beside what it prints.
BENCH_OUT ?= bench/results
# Offline, a few minutes each (synthetic data; handover_fused also reads cycles-dev/tunnel).
BENCH_QUICK := bench_render bench_reflectance "bench_fit --n 20" bench_handover bench_handover_fused \
	bench_evaluation "bench_recognition --references 200" "bench_service --enrolled 200" bench_methods_cycles
# Offline, real development data, tens of minutes to hours (the figures in docs/RESULTS.md).
BENCH_FULL := bench_fit bench_real_fit "bench_confidence $(BENCH_OUT)/bench_real_fit.json" bench_fit_ceiling \
	bench_template_sharing bench_verification bench_compact_fit bench_recognition bench_service bench_streaming bench_retrieval
# A throw-away Redis (Debian's redis-server) and worker processes.
BENCH_CLUSTER := bench_jobs bench_cluster

define run_benches
	@mkdir -p $(BENCH_OUT)
	@for b in $(1); do set -- $$b; n=$$1; shift; echo "== $$n $$*"; \
	  $(BIN)/python -m bench.$$n "$$@" --json $(BENCH_OUT)/$$n.json || exit 1; done
endef

bench: setup
	$(call run_benches,$(BENCH_QUICK))

bench-full: setup
	$(call run_benches,$(BENCH_FULL))

bench-cluster: setup
	$(call run_benches,$(BENCH_CLUSTER))

clean:
	rm -rf $(VENV) *.egg-info vmatch-data
