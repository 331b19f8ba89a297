#!/usr/bin/env bash
# Set up CyboRacket on a fresh Debian/Ubuntu machine: system packages, a project virtual
# environment, a CPU PyTorch, the project.
#   bash scripts/setup.sh          # runtime (console, simulation)
#   bash scripts/setup.sh --test   # plus the test extras (and Ray, the [scale] extra) and the browser for UI tests
#
# Where it installs: into the active virtual environment if there is one ($VIRTUAL_ENV, or a
# conda env), else into ./.venv, created with the system python3 (Debian's own Python refuses
# pip installs outside a venv: "externally-managed-environment"). Either way ./.venv ends up
# naming that environment (a link to the active one), so `.venv/bin/cyboracket` and
# `.venv/bin/python` work after any setup. Set PYTHON to choose the interpreter for a new .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
want_test=0
case "${1:-}" in
    "") ;;
    --test) want_test=1 ;;
    *) echo "usage: bash scripts/setup.sh [--test]" >&2; exit 2 ;;
esac
python="${PYTHON:-python3}"

in_env() {  # is $1 an interpreter inside a virtual (or conda) environment?
    "$1" -c 'import os, sys; sys.exit(0 if sys.prefix != sys.base_prefix or os.environ.get("CONDA_PREFIX") == sys.prefix else 1)'
}

apt_packages="libegl1 libgl1-mesa-dri"
[ "$want_test" = 1 ] && apt_packages="$apt_packages chromium"
if ! command -v "$python" >/dev/null 2>&1; then
    apt_packages="$apt_packages python3 python3-venv"  # a minimal image (debian:bookworm) has no Python
elif ! in_env "$python" && ! "$python" -c 'import ensurepip' >/dev/null 2>&1; then
    # Debian/Ubuntu ship venv's pip bootstrap separately: `python3 -m venv` fails without it.
    apt_packages="$apt_packages python3-venv"
fi
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    missing=""
    for p in $apt_packages; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
    if [ -n "$missing" ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing
    fi
elif command -v apt-get >/dev/null 2>&1; then
    for p in $apt_packages; do
        dpkg -s "$p" >/dev/null 2>&1 || echo "setup: not root, so not installing $p: sudo apt-get install $p" >&2
    done
fi
if ! command -v "$python" >/dev/null 2>&1; then
    echo "setup: $python not found; install Python >= 3.11 (apt-get install python3 python3-venv)" >&2
    exit 1
fi

if in_env "$python"; then
    env_dir="$("$python" -c 'import sys; print(sys.prefix)')"
    echo "setup: installing into the active environment $env_dir"
    if [ -L .venv ] || [ ! -e .venv ]; then
        ln -sfn "$env_dir" .venv
    elif [ ! .venv -ef "$env_dir" ]; then
        echo "setup: note: ./.venv is another environment, left as it is; run the commands from $env_dir/bin" >&2
    fi
    py="$env_dir/bin/python"
else
    if [ -L .venv ] && [ ! -x .venv/bin/python ]; then
        rm .venv  # a link to an environment that is gone
    fi
    if [ ! -x .venv/bin/python ]; then
        echo "setup: creating the project environment ./.venv ($("$python" --version 2>&1))"
        "$python" -m venv .venv
    fi
    py=.venv/bin/python
fi
"$py" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' || {
    echo "setup: Python >= 3.11 needed, $py is $("$py" --version 2>&1)" >&2
    exit 1
}

"$py" -m pip install -q --upgrade pip
# Pin the CPU build first: an unpinned torch pulls a multi-GB CUDA build.
"$py" -m pip install -q "torch==2.13.0"
if [ "$want_test" = 1 ]; then
    "$py" -m pip install -q -e ".[test]"
    "$py" -m pip install -q -e ".[scale]"  # Ray, for the --ray evaluation's test
else
    "$py" -m pip install -q -e .
fi
echo "setup: done; run .venv/bin/cyboracket console (or activate it: source .venv/bin/activate)"
