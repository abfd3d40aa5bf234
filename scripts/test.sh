#!/usr/bin/env bash
# The test command: sets up .venv if needed, lints, then runs the test suite.
#   bash scripts/test.sh           # default suite (slow tests excluded)
#   bash scripts/test.sh --slow    # the slow tests only
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
.venv/bin/ruff check .
.venv/bin/ruff format --check .
if [ "${1:-}" = "--slow" ]; then
  shift
  exec .venv/bin/python -m pytest -m slow "$@"
fi
exec .venv/bin/python -m pytest "$@"
