#!/usr/bin/env bash
# Creates .venv at the repository root if missing and installs the project into it.
# Idempotent: re-installs only when pyproject.toml or constraints.txt changed since the
# last install. constraints.txt holds the exact versions tested together; pyproject.toml
# only compatible ranges.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with $PY" >&2
  "$PY" -m venv .venv
fi
STAMP=.venv/.lesr-installed
WANT="$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$WANT" ]; then
  echo "[setup] installing lesr-torchrl with the tested versions (constraints.txt) into .venv" >&2
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  # torch first and exactly pinned: the CPU wheel served locally; an unpinned torch
  # would pull a multi-GB CUDA build.
  .venv/bin/python -m pip install -q "torch==2.13.0"
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[dev,openai,ray,analysis,docs,hydra]"
  echo "$WANT" > "$STAMP"
fi
