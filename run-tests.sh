#!/usr/bin/env bash
# The whole test suite: lint, then pytest. Sets up .venv on first use.
set -euo pipefail
cd "$(dirname "$0")"
scripts/ensure-venv.sh
scripts/ensure-chromium.sh
.venv/bin/ruff check .
.venv/bin/python -m pytest "$@"
