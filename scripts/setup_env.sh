#!/usr/bin/env bash
# Create (once) a virtual environment and install sb3-adama into it, at the exact versions of the lock
# requirements/lock.txt (those the test suite last passed with), whatever has been released since.
# Usage: bash scripts/setup_env.sh [extras]   (extras default to "tests"; e.g. "tests,mujoco,zoo")
# Environment: VENV, the environment's folder (default .venv); LOCK, the constraints file (default
# requirements/lock.txt; LOCK=none installs the newest releases setup.cfg allows, as scripts/test_latest.sh does).
# torch is pinned to 2.13.0 either way: on the project's machines that is a CPU build on local disk, where any other
# torch request would download a CUDA build of several GB.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
extras="${1:-tests}"
venv="${VENV:-.venv}"
lock="${LOCK:-requirements/lock.txt}"
python="${PYTHON:-python3}"
if [ "$lock" = none ]; then
    # The newest releases, but torch: a constraints file of that one line.
    constraints="$(mktemp)"
    trap 'rm -f "$constraints"' EXIT
    echo "torch==2.13.0" > "$constraints"
    upgrade=(--upgrade --upgrade-strategy eager)
    wanted="none"
else
    if [ ! -f "$lock" ]; then
        echo "scripts/setup_env.sh: the lock $lock does not exist (LOCK=none installs the newest releases)" >&2
        exit 1
    fi
    constraints="$lock"
    upgrade=()
    wanted="$(sha256sum "$lock" setup.cfg | cut -d' ' -f1 | tr '\n' ' ')"
fi
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
# What the environment was last installed from (which lock, which extras), read by tests/test_setup.py.
marker="$venv/sb3_adama_install.json"
stamp="$venv/.sb3_adama_installed_${extras//,/_}"
if [ "$wanted" = none ] || [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$wanted" ]; then
    pip=("$venv/bin/python" -m pip install --quiet -c "$constraints")
    "${pip[@]}" "${upgrade[@]}" pip setuptools
    "${pip[@]}" "torch==2.13.0"
    # No build isolation: the package is built with the setuptools just installed (locked too), not the newest.
    "${pip[@]}" "${upgrade[@]}" --no-build-isolation -e ".[${extras}]"
    echo "$wanted" > "$stamp"
    lock_json="\"$lock\""
    [ "$lock" = none ] && lock_json=null
    printf '{"lock": %s, "extras": "%s"}\n' "$lock_json" "$extras" > "$marker"
fi
