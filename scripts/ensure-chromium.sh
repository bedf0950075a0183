#!/usr/bin/env bash
# Headless Chromium for the test of the meshcat recording (Debian's package).
# Installs it when missing and this machine can (root with apt-get); else
# says why the browser test will be skipped. PALPATION_CHROMIUM may name
# another binary.
set -euo pipefail
if [ -n "${PALPATION_CHROMIUM:-}" ] || command -v chromium >/dev/null 2>&1; then
    exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing Debian's chromium for the recording test (once)..." >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y --no-install-recommends chromium >/dev/null 2>&1 || {
        apt-get update >/dev/null 2>&1 || true
        apt-get install -y --no-install-recommends chromium >/dev/null 2>&1 ||
            echo "could not install chromium: the meshcat-recording browser test will be skipped" >&2
    }
else
    echo "no chromium and no root apt-get: the meshcat-recording browser test will be skipped" >&2
fi
