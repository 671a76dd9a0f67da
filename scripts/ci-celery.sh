#!/usr/bin/env bash
# Runs the job-queue tests against a real Redis (Debian's `redis-server`) and real `vmatch
# worker` processes (the tests start them), on SQLite and then, through scripts/ci-postgres.sh,
# on PostgreSQL (the storage and API tests too). Installs redis-server when missing, starts a
# throw-away server on 127.0.0.1 (no persistence: test data), sets VMATCH_TEST_BROKER_URL, and
# stops the server again.
# Usage: scripts/ci-celery.sh [extra pytest args]   (PYTHON=... picks the interpreter)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
PORT=${VMATCH_REDIS_PORT:-63799}

SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
if ! command -v redis-server >/dev/null 2>&1; then
  echo "installing redis-server" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq redis-server
fi

RDIR=$(mktemp -d /tmp/vmatch-redis.XXXXXX)
stop() {
  if [ -f "$RDIR/redis.pid" ]; then kill "$(cat "$RDIR/redis.pid")" 2>/dev/null || true; fi
  sleep 0.2
  rm -rf "$RDIR"
}
trap stop EXIT
redis-server --port "$PORT" --bind 127.0.0.1 --save '' --appendonly no --daemonize yes \
  --dir "$RDIR" --logfile "$RDIR/redis.log" --pidfile "$RDIR/redis.pid"
for _ in $(seq 50); do redis-cli -p "$PORT" ping >/dev/null 2>&1 && break; sleep 0.1; done
redis-cli -p "$PORT" ping >/dev/null

export VMATCH_TEST_BROKER_URL="redis://127.0.0.1:$PORT/0"
echo "running the celery-marked tests against $VMATCH_TEST_BROKER_URL (SQLite)" >&2
"$PY" -m pytest -q -m celery tests/app "$@"
if [ -f scripts/ci-postgres.sh ]; then
  # The PostgreSQL run includes the queue tests' PostgreSQL variants (the broker is still set).
  bash scripts/ci-postgres.sh "$@"
fi
