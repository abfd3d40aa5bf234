#!/usr/bin/env bash
# The main job: sets up .venv if needed, then runs a small LESR search on
# Swimmer-v5 with the offline proposer (no LLM, no key, no network).
# Extra arguments go to `lesr run` (for example: --out runs/mine).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
exec .venv/bin/lesr run --task Swimmer-v5 --preset quick --llm offline "$@"
