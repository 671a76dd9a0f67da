#!/usr/bin/env bash
# `make lint`: ruff's checks, ruff's formatting and mypy (configured in pyproject.toml).
#   ruff check         the whole tree (rules: [tool.ruff.lint])
#   ruff format        the whole tree (--check: nothing is rewritten)
#   mypy               engine/core and engine/matching ([tool.mypy] files)
# Exits non-zero at the first failing step. PYTHON picks the interpreter (default .venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-.venv/bin/python}"

echo "== ruff check"
"$PYTHON" -m ruff check .

echo "== ruff format --check"
"$PYTHON" -m ruff format --check .

echo "== mypy"
"$PYTHON" -m mypy
