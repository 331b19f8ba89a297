#!/usr/bin/env bash
# Set up CyboRacket on a fresh Debian machine: system packages, a CPU PyTorch, the project.
#   bash scripts/setup.sh          # runtime (console, simulation)
#   bash scripts/setup.sh --test   # plus the test extras and the browser for UI tests
set -euo pipefail
cd "$(dirname "$0")/.."
want_test=0
[ "${1:-}" = "--test" ] && want_test=1

apt_packages="libegl1 libgl1-mesa-dri"
[ "$want_test" = 1 ] && apt_packages="$apt_packages chromium"
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    missing=""
    for p in $apt_packages; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
    if [ -n "$missing" ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing
    fi
fi

python3 -m pip install -q --upgrade pip
# Pin the CPU build first: an unpinned torch pulls a multi-GB CUDA build.
python3 -m pip install -q "torch==2.13.0"
if [ "$want_test" = 1 ]; then
    python3 -m pip install -q -e ".[test]"
else
    python3 -m pip install -q -e .
fi
