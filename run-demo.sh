#!/usr/bin/env bash
# The main job: BO-guided probing and CMU registration on the generated phantom.
set -euo pipefail
cd "$(dirname "$0")"
scripts/ensure-venv.sh
.venv/bin/palpate demo --out results/demo "$@"
