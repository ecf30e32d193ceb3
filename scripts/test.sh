#!/usr/bin/env bash
# Set up .venv (first run only) and run the test suite. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup_env.sh tests
# One thread per test process (and per process they start): pytest-xdist already uses every core.
export OMP_NUM_THREADS=1
exec .venv/bin/python -m pytest tests -q -n 2 "$@"
