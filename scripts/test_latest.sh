#!/usr/bin/env bash
# The test suite against the newest releases instead of the lock, in its own environment .venv-latest, so that
# the next upstream change is seen here before a user meets it. Extra arguments go to pytest.
# If it passes, `bash scripts/update_lock.sh` makes these versions the lock.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV=.venv-latest LOCK=none bash scripts/setup_env.sh tests
.venv-latest/bin/python -m pip freeze --exclude-editable | sed 's/^/  /' > .venv-latest/versions.txt
echo "newest releases installed (.venv-latest/versions.txt):" >&2
grep -iE '^  (stable.baselines3|gymnasium|pettingzoo|mpe2|mujoco|gymnasium.robotics|numpy|optuna|rl.zoo3)==' \
    .venv-latest/versions.txt >&2 || true
export OMP_NUM_THREADS=1
exec .venv-latest/bin/python -m pytest tests -q -n 2 "$@"
