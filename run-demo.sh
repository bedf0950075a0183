#!/usr/bin/env bash
# The main job: the palpation station on the default scenario (the silicone
# phantom with a mock artery), a small probe budget, with a meshcat recording.
set -euo pipefail
cd "$(dirname "$0")"
scripts/ensure-venv.sh
.venv/bin/palpate run silicone_artery --probes 30 --out results/run --overwrite \
    --meshcat-html results/run/recording.html "$@"
