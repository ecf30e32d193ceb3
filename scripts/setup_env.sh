#!/usr/bin/env bash
# Create (once) the virtual environment .venv and install sb3-adama into it.
# Usage: bash scripts/setup_env.sh [extras]   (extras default to "tests"; e.g. "tests,mujoco,zoo")
# torch is pinned to 2.13.0: on the project's machines that is a CPU build on local disk, where any other
# torch request would download a CUDA build of several GB.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
extras="${1:-tests}"
python="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$python" -m venv .venv
fi
stamp=".venv/.sb3_adama_installed_${extras//,/_}"
if [ ! -f "$stamp" ] || [ setup.cfg -nt "$stamp" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet "torch==2.13.0"
    .venv/bin/python -m pip install --quiet -e ".[${extras}]"
    touch "$stamp"
fi
