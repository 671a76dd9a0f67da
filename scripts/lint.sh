#!/usr/bin/env bash
# `make lint`: ruff's checks, ruff's formatting and mypy (configured in pyproject.toml).
#   ruff check         the whole tree (rules: [tool.ruff.lint])
#   ruff format        scripts/format-paths.txt while it exists (the files already in ruff's format;
#                      the tree is formatted in one go later, then the list goes and the whole tree
#                      is checked), else the whole tree
#   mypy               engine/core and engine/matching ([tool.mypy] files)
# Exits non-zero at the first failing step. PYTHON picks the interpreter (default .venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-.venv/bin/python}"

echo "== ruff check"
"$PYTHON" -m ruff check .

echo "== ruff format --check"
if [ -f scripts/format-paths.txt ]; then
  mapfile -t paths < <(grep -v '^\s*\(#\|$\)' scripts/format-paths.txt)
  "$PYTHON" -m ruff format --check "${paths[@]}"
else
  "$PYTHON" -m ruff format --check .
fi

echo "== mypy"
"$PYTHON" -m mypy
