#!/usr/bin/env bash
# The whole test suite: lint, then pytest. Sets up .venv on first use.
set -euo pipefail
cd "$(dirname "$0")"
scripts/ensure-venv.sh
scripts/ensure-chromium.sh
.venv/bin/ruff check .
# On every core (pytest-xdist): the suite is most of CI's 30 minutes on one.
.venv/bin/python -m pytest -n auto --dist worksteal "$@"
